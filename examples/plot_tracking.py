"""
Trajectory tracking (the paper's sec 3.1)
=========================================

The shipped ``paper-tracking`` scenario: the LABC law makes xi1 and xi3 follow their
references while xi2 follows the sacrificed variable xi2_ez = N/D, which converges to
xi2_ref. ``labc show paper-tracking`` prints the scenario with the reference functions the
paper leaves unstated.
"""

import labc

scenario = labc.load_scenario("paper-tracking")
result = labc.simulate(scenario)
print(result.status.value, "-", result.message)
print(f"peak |u1| = {result.summary['peak_abs_u1']:.4g}, peak |u2| = {result.summary['peak_abs_u2']:.4g}")
print(f"final |e1|, |e2|, |e3| = {result.summary['final_abs_e1']:.2e}, {result.summary['final_abs_e2']:.2e}, "
      f"{result.summary['final_abs_e3']:.2e}")
print("zeros of D met:", len(result.crossings))

# %%
# The states against their references: xi2 (blue) follows xi2_ez (green), which
# converges to xi2_ref (red, dashed).
fig = result.plot("states")

# %%
# The errors e_i = xi_i,ref - xi_i vanish, as the linear error equations (19) and (21) say.
fig = result.plot("errors")

# %%
# The inputs: u2 settles on a sine of amplitude 0.8 and u1 on 1e-4.
fig = result.plot("inputs")
