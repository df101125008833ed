"""
Positioning and its singularity (the paper's sec 3.2)
=====================================================

The shipped ``paper-positioning`` scenario drives the chained form to the origin. The
paper's law divides by D = xi1'', and in a rest-to-rest manoeuvre D must change sign
(``docs/singularity.md`` proves it for any gains): at t = 3.6211 s D crosses zero while
N does not vanish, so xi2_ez = N/D is unbounded. The continuous run stops there and says
so (``labc run paper-positioning`` exits with code 3), and :func:`labc.analysis.predict`
finds the same zero from the closed-form error equations, before any simulation.
"""

import matplotlib.pyplot as plt
import numpy as np

import labc
from labc.analysis import denominator_closed_form, predict
from labc.report.figures import BLUE, RED, Curve, draw_curves

scenario = labc.load_scenario("paper-positioning")
result = labc.simulate(scenario)
print(result.status.value, "-", result.message.split(";")[0])
print(f"the run stopped at t = {result.stop.time:.4f} s")

# %%
# The prediction: every zero of D on the horizon, each judged with the predicted N
# (``labc analyze paper-positioning`` prints the same).
prediction = predict(scenario)
for zero in prediction.zeros[:4]:
    print(f"D = 0 at t = {zero.time:.4f} s ({zero.kind}), N = {zero.numerator:.3e}: {zero.verdict}")
print(f"... {len(prediction.zeros)} zeros in {scenario.duration:g} s; a run stops at t = {prediction.stop.time:.4f} s")
assert abs(prediction.stop.time - result.stop.time) < 1e-3

# %%
# D of the run (up to its stop) against its closed form: the run meets the predicted zero.
t = np.linspace(0.0, 2.0 * result.stop.time, 400)
fig, ax = plt.subplots(figsize=(6.0, 2.8), layout="constrained")
draw_curves(ax, [Curve(result["t"], result["D"], "D of the run", BLUE),
                 Curve(t, denominator_closed_form(scenario, t), "predicted D (closed form)", RED, "--")])
ax.axvline(result.stop.time, color="0.3", linewidth=0.8, linestyle=":", label=f"stop, t = {result.stop.time:.4f} s")
ax.set_xlabel("time t (s)")
ax.set_ylabel("$D = \\ddot\\xi_1$")
ax.legend(loc="best")
ax.set_title("paper-positioning: D crosses zero at the predicted time")

# %%
# The diagnostics of the run: abs(xi2_ez) grows without bound as abs(D) goes to zero; the
# zero is marked in red, and every panel ends at the stop.
fig = result.plot("diagnostics")

# %%
# The states up to the stop: xi2 follows xi2_ez, which runs away.
fig = result.plot("states")
