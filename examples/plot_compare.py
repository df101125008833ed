"""
A comparison: LABC and the baselines on one task
================================================

:func:`labc.analysis.compare.compare` is ``labc compare``'s Python side: the same task,
initial state and horizon for several controllers, each run by :func:`labc.simulate`
with its gains matched to the same poles (``docs/controllers.md``). Here the positioning
task of ``paper-positioning`` with LABC, the flatness-based dynamic feedback
linearisation and the cascaded law (``labc compare paper-positioning --controllers
labc,flatness,cascade``; the NMPC baseline is left out here: it takes longer).
"""

import tempfile
from pathlib import Path

import labc
from labc.analysis.compare import compare
from labc.report.compare_report import compare_figures, compare_markdown

scenario = labc.load_scenario("paper-positioning")
comparison = compare(scenario, ["labc", "flatness", "cascade"])
for run in comparison.runs:
    print(f"{run.name:>9}: {run.result.status.value:<10} {run.result.message.split(';')[0][:90]}")

# %%
# LABC and the flatness law both divide by a quantity that crosses zero at t = 3.6211 s;
# the cascaded law completes the horizon but needs a persistently exciting u1_ref, which a
# positioning task does not have, so xi3 never moves (its requirement is reported).
#
# The table of ``compare.md``: how each run ended, its errors, inputs and integrals.
print(compare_markdown(comparison, "compare(paper-positioning, [labc, flatness, cascade])"))

# %%
# The overlay figures of ``labc compare``, here in a temporary folder.
workdir = tempfile.TemporaryDirectory(prefix="labc-gallery-")
files = compare_figures(comparison, Path(workdir.name))
print([f.name for f in files])
