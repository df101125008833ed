"""
A physical machine: the PPR arm and the hovercraft
==================================================

A planar machine is a plant in SI units, simulated in its own coordinates and driven
through the exact map to the chained form (``docs/machines.md``). ``ppr-path`` makes the
centre of percussion of a PPR arm with a passive joint follow a path; ``hovercraft-park``
parks a hovercraft. :func:`labc.report.machine.machine_figure` draws a run as the
machine: the path of the point P, the forces and the angle theta against the map's limit
(the ``figures/machine.png`` of ``labc run``).
"""

import tempfile
from pathlib import Path

import labc
from labc.report.machine import machine_figure, machine_of
from labc.report.figures import run_note

workdir = tempfile.TemporaryDirectory(prefix="labc-gallery-")
arm = labc.simulate(labc.load_scenario("ppr-path"))
plant = machine_of(arm)
print(arm.status.value, "-", arm.message)
print(f"peak |F1| = {arm.summary['peak_abs_F1']:.3g} N, peak |F2| = {arm.summary['peak_abs_F2']:.3g} N, "
      f"final target error = {arm.summary['final_target_error']:.2e}")
files = machine_figure(arm, plant, Path(workdir.name) / "ppr-path", note=run_note(arm))

# %%
# The same run in chained coordinates: xi1 and xi3 are the coordinates of P.
fig = arm.plot("states")

# %%
# The hovercraft parks at the origin with heading 0.
boat = labc.simulate(labc.load_scenario("hovercraft-park"))
print(boat.status.value, "-", boat.message)
files = machine_figure(boat, machine_of(boat), Path(workdir.name) / "hovercraft-park", note=run_note(boat))
