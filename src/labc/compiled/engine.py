"""The compiled continuous engine: DOP853 and the closed loop in Numba kernels, the decisions shared.

:func:`run_compiled` integrates a :class:`~labc.simulate.loop.ClosedLoop` with the Numba port
of SciPy's DOP853 (:mod:`labc.compiled.dop853`, the same steps as SciPy's), the plant, the
controller and the references running in compiled kernels. Everything that is not arithmetic
of a step is the python engine's own code: the zeros of the denominator come from the shared
crossing analysis, and every stop (a zero that cannot be passed, a runaway, a failed step, a
threshold that trips) is decided by the same :class:`~labc.simulate.stops.StopRules`. The
kernel only checks, after each step, the conditions on which those rules act, and hands
control back when one holds. So both engines give the same statuses, zeros and messages, and
the same numbers to the last few bits.

Compiled today: the LABC law (any sacrificed-variable rule, input limits; exact derivatives),
and the baselines ``cascade`` (references that give xi2), ``sigma`` (whose zeros of xi1 are
not predicted: the kernel scans xi1 on every step's dense output and hands each step that may
cross zero to the shared scan) and ``flatness`` (a dynamic controller: the integrated state is
the loop's, the plant's then u1 and u1'; its zeros of u1 are predicted, as LABC's of D), each
on the chained form and on the planar machines (the PPR arm, the hovercraft; a model of other
parameters, limits on the machine's forces: :mod:`labc.compiled.machines`). A machine that
leaves the region of its map stops as ``left_region`` at the border located by the shared
rules on the step's dense output. Other pairs raise :class:`NotCompilable` and
:func:`labc.simulate` runs them on the python engine, saying so in a note.
"""

from __future__ import annotations

import contextlib
import time as _time
from collections.abc import Callable

import numpy as np

from labc.compiled.interrupts import deferred_interrupt
from labc.compiled.programs import CONST, POLY, TIME, TRUNC, UNTIL, NotCompilable, compile_references
from labc.outcome import Stop
from labc.simulate.continuous import DEFAULT_OUTPUT_STEP, ContinuousOptions, output_grid
from labc.simulate.loop import ClosedLoop
from labc.simulate.record import RunRecord, region_stop
from labc.simulate.stops import StopRules, interrupted

#: Accepted steps per call into the kernel: between calls the engine is responsive to Ctrl-C.
STEPS_PER_CALL = 2000


#: The compiled controllers: the law of each class (``labc.compiled.kernels.LAW_CODES``).
#: The baselines run continuous loops one at a time (not in the batch kernel).
BASELINES = ("cascade", "sigma", "flatness")
#: The length of the state each law's kernels integrate: the chained form's (or a machine's) six,
#: then the controller's own (the flatness law's u1 and u1').
LAW_STATES = {"labc": 6, "cascade": 6, "sigma": 6, "flatness": 8}
#: The compiled planar machines (``labc.compiled.machines``), by plant kind.
MACHINES = ("ppr", "hovercraft")


def compiled_plant(plant) -> str | None:
    """The compiled plant kind of a plant (``"chained"``, ``"ppr"``, ``"hovercraft"``), None if none.

    For their own classes only: a subclass may change the dynamics or the map.
    """
    from labc.plants.chained_form import ChainedForm
    from labc.plants.hovercraft import Hovercraft
    from labc.plants.ppr import PPRManipulator

    return {ChainedForm: "chained", PPRManipulator: "ppr", Hovercraft: "hovercraft"}.get(type(plant))


def _plant_fields(plant, K) -> list[float]:
    """A plant block of the header (``labc.compiled.kernels``): [kind code, lam, parameters...]."""
    kind = compiled_plant(plant)
    if kind == "ppr":
        values = [K.PLANT_PPR, plant.lam, plant.m1, plant.m2, plant.m3, plant.l]
    elif kind == "hovercraft":
        values = [K.PLANT_HOVERCRAFT, plant.lam, plant.m, plant.J, plant.d]
    else:
        values = [K.PLANT_CHAINED]
    return values + [0.0] * (K.PLANT_FIELDS - len(values))


def compiled_law(controller) -> str | None:
    """The compiled law of a controller (``"labc"``, ``"cascade"``, ``"sigma"``, ``"flatness"``), None if none.

    The baselines compile for their own classes only (a subclass may change ``evaluate``; a
    wrapper such as input limits changes the law).
    """
    from labc.controllers.cascade import CascadeController
    from labc.controllers.flatness import FlatnessController
    from labc.controllers.labc import LabcController
    from labc.controllers.sigma import SigmaController

    if isinstance(controller, LabcController):
        return "labc"
    if type(controller) is CascadeController:
        return "cascade"
    if type(controller) is SigmaController:
        return "sigma"
    if type(controller) is FlatnessController:
        return "flatness"
    return None


def check_compilable(loop: ClosedLoop, method: str = "DOP853", batch: bool = False) -> None:
    """Raise :class:`NotCompilable` when the compiled engine has no kernel for the loop or the method.

    Cheap (no Numba import): :func:`labc.simulate` asks before it loads any kernel.

    Parameters
    ----------
    loop : ClosedLoop
        The loop to run.
    method : str
        The integration method of the run.
    batch : bool
        For the compiled batch engine (the chained form only; one LABC epsilon per member allowed).
    """
    if method != "DOP853":
        raise NotCompilable(f"the compiled engine integrates with DOP853, not {method}")
    c = loop.controller
    kind = compiled_plant(loop.plant)
    if kind is None:
        name = loop.plant.kind or type(loop.plant).__name__
        if loop.plant.kind in ("chained", *MACHINES):  # a subclass of a compiled plant: it may change anything
            raise NotCompilable(f"plant {name!r} of class {type(loop.plant).__name__} (a subclass) has no compiled "
                                "kernel")
        raise NotCompilable(f"plant {name!r} has no compiled kernel")
    if kind == "chained":
        if compiled_plant(loop.model) != "chained":
            raise NotCompilable(f"the chained form with a model {type(loop.model).__name__!r} has no compiled kernel")
        if loop.input_limits is not None:
            raise NotCompilable("limits on the chained form's inputs given to the loop (not to the law) are not "
                                "compiled")
    else:
        if compiled_plant(loop.model) not in MACHINES:
            raise NotCompilable(f"plant {loop.plant.kind!r} with a model of type {type(loop.model).__name__!r} has "
                                "no compiled kernel")
        if batch:
            raise NotCompilable(f"the compiled batch engine runs the chained form, not plant {loop.plant.kind!r}")
    law = compiled_law(c)
    if law is None:
        inner = getattr(c, "inner", None)
        if inner is not None and compiled_law(inner) is not None:
            raise NotCompilable(f"controller {c.name or type(c).__name__!r} wrapped in {type(c).__name__} has no "
                                "compiled kernel")
        raise NotCompilable(f"controller {c.name or type(c).__name__!r} has no compiled kernel")
    if loop.n_states != LAW_STATES[law]:
        raise NotCompilable(f"the compiled {law} kernel integrates {LAW_STATES[law]} states, the loop has "
                            f"{loop.n_states} ({', '.join(loop.state_names)})")
    if law in BASELINES:
        if law == "cascade" and loop.references.xi2 is None:
            raise NotCompilable("controller 'cascade' is compiled for references that give xi2; here xi2_ref is "
                                "derived from xi1_ref and xi3_ref")
        return
    if c.derivatives != "exact":
        raise NotCompilable("backward differences need the sampled engine")
    if not batch and np.ndim(c.law.epsilon):
        raise NotCompilable("one epsilon per batch member is not compiled one run at a time")


def _law_parameters(law: str, c, K) -> dict[int, float]:
    """The header fields of a law's own parameters: {index: value}."""
    if law == "labc":
        g = c.gains
        return {K.F_K10: g.k10, K.F_K11: g.k11, K.F_K20: g.k20, K.F_K21: g.k21, K.F_K30: g.k30, K.F_K31: g.k31,
                K.F_REGULARISED: 1.0 if c.law.sacrificed != "ratio" else 0.0,
                K.F_U1_MAX: np.inf if c.law.u1_max is None else c.law.u1_max,
                K.F_U2_MAX: np.inf if c.law.u2_max is None else c.law.u2_max}  # F_EPS: per member, below
    if law == "cascade":
        q0, q1, q2, q3 = c.q
        return {K.F_CASCADE_K10: c.k10, K.F_CASCADE_K11: c.k11, K.F_CASCADE_Q0: q0, K.F_CASCADE_Q1: q1,
                K.F_CASCADE_Q2: q2, K.F_CASCADE_Q3: q3}
    if law == "flatness":
        a0, a1, a2, a3 = c.a
        b0, b1, b2, b3 = c.b
        return {K.F_FLAT_A0: a0, K.F_FLAT_A1: a1, K.F_FLAT_A2: a2, K.F_FLAT_A3: a3,
                K.F_FLAT_B0: b0, K.F_FLAT_B1: b1, K.F_FLAT_B2: b2, K.F_FLAT_B3: b3}
    g0, g1, g2, g3 = c.g
    return {K.F_SIGMA_LAM: c.lam, K.F_SIGMA_GAM: c.gam, K.F_SIGMA_G0: g0, K.F_SIGMA_G1: g1, K.F_SIGMA_G2: g2,
            K.F_SIGMA_G3: g3}


def compiled_parameters(loop: ClosedLoop, members: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The kernel parameters of a loop: (fparams, iparams), or :class:`NotCompilable`.

    fparams holds the law code, the fields the checks read, the law's parameters (LABC: the
    gains, the rule, epsilon and the limits; the baselines: their gains or coefficients), the
    plant block (a machine's kind and parameters, true and model, its theta_max and force
    limits), the reference values
    and the interpreter's stack, then the constants of the reference programs; iparams the
    programs of the references the law reads (which of them depend on time, their bounds,
    their instructions).

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    members : int, optional
        A batch of this many members: fparams gets one row per member (batched references
        and LABC's epsilon give each its own values); iparams, the same programs for all, one row.
    """
    check_compilable(loop, batch=members is not None)
    from labc.compiled import kernels as K  # Numba is imported only for a loop that compiles

    c = loop.controller
    law = compiled_law(c)
    eps = np.asarray(c.law.epsilon, dtype=float) if law == "labc" else np.zeros(())
    programs = compile_references(loop.references, K.LAW_REFERENCE_ORDERS[law])
    n_programs = len(programs.bounds) - 1
    if members is None and (eps.ndim or programs.consts.ndim > 1):
        raise NotCompilable("a batched loop (one epsilon or one plan per member) is not compiled one run at a time")
    if members is not None:
        if eps.size not in (1, members) or (programs.consts.ndim > 1 and programs.consts.shape[0] != members):
            raise NotCompilable(f"the loop's batch does not have {members} members")
    ops = programs.ops.copy()
    uses_const = np.isin(ops[0::2], (CONST, POLY, TRUNC, UNTIL))
    ops[1::2] = np.where(uses_const, ops[1::2] + K.F_HEADER, ops[1::2])  # constants sit after the header
    # Programs that read the time are run at every evaluation; the others are filled in once.
    # LABC: xi2_ref and its derivatives enter the law with the planned rule only (zeros otherwise).
    # The other laws read xi2_ref only when it is their input (the cascade law); sigma reads no reference.
    reads_xi2 = law == "cascade" or (law == "labc" and c.law.sacrificed == "planned")
    law_programs = n_programs if reads_xi2 else programs.layout.index(("xi2", 0))
    reads_time = np.isin(programs.ops[0::2], (TIME, TRUNC, UNTIL))
    starts = programs.bounds // 2  # instruction index of each program's start (no program is empty)
    varying = [p for p in range(law_programs) if reads_time[starts[p]:starts[p + 1]].any()]
    bounds = np.full(K.N_PROGRAMS + 1, programs.bounds[-1])  # a law with fewer programs: empty ones after
    bounds[:n_programs + 1] = programs.bounds
    iparams = np.zeros(K.I_HEADER + len(ops), dtype=np.int64)
    iparams[0] = len(varying)
    iparams[K.I_VARYING:K.I_VARYING + len(varying)] = varying
    iparams[K.I_BOUNDS:K.I_HEADER] = bounds + K.I_HEADER
    iparams[K.I_HEADER:] = ops
    rows = 1 if members is None else members
    fparams = np.zeros((rows, K.F_HEADER + programs.consts.shape[-1]))
    fparams[:, K.F_LAW] = K.LAW_CODES[law]
    for index, value in _law_parameters(law, c, K).items():
        fparams[:, index] = value
    if law == "labc":
        fparams[:, K.F_EPS] = eps.reshape(-1)
    fparams[:, K.F_XI2_GIVEN] = 0.0 if loop.references.xi2 is None else 1.0
    limits = np.full(2, np.inf) if loop.input_limits is None else loop.input_limits
    fparams[:, K.F_INPUT_MAX1], fparams[:, K.F_INPUT_MAX2] = limits[0], limits[1]
    fparams[:, K.F_THETA_MAX] = getattr(loop.plant, "theta_max", np.inf)
    fparams[:, K.F_TRUE:K.F_TRUE + K.PLANT_FIELDS] = _plant_fields(loop.plant, K)
    fparams[:, K.F_MODEL:K.F_MODEL + K.PLANT_FIELDS] = _plant_fields(loop.model, K)
    fparams[:, K.F_HEADER:] = programs.consts
    fparams[:, K.F_REFS_TIME] = np.nan  # no time yet: the first evaluation runs the programs
    constant = [p for p in range(law_programs) if p not in varying]
    for row in fparams:
        for p in constant:
            row[K.F_SCRATCH + p] = K.reference_value(iparams, row, p, 0.0)
    return (fparams[0] if members is None else fparams), iparams


#: The state each compiled law divides by, where its zeros are not predicted: the engine scans
#: it on every step's dense output (as the python engine scans the denominator signal). On a
#: machine the kernel's scanned function maps the state to that chained coordinate first.
SCANNED_STATE = {"sigma": 0}


def run_compiled(
    loop: ClosedLoop,
    x0: np.ndarray,
    t_span: tuple[float, float],
    options: ContinuousOptions | None = None,
    times: np.ndarray | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunRecord:
    """Integrate a closed loop with the compiled engine (same arguments and result as the python engine).

    Raises
    ------
    NotCompilable
        The loop (plant, controller, references) or the method has no compiled form.
    """
    options = options or ContinuousOptions()
    check_compilable(loop, options.method)
    fp, ip = compiled_parameters(loop)  # before the kernels load: a reference may not compile
    import numba

    from labc.compiled import dop853
    from labc.compiled import kernels as K
    from labc.compiled.loops import law_kernels, scanned_kernel
    from labc.simulate.stops import SCAN_POINTS

    t0, t1 = float(t_span[0]), float(t_span[1])
    n = loop.n_states  # the plant's states, then the controller's own
    y = np.array(x0, dtype=float)
    if y.shape != (n,):
        raise ValueError(f"x0: expected the loop's {n} states ({', '.join(loop.state_names)}), got shape {y.shape}")
    y0 = y.copy()
    grid = output_grid(t0, t1, options.output_step or DEFAULT_OUTPUT_STEP) if times is None else \
        np.asarray(times, dtype=float)
    with deferred_interrupt():  # the prediction's grid kernels compile or load on the first run
        rules = StopRules(loop, t0, y0, t1, options.rtol, options.atol, options.divergence_bound,
                          options.max_xi2_ez, compiled_prediction=True)
    law = compiled_law(loop.controller)
    scan = -1  # the zeros of the denominator are predicted (LABC, flatness), or it has none (cascade)
    if rules.info is not None and not rules.predicted:
        if law not in SCANNED_STATE:
            raise NotCompilable(f"the zeros of {rules.info.denominator} are not predicted for this loop")
        scan = SCANNED_STATE[law]
    plant = "chained" if compiled_plant(loop.plant) == "chained" else "machine"
    with deferred_interrupt():  # compiling or loading the kernels: a Ctrl-C waits until they are ready
        rhs, check = law_kernels(law, plant)
        scanned = scanned_kernel(law, plant)
    simulator = {"kind": "continuous", "engine": "compiled", "method": "DOP853", "rtol": options.rtol,
                 "atol": options.atol, "max_step": options.max_step, "numba": numba.__version__}
    y_out = np.empty((len(grid), n))
    extra_t: list[float] = []
    extra_y: list[np.ndarray] = []
    i_out = 0

    def record(stopped: Stop | None) -> RunRecord:
        t_all = np.concatenate([grid[:i_out], extra_t]) if extra_t else grid[:i_out]
        y_all = np.vstack([y_out[:i_out], *[e[None, :] for e in extra_y]]) if extra_y else y_out[:i_out]
        if len(t_all) == 0:
            t_all, y_all = np.array([t0]), y0[None, :]
        return rules.record(t_all, y_all, stopped, simulator)

    def stop_row(t: float, state: np.ndarray) -> None:
        last = extra_t[-1] if extra_t else (grid[i_out - 1] if i_out else -np.inf)
        if last < t:
            extra_t.append(float(t))
            extra_y.append(np.array(state, dtype=float))

    stop = rules.at_start(t0, y0, rules.evaluate(t0, y0))
    if stop is not None:
        stop_row(t0, y0)
        return record(stop)
    fp[K.F_GUARD] = rules.guard if rules.watches_ratio else -1.0
    fp[K.F_BOUND] = options.divergence_bound
    max_step = np.inf if options.max_step is None else float(options.max_step)
    try:
        with deferred_interrupt():  # the integrator's first call compiles or loads it
            f, h = dop853.initial_state(rhs, fp, ip, t0, y, t1, options.rtol, options.atol, max_step, 0.0)
    except KeyboardInterrupt:
        stop_row(t0, y0)
        return record(interrupted(t0))
    work = dop853.work_array(n)
    zeros = list(rules.upcoming) if rules.predicted else []
    stop_times = np.array([z.time for z in zeros] + [np.inf])
    i_stop = 0
    n_fev = 1
    started = _time.monotonic()
    t = t0
    scratch = np.empty(n)

    def dense(s: float) -> np.ndarray:
        dop853.dense_eval(work, t_old, t - t_old, s, scratch)
        return scratch.copy()

    def rows_until(j: int) -> int:
        """The number of output rows when the run ends in the last step before row ``j``: the rows the
        kernel held back (at a stop time it passed) from the step's dense output, later ones dropped."""
        for k in range(i_out, j):
            dop853.dense_eval(work, t_old, t - t_old, grid[k], y_out[k])
        return j

    first = True
    try:
        while True:
            with deferred_interrupt() if first else contextlib.nullcontext():  # the first call compiles it
                first = False
                status, t, t_old, h, i_out, _, _, fev, code = dop853.advance(
                    rhs, check, fp, ip, t, y, f, h, t1, options.rtol, options.atol,
                    max_step, STEPS_PER_CALL, grid, i_out, y_out, stop_times, i_stop, work, scan, SCAN_POINTS,
                    scanned)
            n_fev += fev
            if status == -1:
                y_old = dense(t_old) if t_old < t else y.copy()
                stop_row(t, y)
                return record(rules.failed(t, y.copy(), t_old if t_old < t else None, y_old,
                                           "Required step size is less than spacing between numbers.", "DOP853"))
            if code == K.LEFT_REGION and status in (2, 3, 4):
                # The machine left its map's region in this step: the python engine's order of decisions
                # (run_continuous): the border on the step's dense output, the zeros before it, the stop.
                t_border = rules.border_crossed(t_old, t, y, dense)
                if t_border is not None:
                    y_old = dense(t_old)
                    for z in rules.passed(t_old, t_border, dense):
                        stop = rules.judge_passed(z, dense, t_old, y_old)
                        if stop is not None:
                            i_out = rows_until(int(np.searchsorted(grid, z.time, side="left")))
                            stop_row(t_old, y_old)
                            return record(stop)
                    i_out = rows_until(int(np.searchsorted(grid, t_border, side="right")))
                    y_border = dense(t_border)
                    stop_row(t_border, y_border)
                    return record(region_stop(loop, t_border, y_border, detected_at=t,
                                              zero=rules.zero_ahead(t_border, t1)))
            if status == 3:  # the step went over a predicted zero of the denominator
                z = zeros[i_stop]
                i_stop += 1
                if z in rules.upcoming:
                    rules.upcoming.remove(z)
                y_old = dense(t_old)
                stop = rules.judge_passed(z, dense, t_old, y_old)
                if stop is not None:
                    stop_row(t_old, y_old)
                    return record(stop)
                if code == 0:
                    continue
            if status == 4:  # the scanned denominator may cross zero in the step: the shared scan decides
                y_old = dense(t_old)
                for z in rules.passed(t_old, t, dense):
                    stop = rules.judge_passed(z, dense, t_old, y_old)
                    if stop is not None:
                        i_out = min(i_out, int(np.searchsorted(grid, z.time, side="left")))  # rows before the zero
                        stop_row(t_old, y_old)
                        return record(stop)
                if code == 0:
                    if t >= t1:
                        return record(None)
                    continue
            if status in (2, 3, 4):  # a runaway, or the ratio past its threshold: the shared rules decide
                stop = rules.after_step(t_old, dense(t_old), t, y.copy(), rules.evaluate(t, y))
                if stop is not None:
                    stop_row(t, y)
                    return record(stop)
                fp[K.F_GUARD] = rules.guard
                if t >= t1:
                    return record(None)
                continue
            if progress is not None:
                progress(t)
            if status == 0:
                return record(None)
            if options.wall_time is not None and _time.monotonic() - started > options.wall_time:
                stop_row(t, y)
                return record(rules.gave_up(t, y.copy(), options.wall_time, "DOP853", options.rtol, n_fev))
    except KeyboardInterrupt:
        return record(interrupted(float(grid[i_out - 1]) if i_out else t0))
