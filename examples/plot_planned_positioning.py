"""
Planned positioning: the same task without the singularity
==========================================================

The shipped ``paper-positioning-planned`` scenario is the positioning task of
``paper-positioning`` with a planned rest-to-rest reference (``[plan] horizon = T``):
xi1 follows a plan whose D = xi1'' crosses zero only where the planned N vanishes too, so
the sacrificed variable stays bounded and the run completes (``docs/singularity.md``).
"""

import labc
from labc.analysis import predict

scenario = labc.load_scenario("paper-positioning-planned")
result = labc.simulate(scenario)
print(result.status.value, "-", result.message)
summary = result.summary
print(f"peak |u2| = {summary['peak_abs_u2']:.3g}, peak |xi2_ez| = {summary['peak_abs_xi2_ez']:.3g}")
print(f"final target error = {summary['final_target_error']:.2e}, settling time = {summary['settling_time']:.1f} s")

# %%
# The prediction before simulating: the zeros of D are there, but none stops the run.
prediction = predict(scenario)
print("zeros of D:", [f"{z.time:.2f} s ({z.verdict})" for z in prediction.zeros])
print("a run stops at:", None if prediction.stop is None else f"{prediction.stop.time:.4f} s")

# %%
# The states: xi1 and xi3 follow the plan to the origin; xi2 follows the bounded xi2_ez.
fig = result.plot("states")

# %%
# The inputs stay small: compare with the unbounded u2 of ``paper-positioning``.
fig = result.plot("inputs")
