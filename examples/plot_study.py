"""
A study: three laws over random initial states
==============================================

:func:`labc.analysis.study.run_study` runs the ``[study]`` of ``study-positioning``: the
paper's law, the damped sacrificed variable and the planned reference, each over the same
random initial states, on the batch engine (``labc study study-positioning`` runs 1000;
here 100, to keep the gallery fast). :func:`labc.report.study_report.write_study` writes
the table and the histograms of ``labc study`` (``docs/study.md``).
"""

import tempfile
from pathlib import Path

import labc
from labc.analysis.study import run_study
from labc.report.study_report import table_markdown, write_study

scenario = labc.load_scenario("study-positioning")
study = run_study(scenario, samples=100, seed=0)
for row in study.table():
    print(f"{row['variant']:>8}: converged {row['converged']:.0%}, singular {row['singular']:.0%}, "
          f"diverged {row['diverged']:.0%}")
print({variant: study.step(variant) for variant in study.records}, "(RK4 step of each variant, s)")

# %%
# The table of ``study.md``: fractions of each outcome, percentiles over the converged runs.
print(table_markdown(study))

# %%
# The files of ``labc study``, here in a temporary folder: its histograms are shown below.
workdir = tempfile.TemporaryDirectory(prefix="labc-gallery-")
files = [f for f in write_study(study, Path(workdir.name), "run_study(study-positioning, samples=100)")
         if f.suffix == ".png"]
print([f.name for f in files])
