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

Compiled today: the LABC law (any sacrificed-variable rule, input limits; exact derivatives)
on the chained form. Other pairs raise :class:`NotCompilable` and :func:`labc.simulate` runs
them on the python engine, saying so in a note.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable

import numpy as np

from labc.compiled.programs import CONST, POLY, TIME, TRUNC, UNTIL, NotCompilable, compile_references
from labc.outcome import Stop
from labc.simulate.continuous import DEFAULT_OUTPUT_STEP, ContinuousOptions, output_grid
from labc.simulate.loop import ClosedLoop
from labc.simulate.record import RunRecord
from labc.simulate.stops import StopRules, interrupted

#: Accepted steps per call into the kernel: between calls the engine is responsive to Ctrl-C.
STEPS_PER_CALL = 2000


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
        For the compiled batch engine (one epsilon per member allowed).
    """
    from labc.controllers.labc import LabcController
    from labc.plants.chained_form import ChainedForm

    if method != "DOP853":
        raise NotCompilable(f"the compiled engine integrates with DOP853, not {method}")
    c = loop.controller
    if type(loop.plant) is not ChainedForm:
        raise NotCompilable(f"plant {loop.plant.kind or type(loop.plant).__name__!r} has no compiled kernel")
    if not isinstance(c, LabcController):
        raise NotCompilable(f"controller {c.name or type(c).__name__!r} has no compiled kernel")
    if c.derivatives != "exact":
        raise NotCompilable("backward differences need the sampled engine")
    if not batch and np.ndim(c.law.epsilon):
        raise NotCompilable("one epsilon per batch member is not compiled one run at a time")


def compiled_parameters(loop: ClosedLoop, members: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The kernel parameters of a loop: (fparams, iparams), or :class:`NotCompilable`.

    fparams holds the gains, the rule, epsilon and the limits, the reference values and the
    interpreter's stack, then the constants of the reference programs; iparams the programs
    (which of them depend on time, their bounds, their instructions).

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    members : int, optional
        A batch of this many members: fparams gets one row per member (batched references
        and epsilon give each its own values); iparams, the same programs for all, one row.
    """
    check_compilable(loop, batch=members is not None)
    from labc.compiled import kernels as K  # Numba is imported only for a loop that compiles

    c = loop.controller
    eps = np.asarray(c.law.epsilon, dtype=float)
    programs = compile_references(loop.references, K.REFERENCE_ORDERS)
    if members is None and (eps.ndim or programs.consts.ndim > 1):
        raise NotCompilable("a batched loop (one epsilon or one plan per member) is not compiled one run at a time")
    if members is not None:
        if eps.size not in (1, members) or (programs.consts.ndim > 1 and programs.consts.shape[0] != members):
            raise NotCompilable(f"the loop's batch does not have {members} members")
    ops = programs.ops.copy()
    uses_const = np.isin(ops[0::2], (CONST, POLY, TRUNC, UNTIL))
    ops[1::2] = np.where(uses_const, ops[1::2] + K.F_HEADER, ops[1::2])  # constants sit after the header
    # Programs that read the time are run at every evaluation; the others are filled in once.
    # xi2_ref and its derivatives enter the law with the planned rule only (zeros otherwise).
    law_programs = K.N_PROGRAMS if c.law.sacrificed == "planned" else K.XI2_PROGRAM
    codes = programs.ops[0::2]
    varying = [p for p in range(law_programs)
               if np.isin(codes[programs.bounds[p] // 2:programs.bounds[p + 1] // 2], (TIME, TRUNC, UNTIL)).any()]
    iparams = np.zeros(K.I_HEADER + len(ops), dtype=np.int64)
    iparams[0] = len(varying)
    iparams[K.I_VARYING:K.I_VARYING + len(varying)] = varying
    iparams[K.I_BOUNDS:K.I_HEADER] = programs.bounds + K.I_HEADER
    iparams[K.I_HEADER:] = ops
    rows = 1 if members is None else members
    fparams = np.zeros((rows, K.F_HEADER + programs.consts.shape[-1]))
    g = c.gains
    fparams[:, [K.F_K10, K.F_K11, K.F_K20, K.F_K21, K.F_K30, K.F_K31]] = [g.k10, g.k11, g.k20, g.k21, g.k30, g.k31]
    fparams[:, K.F_REGULARISED] = 1.0 if c.law.sacrificed != "ratio" else 0.0
    fparams[:, K.F_EPS] = eps.reshape(-1)
    fparams[:, K.F_U1_MAX] = np.inf if c.law.u1_max is None else c.law.u1_max
    fparams[:, K.F_U2_MAX] = np.inf if c.law.u2_max is None else c.law.u2_max
    fparams[:, K.F_XI2_GIVEN] = 0.0 if loop.references.xi2 is None else 1.0
    fparams[:, K.F_HEADER:] = programs.consts
    fparams[:, K.F_REFS_TIME] = np.nan  # no time yet: the first evaluation runs the programs
    constant = [p for p in range(law_programs) if p not in varying]
    for row in fparams:
        for p in constant:
            row[K.F_SCRATCH + p] = K.reference_value(iparams, row, p, 0.0)
    return (fparams[0] if members is None else fparams), iparams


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
    from labc.compiled.loops import labc_chained_check, labc_chained_rhs

    t0, t1 = float(t_span[0]), float(t_span[1])
    y = np.array(x0, dtype=float)
    y0 = y.copy()
    grid = output_grid(t0, t1, options.output_step or DEFAULT_OUTPUT_STEP) if times is None else \
        np.asarray(times, dtype=float)
    rules = StopRules(loop, t0, y0, t1, options.rtol, options.atol, options.divergence_bound, options.max_xi2_ez)
    simulator = {"kind": "continuous", "engine": "compiled", "method": "DOP853", "rtol": options.rtol,
                 "atol": options.atol, "max_step": options.max_step, "numba": numba.__version__}
    y_out = np.empty((len(grid), len(y)))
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
    f, h = dop853.initial_state(labc_chained_rhs, fp, ip, t0, y, t1, options.rtol, options.atol, max_step, 0.0)
    work = dop853.work_array(len(y))
    zeros = list(rules.upcoming) if rules.predicted else []
    stop_times = np.array([z.time for z in zeros] + [np.inf])
    i_stop = 0
    n_fev = 1
    started = _time.monotonic()
    t = t0
    scratch = np.empty(len(y))

    def dense(s: float) -> np.ndarray:
        dop853.dense_eval(work, t_old, t - t_old, s, scratch)
        return scratch.copy()

    try:
        while True:
            status, t, t_old, h, i_out, _, _, fev, code = dop853.advance(
                labc_chained_rhs, labc_chained_check, fp, ip, t, y, f, h, t1, options.rtol, options.atol,
                max_step, STEPS_PER_CALL, grid, i_out, y_out, stop_times, i_stop, work)
            n_fev += fev
            if status == -1:
                y_old = dense(t_old) if t_old < t else y.copy()
                stop_row(t, y)
                return record(rules.failed(t, y.copy(), t_old if t_old < t else None, y_old,
                                           "Required step size is less than spacing between numbers.", "DOP853"))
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
            if status in (2, 3):  # a runaway, or the ratio past its threshold: the shared rules decide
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
