"""
A sweep: where the paper's positioning law is singular
======================================================

:mod:`labc.analysis.sweep` runs a scenario at every point of a grid of its numbers, each
point a full :func:`labc.simulate` run (``docs/sweep.md``). Here ``paper-positioning``
over the xi1 gain k11 and the initial velocity of xi1 (``labc sweep paper-positioning
--grid k11=0.2:2:10 --grid xi1_dot_0=-1:0:11``, on a smaller grid): with complex e1 poles
D crosses zero whatever the initial velocity; with real ones a start moving towards the
origin fast enough keeps D of one sign, and a start at rest never does.
"""

import tempfile
from pathlib import Path

import labc
from labc.analysis.sweep import check_sweep, plan_sweep, run_sweep
from labc.report.sweep_report import sweep_dataset, sweep_figures

scenario = labc.load_scenario("paper-positioning")
plan = plan_sweep(scenario, ["k11=0.2:2:7", "xi1_dot_0=-1:0:7"])
check_sweep(plan)  # every point is validated before anything runs
sweep = run_sweep(plan)  # in this process; LocalExecutor or DaskExecutor to spread it
print(f"{plan.size} points in {sweep.elapsed:.1f} s:", sweep.counts())

# %%
# The points as an xarray Dataset, the one ``sweep.nc`` holds.
ds = sweep_dataset(sweep)
print(ds.status.to_pandas().to_string())
print("fraction that converges:", float(ds.converged.mean()))

# %%
# The heat maps ``labc sweep`` writes, here into a temporary folder: the status of every
# point, and the summary numbers over the grid.
workdir = tempfile.TemporaryDirectory(prefix="labc-gallery-")
files = [f for f in sweep_figures(ds, Path(workdir.name))
         if f.stem in ("status", "peak_abs_u2", "stop_time")]
print([f.name for f in files])
