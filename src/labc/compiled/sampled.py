"""The compiled sampled engine: the digital controller's sample loop in a Numba kernel, the decisions shared.

:func:`run_compiled_sampled` runs what :func:`labc.simulate.sampled.run_sampled` runs, sample
by sample: the law evaluated with its memory (the backward differences of a digital LABC
controller, :func:`labc.controllers.labc_core.backward_differences_core`), the input held
over the sample (the chained form's exact flow,
:func:`labc.plants.chained_form.zero_order_hold_core`; a machine's RK4 sub-steps,
:func:`labc.plants.base.rk4_stage_core` on the machine's own dynamics). Every formula is the
python engine's scalar-core function, compiled.

Every decision is the python engine's own: the kernel writes the samples into the arrays of
a :class:`~labc.simulate.sampled.SampledRun` and returns at any sample where that run's
:meth:`~labc.simulate.sampled.SampledRun.decide` could end the run (a definite sign change
of the denominator when zeros stop the run, a non-finite input, a state or an input past
the divergence bound) and where a hold leaves a machine's region; Python then decides with
the shared code and either stops or resumes the kernel. Signals, summary and zeros come out
of the same :meth:`~labc.simulate.sampled.SampledRun.record`.

Compiled: the LABC law (any sacrificed-variable rule, input limits, exact derivatives or
backward differences) on the chained form and on the planar machines (the PPR arm, the
hovercraft; a model of other parameters, limits on the machine's forces), and on the chained
form under :class:`~labc.controllers.perturb.MeasurementNoise` (its noise drawn by its own
:meth:`~labc.controllers.perturb.MeasurementNoise.noise`, sample by sample with the python
engine's calls, before the kernel runs those samples). Not compiled: the noise on a machine,
measured in its coordinates (the map back takes NumPy's arctan, which differs from the C
library's in the last bit), the baselines and other controllers. Anything else raises
:class:`~labc.compiled.programs.NotCompilable`, and :func:`labc.simulate` runs it on the
python engine.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import numpy as np

from labc.compiled.interrupts import deferred_interrupt
from labc.compiled.programs import NotCompilable
from labc.simulate.loop import ClosedLoop, LoopStep
from labc.simulate.record import RunRecord
from labc.simulate.sampled import SampledOptions, SampledRun

#: Samples per call into the kernel without a progress callback: between calls the engine is
#: responsive to Ctrl-C (with one, the kernel returns at every sample the python engine reports).
SAMPLES_PER_CALL = 20000

# The kernel's integer state (``si``): the next sample, the last definite sample of the
# denominator, the backward differences' count of past samples, whether sample I_K is already
# evaluated (and decided), the number of samples, zeros stop the run, noise on the chained
# state (1) or none (0), backward differences, RK4
# sub-steps of a machine's hold, the plant (0 chained form, 1 a machine).
(I_K, I_LAST_DEFINITE, I_COUNT, I_EVALUATED, I_N, I_STOP_AT_ZEROS, I_NOISE, I_BACKWARD, I_SUBSTEPS,
 I_MACHINE) = range(10)
I_FIELDS = 10
# Its float state (``sf``): xi2_ez at the two samples before, T0, the divergence bound.
(S_Z1, S_Z2, S_T0, S_BOUND) = range(4)
S_FIELDS = 4
#: The kernel's return codes: the samples asked for are done; sample ``si[I_K]`` needs a decision
#: (:meth:`SampledRun.decide`); the hold from sample ``si[I_K]`` left the machine's region.
DONE, DECIDE, LEFT_REGION = range(3)


def _compiled_law(loop: ClosedLoop):
    """The LABC controller of the loop (inside a :class:`MeasurementNoise`, if any), and the noise or None."""
    from labc.controllers.labc import LabcController
    from labc.controllers.perturb import MeasurementNoise

    c = loop.controller
    noise = None
    if type(c) is MeasurementNoise:
        noise, c = c, c.inner
    if type(c) is not LabcController:
        name = c.name or type(c).__name__
        if noise is not None:
            raise NotCompilable(f"controller {name!r} under measurement noise has no compiled sampled kernel")
        inner = getattr(c, "inner", None)
        if inner is not None and type(inner) is LabcController:
            raise NotCompilable(f"controller {name!r} wrapped in {type(c).__name__} has no compiled sampled kernel")
        raise NotCompilable(f"controller {name!r} has no compiled sampled kernel (the LABC law has)")
    return c, noise


def check_sampled_compilable(loop: ClosedLoop) -> None:
    """Raise :class:`NotCompilable` when the compiled sampled engine has no kernel for the loop.

    Cheap (no Numba import): :func:`labc.simulate` asks before any kernel loads.
    """
    from labc.compiled.engine import MACHINES, check_compilable, compiled_plant
    from labc.plants.base import Plant

    c, noise = _compiled_law(loop)
    kind = compiled_plant(loop.plant)
    if kind in MACHINES and type(loop.plant).hold_step is not Plant.hold_step:
        raise NotCompilable(f"plant {loop.plant.kind!r} holds its input with its own hold_step")
    if noise is not None and noise.plant is not None:
        # Its map back to chained coordinates takes NumPy's arctan, which differs from the C library's (Numba's)
        # in the last bit for about 1 value in 1000: the compiled run would not be the python run.
        raise NotCompilable(f"measurement noise in the coordinates of plant {noise.plant.kind!r} is not compiled "
                            "(NumPy's arctan in its map differs from Numba's in the last bit)")
    check_compilable(_exact_twin(loop, c))


def _exact_twin(loop: ClosedLoop, c) -> ClosedLoop:
    """The loop with the LABC law's exact-derivative twin (same gains, rule, limits): what the
    continuous engine's parameter packing reads (the backward differences are the kernel's own)."""
    from labc.controllers.labc import LabcController

    return loop.with_parts(controller=LabcController(c.gains, c.law))


def run_compiled_sampled(
    loop: ClosedLoop,
    x0: np.ndarray,
    t_span: tuple[float, float],
    options: SampledOptions,
    progress: Callable[[float], None] | None = None,
) -> RunRecord:
    """Simulate a digital controller with the compiled sampled engine (as :func:`run_sampled`).

    Parameters
    ----------
    loop : ClosedLoop
        Plant, controller and references.
    x0 : ndarray, shape (n_states,)
        Initial plant state.
    t_span : tuple of float
        ``(t0, t1)``, seconds.
    options : SampledOptions
        Sample time, what to do at a singularity, output spacing.
    progress : callable, optional
        Called with the time reached, at the samples the python engine reports.

    Returns
    -------
    RunRecord
        The python engine's record of the same run.

    Raises
    ------
    NotCompilable
        The loop has no compiled sampled kernel.
    ScenarioError
        The options are wrong (the python engine's messages).
    """
    check_sampled_compilable(loop)
    run = SampledRun(loop, x0, t_span, options)
    c, noise = _compiled_law(loop)
    from labc.compiled.engine import compiled_parameters, compiled_plant

    twin = _exact_twin(loop, c)
    fp, ip = compiled_parameters(twin)  # before the kernel loads: a reference may not compile
    if tuple(c.signal_names) != ("xi2_ez", "D", "N") or loop.n_states != 6:
        raise NotCompilable("the compiled sampled kernel writes the LABC signals xi2_ez, D, N of six states")
    import numba

    machine = compiled_plant(loop.plant) != "chained"
    si = np.zeros(I_FIELDS, dtype=np.int64)
    sf = np.zeros(S_FIELDS)
    si[I_LAST_DEFINITE] = -1
    si[I_N] = run.n
    si[I_STOP_AT_ZEROS] = options.on_singularity == "stop"
    si[I_MACHINE] = machine
    si[I_SUBSTEPS] = max(1, int(loop.plant.hold_substeps)) if machine else 0
    sf[S_T0] = run.T0
    sf[S_BOUND] = options.divergence_bound
    memory = loop.controller.initial_memory(run.t0, loop.controller_state(run.X[0]))
    first_noise = 0
    if noise is not None:
        first_noise, memory = memory
        si[I_NOISE] = 1
    if c.derivatives == "backward":
        si[I_BACKWARD] = 1
        si[I_COUNT], sf[S_Z1], sf[S_Z2] = memory
    # The kernel writes the signals into one array; the run reads them through its columns.
    signals = np.full((run.n, 3), np.nan)
    run.S = {name: signals[:, j] for j, name in enumerate(c.signal_names)}
    drawn = np.full((run.n if noise is not None else 0, 6), np.nan)
    simulator = {**run.simulator("compiled"), "numba": numba.__version__}
    with deferred_interrupt():  # compiling or loading the kernel: a Ctrl-C waits until it is ready
        from labc.compiled.sampled_kernel import sampled_advance
    chunk = run.every if progress is not None else SAMPLES_PER_CALL
    t, X, U = run.t, run.X, run.U
    first = True
    reporting = None
    try:
        while si[I_K] < run.n:
            k = int(si[I_K])
            # With progress the calls end after the samples the python engine reports (0, every, 2 every, ...).
            end = min(run.n, -(-k // chunk) * chunk + 1 if progress is not None else k + chunk)
            if noise is not None:
                for j in range(k, end):
                    if np.isnan(drawn[j, 0]):
                        drawn[j] = noise.noise(first_noise + j, ())
            with deferred_interrupt() if first else contextlib.nullcontext():  # its first call may compile it
                first = False
                code = sampled_advance(fp, ip, si, sf, t, X, U, signals, drawn, end)
            if code == DECIDE:
                k = int(si[I_K])
                run.last_definite = int(si[I_LAST_DEFINITE])
                if run.decide(k):
                    break
                si[I_LAST_DEFINITE] = run.last_definite
                continue  # the kernel holds from sample k on (si[I_EVALUATED] is set)
            if code == LEFT_REGION:
                k = int(si[I_K])
                run.left_region(k, LoopStep(u=U[k].copy(), evaluation=_evaluation(U[k], run, k)))
                break
            if progress is not None and (int(si[I_K]) - 1) % run.every == 0:
                reporting = int(si[I_K]) - 1  # as the python engine: a Ctrl-C while reporting k keeps 0..k-1
                progress(float(t[reporting]))
                reporting = None
    except KeyboardInterrupt:
        run.interrupted(int(si[I_K]) if reporting is None else reporting)
    return run.record(simulator)


def _evaluation(u: np.ndarray, run: SampledRun, k: int):
    """The controller's evaluation at sample ``k`` as the python engine holds it (for a hold from there)."""
    from labc.controllers.base import Evaluation

    return Evaluation(u=u.copy(), signals={name: values[k] for name, values in run.S.items()})
