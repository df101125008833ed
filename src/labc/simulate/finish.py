"""From an engine's :class:`~labc.simulate.record.RunRecord` to a :class:`~labc.simulate.result.Result`.

One place computes a run's summary (:func:`labc.analysis.metrics.summary_metrics`), counts
its zero crossings and writes its metadata, whatever engine made it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from labc.analysis.metrics import TOLERANCE, summary_metrics
from labc.outcome import Status
from labc.simulate.loop import ClosedLoop, describe
from labc.simulate.metadata import run_metadata
from labc.simulate.record import RunRecord
from labc.simulate.result import Result


def record_summary(loop: ClosedLoop, record: RunRecord, tolerance: float = TOLERANCE) -> dict[str, Any]:
    """The summary metrics of an engine's record (:func:`~labc.analysis.metrics.summary_metrics` of the rows
    it is summarised on: every sample of a sampled run, even when fewer are output).

    A single run's :class:`~labc.simulate.result.Result` and a member of a sampled batch
    (:mod:`labc.simulate.sampled_batch`) get their metrics here.
    """
    rows = record.summary_signals if record.summary_signals is not None else record.signals
    return summary_metrics(loop, rows, record.status == Status.COMPLETED, tolerance)


def finish_result(loop: ClosedLoop, record: RunRecord, scenario: dict[str, Any], notes: Sequence[str] = (),
                  tolerance: float = TOLERANCE) -> Result:
    """Wrap an engine's record into a Result with its summary, crossings and metadata.

    Parameters
    ----------
    loop : ClosedLoop
        The loop that was simulated.
    record : RunRecord
        What the engine returned.
    scenario : dict
        The resolved scenario (plain data), or ``{}`` for a run made from dynamics alone.
    notes : sequence of str
        Notes about the inputs (e.g. references that are not admissible).
    tolerance : float
        Convergence and settling tolerance of the summary.
    """
    summary = record_summary(loop, record, tolerance)
    summary["status"] = record.status.value
    summary["t_end"] = float(record.signals["t"][-1])
    summary["samples"] = int(len(record.signals["t"]))
    zeros = record.zeros
    summary["d_crossings"] = len(zeros)
    for verdict in ("singular", "removable", "undetermined"):
        summary[f"{verdict}_crossings"] = sum(1 for z in zeros if z.verdict == verdict)
    controller = loop.controller
    t = record.signals["t"]
    requirements = controller.requirements(loop.references, float(t[0]), float(scenario.get("duration", t[-1])))
    unmet = [f"requirement of controller {controller.name!r} not met: {r.name} ({r.detail})"
             for r in requirements if not r.met]
    metadata = run_metadata(record.simulator, **describe(loop), controller_parameters=controller.describe(),
                            requirements=[r.to_dict() for r in requirements])
    return Result(signals=record.signals, scenario=scenario, metadata=metadata, status=record.status,
                  stop=record.stop, crossings=[z.to_dict() for z in zeros], summary=summary,
                  notes=[*notes, *unmet, *record.notes], columns=loop.columns)
