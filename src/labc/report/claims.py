"""The paper's comparative claims, measured: ``labc compare --claims`` writes claims.md.

The paper argues that LABC avoids what the controllers it cites need: a persistently
exciting reference (the cascaded design of its refs [4, 5]), coordinate transformations
([8]), discontinuities ([9, 10]) and heavy computation ([11-15]). Each claim below is
measured on scenarios shipped with labc, and each verdict is computed from the numbers by
the rules written next to it (never written by hand):

(a) **Persistent excitation.** Four tracking references that differ only in u1_ref =
    xi1_ref'': persistently exciting, vanishing slowly, vanishing fast, and crossing zero
    (``claims-pe-*.toml``). Every tracking controller runs on each.
(b) **Positioning** (the paper's sec 3.2). Every controller from the paper's initial state
    (``paper-positioning``) and from a sample of the initial states of
    ``study-positioning``'s ``[study]`` box (the batch engine; NMPC, a digital controller,
    a sampled batch on a smaller sample).
(c) **Computational load.** The mean wall time of one control evaluation of each
    controller (from (a)), and LABC's whole run on the compiled and the python engine.
(d) **Robustness** (the paper claims none; measured because users ask): measurement
    noise on the state and a gain error on both inputs, on the persistently exciting
    reference.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The persistent-excitation references: (scenario, persistently exciting?, what u1_ref does).
PE_REFERENCES: tuple[tuple[str, bool, str], ...] = (
    ("claims-pe-exciting", True, "0.5 + 0.1 cos(0.5 t): persistently exciting, bounded away from zero"),
    ("claims-pe-vanishing", False, "0.5 exp(-0.2 t): vanishes slowly (slower than the error equations converge)"),
    ("claims-pe-vanishing-fast", False, "0.5 exp(-t): vanishes fast"),
    ("claims-pe-crossing", True, "0.5 cos(0.2 t): persistently exciting, crossing zero every 15.7 s"),
)  # fmt: skip
TRACKING = ("labc", "cascade", "flatness", "nmpc")
POSITIONING = ("labc", "cascade", "flatness", "sigma", "nmpc")
#: A run converged when it completed and every target error stayed below this (the study's
#: tolerance) over the last quarter of the run: not a snapshot of the last instant.
TOLERANCE = 1e-3
#: The part of the run at its end over which the errors must stay within TOLERANCE.
SETTLED_FRACTION = 0.25


@dataclass(frozen=True)
class ClaimsSettings:
    """How much to measure.

    Attributes
    ----------
    samples : int
        Initial states of the positioning sample (batch engine).
    nmpc_samples : int
        Of those, how many NMPC runs (a sampled batch over the cores; about 2 s of CPU each).
    seed : int
        Seed of the sample and of the measurement noise.
    noise_std : float
        Standard deviation of the measurement noise on every chained state component.
    gain_error : float
        Relative gain error on both inputs.
    """

    samples: int = 200
    nmpc_samples: int = 20
    seed: int = 0
    noise_std: float = 1e-3
    gain_error: float = 0.1


@dataclass
class Claim:
    """One claim, its evidence (a table), the verdict computed from it and the finding in words."""

    key: str
    title: str
    source: str
    verdict: str
    finding: str
    rule: str
    table: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class ClaimsReport:
    """Every claim measured, with the settings and the time it took."""

    settings: ClaimsSettings
    claims: list[Claim]
    seconds: float
    comparisons: dict[str, Any] = field(default_factory=dict)


def settled(status: Any, settling_time: Any, duration: float) -> Any:
    """Converged in the claims' sense: completed, and within TOLERANCE over the last quarter of the run.

    ``settling_time`` is the run summary's (the first time after which every target error
    stays below the tolerance); arrays (a batch) or single values.
    """
    settling = np.asarray(np.where(np.equal(settling_time, None), np.nan, settling_time), dtype=float)
    return (np.asarray(status) == "completed") & (settling <= (1.0 - SETTLED_FRACTION) * duration)


def _converged(result: Any) -> bool:
    duration = float(result.scenario.get("duration", result.summary["t_end"]))
    return bool(settled(result.status.value, result.summary.get("settling_time"), duration))


def _outcome(result: Any) -> str:
    from labc.analysis.compare import ended_at

    if _converged(result):
        return "converged"
    if result.status.value == "completed":
        return f"completed, not converged (final error {result.summary.get('final_target_error', float('nan')):.2g})"
    return f"{result.status.value} at t = {ended_at(result):.5g} s"


# -- (a) persistent excitation -------------------------------------------------------------
def persistent_excitation(progress: Callable[[str], None]) -> tuple[Claim, dict[str, Any]]:
    """Claim (a): which controllers converge on which u1_ref."""
    import labc
    from labc.analysis.compare import compare

    comparisons, table = {}, []
    for name, exciting, what in PE_REFERENCES:
        progress(f"(a) {name}")
        comparison = compare(labc.load_scenario(name), TRACKING)
        comparisons[name] = comparison
        row: dict[str, Any] = {"reference": name, "u1_ref": what, "persistently exciting": "yes" if exciting else "no"}
        for run in comparison.runs:
            row[run.name] = _outcome(run.result)
        table.append(row)
    ok = {(r["reference"], c): r[c] == "converged" for r in table for c in TRACKING}
    not_pe = [n for n, pe, _ in PE_REFERENCES if not pe]
    labc_not_pe = [n for n in not_pe if ok[(n, "labc")]]
    cascade_not_pe = [n for n in not_pe if ok[(n, "cascade")]]
    labc_pe_fail = [n for n, pe, _ in PE_REFERENCES if pe and not ok[(n, "labc")]]
    if labc_not_pe and len(labc_not_pe) == len(not_pe) and not labc_pe_fail:
        verdict = "supported"
    elif labc_not_pe:
        verdict = "partly supported"
    else:
        verdict = "not supported"
    text = (f"LABC converged on {len(labc_not_pe)} of the {len(not_pe)} references that are "
            f"not persistently exciting ({', '.join(labc_not_pe) or 'none'}), the cascaded law on "
            f"{len(cascade_not_pe)} ({', '.join(cascade_not_pe) or 'none'}).")
    if labc_pe_fail:
        where = []
        for n in labc_pe_fail:
            others = [c for c in TRACKING if c != "labc" and ok[(n, c)]]
            where.append(f"{n}: {', '.join(others) if others else 'no other controller'} converged there")
        text += (f" LABC did not converge on {len(labc_pe_fail)} persistently exciting reference(s) "
                 f"({'; '.join(where)}): LABC needs D = xi1'' away from zero, which a persistently exciting "
                 "u1_ref does not give and a vanishing one can give only while the errors decay faster.")
    rule = ("supported: LABC converges on every reference that is not persistently exciting and on every one that "
            "is; partly supported: on some of those that are not; not supported: on none of them.")
    notes = [f"Converged: the run completed and every |e_i| stayed below {TOLERANCE:g} over the last "
             f"{SETTLED_FRACTION:.0%} of it (its settling time is at most {1 - SETTLED_FRACTION:.0%} of the horizon).",
             "The cascaded law measured is labc's linear time-varying form of the design of [4, 5] (u2's gains on "
             "the xi3 errors scaled by u1_ref), without the recursive backstepping terms of the published law "
             "(docs/controllers.md); its default gains place LABC's poles at W = max |u1_ref|, where the frozen-time "
             "loop is stable for every |u1_ref| <= W. Its outcomes depend on W: a smaller W converges faster where "
             "|u1_ref| is near W and makes the frozen loop unstable where |u1_ref| exceeds about 1.3 W "
             "([controllers.cascade] u1_scale sets it)."]
    claim = Claim("a", "LABC needs no persistently exciting reference, unlike the cascaded design of [4, 5]",
                  "the paper's introduction and its sec 1 (refs [4-7])", verdict, text, rule, table, notes)
    return claim, comparisons


# -- (b) positioning ---------------------------------------------------------------------------
def positioning(settings: ClaimsSettings, progress: Callable[[str], None]) -> tuple[Claim, Any]:
    """Claim (b): every controller from the paper's state and from a sample of initial states."""
    import labc
    from labc.analysis.compare import compare, scenario_for
    from labc.analysis.study import sample_initial_states, stepped_options, study_settings
    from labc.simulate import BatchOptions, closed_loop, run_batch

    progress("(b) paper-positioning")
    paper = compare(labc.load_scenario("paper-positioning"), POSITIONING)
    study = labc.load_scenario("study-positioning")
    box = study_settings(study)
    states = sample_initial_states(box, settings.samples, settings.seed)
    table = []
    steps: dict[str, float] = {}  # each batch's RK4 step
    for run in paper.runs:
        name = run.name
        variant = scenario_for(study, name)
        loop = closed_loop(variant)
        progress(f"(b) {name}: {settings.samples if not loop.controller.discrete else settings.nmpc_samples} "
                 "sampled initial states")
        span = (0.0, variant.duration)
        if loop.controller.discrete:  # NMPC: a sampled batch at its own sample time, on a smaller sample
            picked = states[:settings.nmpc_samples]
            x0 = loop.initial_state(0.0, loop.plant.from_chained(picked))
            sim = variant.simulation
            options = BatchOptions(tolerance=TOLERANCE, divergence_bound=sim.divergence_bound,
                                   sample_time=sim.sample_time, on_singularity=sim.on_singularity)
            record = run_batch(loop, x0, span, options, engine="auto")
            n = len(picked)
        else:
            x0 = loop.initial_state(0.0, loop.plant.from_chained(states))
            options, _ = stepped_options(loop, x0, span, BatchOptions(tolerance=TOLERANCE), box, engine="auto")
            steps[name] = options.step
            record = run_batch(loop, x0, span, options, engine="auto")
            n = settings.samples
        status = record.status
        converged = settled(status, record.summary["settling_time"], variant.duration)
        peak_u2 = np.asarray(record.summary["peak_abs_u2"], dtype=float)
        settling = np.asarray(record.summary["settling_time"], dtype=float)
        table.append({
            "controller": name, "paper's state": _outcome(run.result), "sample": n,
            "converged (fraction)": float(np.mean(converged)),
            "completed, not converged": float(np.mean((status == "completed") & ~converged)),
            "singular": float(np.mean(status == "singular")), "diverged": float(np.mean(status == "diverged")),
            "median peak |u2| (converged)": float(np.median(peak_u2[converged])) if converged.any() else None,
            "median settling time, s": float(np.nanmedian(settling[converged])) if converged.any() else None,
        })
    by = {r["controller"]: r for r in table}
    best = max(table, key=lambda r: r["converged (fraction)"])
    labc_row = by["labc"]
    if labc_row["converged (fraction)"] >= 0.99 and labc_row["paper's state"] == "converged":
        verdict = "supported"
    elif labc_row["converged (fraction)"] > 0 or labc_row["paper's state"] == "converged":
        verdict = "partly supported"
    else:
        verdict = "not supported"
    at_paper = labc_row["paper's state"]
    text = (f"In continuous time, from the paper's initial state LABC is "
            f"{at_paper}; it reaches the origin from {labc_row['converged (fraction)']:.0%} of "
            f"{labc_row['sample']} sampled initial states. The best baseline here is {best['controller']} "
            f"({best['converged (fraction)']:.0%} converged).")
    rule = ("supported: LABC converges from the paper's state and from at least 99 % of the sample; partly "
            "supported: from either; not supported: from neither.")
    notes = [f"Initial states uniform in xi in {list(box.xi_low)}..{list(box.xi_high)}, xi' in "
             f"{list(box.xi_dot_low)}..{list(box.xi_dot_high)} (seed {settings.seed}); batch engine, RK4 step "
             + ", ".join(f"{h:g} s ({name})" for name, h in steps.items())
             + (" (each chosen as labc study chooses it: docs/study.md, 'The step')" if box.step is None else "")
             + f"; converged: completed with every |xi_i| < {TOLERANCE:g} over the last "
             f"{SETTLED_FRACTION:.0%} of the {study.duration:g}-s run (the velocities are not part of the test).",
             "The cascaded law has u1_ref = 0 in positioning (its requirement is not met): it brings xi1 to rest "
             "and leaves xi3 where it is.",
             ]
    nmpc = next((r.result for r in paper.runs if r.name == "nmpc"), None)
    if nmpc is not None:
        s = nmpc.signals
        notes.append(f"NMPC from the paper's state ends at xi1 = {s['xi1'][-1]:.2g}, xi2 = {s['xi2'][-1]:.2g}, "
                     f"xi3 = {s['xi3'][-1]:.3g} with xi3' = {s['xi3_dot'][-1]:.2g} at t = {s['t'][-1]:g} s (xi3 "
                     f"started at {s['xi3'][0]:.2g}): once u1 = 0 nothing steers xi3, and a short quadratic-cost "
                     "horizon sees no gain in moving xi1 again (a known property of quadratic-cost MPC on "
                     "nonholonomic systems: Mueller and Worthmann, 'Quadratic costs do not always work in MPC', "
                     "Automatica 82, 2017).")
    claim = Claim("b", "The same law positions the system at the origin (sec 3.2, eqs (29)-(31))",
                  "the paper's sec 2.2 and 3.2", verdict, text, rule, table, notes)
    return claim, paper


# -- (c) computational load ---------------------------------------------------------------------
def _compiled_kernel(scenario: Any, name: str) -> str:
    """Whether the compiled engine runs controller ``name`` on ``scenario`` (its own check says)."""
    from labc.analysis.compare import scenario_for
    from labc.compiled.engine import check_compilable
    from labc.compiled.programs import NotCompilable
    from labc.simulate import closed_loop

    variant = scenario_for(scenario, name)
    if variant.simulation.sampled:
        from labc.compiled.sampled import check_sampled_compilable

        try:
            check_sampled_compilable(closed_loop(variant))
        except NotCompilable:
            return "no (a sampled run: python engine)"
        return "yes (the compiled sampled engine)"
    try:
        check_compilable(closed_loop(variant), variant.simulation.method)
    except NotCompilable:
        return "no (python engine)"
    return "yes"


def computational_load(pe: dict[str, Any], progress: Callable[[str], None]) -> Claim:
    """Claim (c): evaluation cost per controller, and LABC's compiled run."""
    import labc

    progress("(c) computational load")
    runs = pe["claims-pe-exciting"].runs
    cost = {r.name: r.row["eval_time_us"] for r in runs}
    sc = labc.load_scenario("claims-pe-exciting")
    walls = {}
    for engine in ("compiled", "python"):
        labc.simulate(sc, engine=engine)  # warm-up: compilation and first-call costs are not the run's
        started = time.perf_counter()
        res = labc.simulate(sc, engine=engine)
        walls[engine] = (time.perf_counter() - started, res.metadata["simulator"].get("engine"))
    table = [{"controller": n, "mean evaluation time, us (python)": cost[n],
              "compiled kernel": _compiled_kernel(sc, n)} for n in cost]
    heavy = cost["nmpc"] / cost["labc"] if cost.get("labc") else float("nan")
    analytic = [n for n in cost if n not in ("labc", "nmpc")]
    ratios = {n: cost[n] / cost["labc"] for n in analytic}
    verdict = "supported" if heavy >= 10 else "not supported"
    text = (f"Against optimisation-based control: one LABC evaluation costs "
            f"{cost['labc']:.3g} us, one NMPC solve {cost['nmpc']:.3g} us ({heavy:.0f} times as much). Against the "
            "other analytic laws LABC has no advantage: "
            + ", ".join(f"{n} {r:.2g} times LABC's cost" for n, r in ratios.items())
            + f". LABC's 60-s run on the compiled engine takes {walls['compiled'][0] * 1e3:.3g} ms of wall time, on "
            f"the python engine {walls['python'][0] * 1e3:.3g} ms.")
    rule = "supported: an LABC evaluation costs at most a tenth of an NMPC solve."
    notes = ["Evaluation times are wall times of single-point calls through the closed loop (references, maps "
             "and law), measured at 200 rows of the run; NMPC's is the mean IPOPT solve of its run. They depend "
             "on the machine; the ratios less so.",
             f"Engines that ran LABC's run: compiled -> {walls['compiled'][1]}, python -> {walls['python'][1]}."]
    return Claim("c", "LABC has a low computational load (unlike [11-15])", "the paper's conclusion", verdict, text,
                 rule, table, notes)


# -- (d) robustness ------------------------------------------------------------------------------
def robustness(settings: ClaimsSettings, pe: dict[str, Any], progress: Callable[[str], None]) -> Claim:
    """(d): measurement noise and an input gain error on the persistently exciting reference."""
    import labc
    from labc.analysis.compare import scenario_for
    from labc.controllers.perturb import InputGainError, MeasurementNoise

    sc = labc.load_scenario("claims-pe-exciting")
    nominal = {r.name: r.result for r in pe["claims-pe-exciting"].runs}

    def tail_rms(result: Any) -> float | None:
        if result.status.value != "completed":
            return None
        t = np.asarray(result.signals["t"], dtype=float)
        tail = t >= 0.75 * t[-1]
        e = np.stack([np.asarray(result.signals[k], dtype=float)[tail] for k in ("e1", "e2", "e3")])
        return float(np.max(np.sqrt(np.mean(e ** 2, axis=1))))

    table = []
    for name in TRACKING:
        progress(f"(d) {name}")
        variant = scenario_for(sc, name)
        noisy = labc.simulate(variant, controller=MeasurementNoise(variant.build_controller(), settings.noise_std,
                                                                    seed=settings.seed))
        gain = labc.simulate(variant, controller=InputGainError(variant.build_controller(),
                                                                {"u1": settings.gain_error, "u2": settings.gain_error}))
        table.append({"controller": name, "nominal": tail_rms(nominal[name]),
                      f"noise std {settings.noise_std:g}": tail_rms(noisy),
                      f"gain error {settings.gain_error:+.0%}": tail_rms(gain),
                      "statuses": f"{noisy.status.value}, {gain.status.value}"})
    key_noise, key_gain = f"noise std {settings.noise_std:g}", f"gain error {settings.gain_error:+.0%}"
    bounded = [r["controller"] for r in table if r[key_noise] is not None and r[key_gain] is not None]

    def best(key: str) -> str:
        rows = [r for r in table if r[key] is not None]
        return min(rows, key=lambda r: r[key])["controller"] if rows else "none"

    text = (f"Measured: {len(bounded)} of {len(table)} controllers stay bounded under both "
            f"perturbations ({', '.join(bounded) or 'none'}); the smallest error under noise: {best(key_noise)}, "
            f"under the gain error: {best(key_gain)}.")
    rule = "each entry: the largest RMS of e1, e2, e3 over the last quarter of the run (empty: the run did not complete)."
    notes = [f"Noise: white Gaussian, std {settings.noise_std:g} on each of the six chained states, drawn afresh at "
             "each sample (T0 = 0.01 s; NMPC at its own 0.1 s), the same draws for every controller (seed "
             f"{settings.seed}). Gain error: the plant receives (1 {settings.gain_error:+g}) u1 and "
             f"(1 {settings.gain_error:+g}) u2.",
             "Without integral action, a gain error on u1 leaves a steady e1 of about gain_error u1_ref / k10 for "
             "the linear xi1 laws (LABC, cascade); NMPC re-plans from the measured state."]
    return Claim("d", "Robustness to measurement noise and to an input gain error", "(not claimed by the paper)",
                 "measured (no claim)", text, rule, table, notes)


def measure_claims(settings: ClaimsSettings = ClaimsSettings(),
                   progress: Callable[[str], None] | None = None) -> ClaimsReport:
    """Measure claims (a)-(d); see the module docstring."""
    say = progress or (lambda line: None)
    started = time.perf_counter()
    a, pe = persistent_excitation(say)
    b, paper = positioning(settings, say)
    c = computational_load(pe, say)
    d = robustness(settings, pe, say)
    return ClaimsReport(settings, [a, b, c, d], time.perf_counter() - started,
                        comparisons={**pe, "paper-positioning": paper})


def claims_markdown(report: ClaimsReport, command: str) -> str:
    """claims.md: each claim, its verdict, the rule, the evidence table and notes."""
    from labc.report.compare_report import markdown_cell

    s = report.settings
    lines = ["# The paper's claims, measured", "",
             f"Generated by `{command}` in {report.seconds:.0f} s (samples {s.samples}, NMPC samples "
             f"{s.nmpc_samples}, seed {s.seed}). Every verdict below is computed from the numbers in its table by "
             "the rule stated with it; rerun the command to check them. The controllers are described in "
             "`docs/controllers.md`.", ""]
    for claim in report.claims:
        lines += [f"## ({claim.key}) {claim.title}", "", f"Source: {claim.source}.", "",
                  f"**Verdict: {claim.verdict}.** {claim.finding}", "", f"Rule: {claim.rule}", ""]
        if claim.table:
            keys = list(claim.table[0])
            lines += ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
            for row in claim.table:
                lines.append("| " + " | ".join(markdown_cell(row.get(k)) for k in keys) + " |")
            lines.append("")
        for note in claim.notes:
            lines.append(f"- {note}")
        if claim.notes:
            lines.append("")
    return "\n".join(lines)


def claims_payload(report: ClaimsReport) -> dict[str, Any]:
    """claims.json: the same content as plain data."""
    import dataclasses

    return {"settings": dataclasses.asdict(report.settings), "seconds": report.seconds,
            "claims": [dataclasses.asdict(c) for c in report.claims]}


def write_claims(report: ClaimsReport, staging: Any, command: str, formats: tuple[str, ...] = ("png",)) -> list:
    """claims.md, claims.json and, per comparison, its compare files under ``comparisons/NAME``."""
    import json
    from pathlib import Path

    from labc.report.compare_report import write_comparison
    from labc.simulate.result import _jsonable

    staging = Path(staging)
    written = []
    for name, comparison in report.comparisons.items():
        folder = staging / "comparisons" / name
        folder.mkdir(parents=True, exist_ok=True)
        written += write_comparison(comparison, folder, f"labc compare {name}", formats)
    (staging / "claims.json").write_text(json.dumps(_jsonable(claims_payload(report)), indent=2, allow_nan=False)
                                         + "\n", encoding="utf-8")
    (staging / "claims.md").write_text(claims_markdown(report, command), encoding="utf-8")
    return written + [staging / "claims.json", staging / "claims.md"]
