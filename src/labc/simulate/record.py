"""What an engine hands back: the rows it computed, how the run ended, and the zeros it met.

Engines do not compute metrics or write files; :func:`labc.simulate.finish.finish_result`
turns a :class:`RunRecord` into a :class:`~labc.simulate.result.Result` the same way for
every engine.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labc.analysis.crossings import EPS, Zero, find_zeros, stops_run, verdict
from labc.outcome import DIVERGENCE_BOUND, Status, Stop


@dataclass
class RunRecord:
    """The raw outcome of one engine run.

    Attributes
    ----------
    signals : dict of str to ndarray
        Every column of the loop, one row per output time.
    summary_signals : dict of str to ndarray or None
        The rows the summary is computed from when they differ from ``signals`` (a sampled
        run outputs every m-th sample but is summarised on all of them).
    status : Status
        How the run ended.
    stop : Stop or None
        Why it ended, when it did not complete.
    zeros : list of Zero
        The zeros of the controller's denominator met on the way, judged.
    notes : list of str
        Things a reader should know (a threshold that tripped without a crossing, ...).
    simulator : dict
        The engine and its settings, for the metadata.
    """

    signals: dict[str, np.ndarray]
    status: Status
    stop: Stop | None
    zeros: list[Zero] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    simulator: dict[str, Any] = field(default_factory=dict)
    summary_signals: dict[str, np.ndarray] | None = None


def beyond_core(value: float, bound: float) -> bool:
    """:func:`runaway` for one value, in the arithmetic the compiled kernels compile (``math`` only)."""
    return not (math.isfinite(value) and abs(value) <= bound)


def runaway(values: np.ndarray, bound: float) -> np.ndarray:
    """Where values are non-finite or past ``bound`` in magnitude: the one divergence rule of every engine
    (:func:`beyond_core` for one value, in the kernels)."""
    values = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(values) | (np.abs(values) > bound)


def first_bad(names: tuple[str, ...], values: np.ndarray, bound: float) -> tuple[str, float] | None:
    """The first named component that is non-finite or past ``bound`` in magnitude (None if none)."""
    values = np.asarray(values, dtype=float).reshape(-1)
    bad = runaway(values, bound)
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[0])
    return names[i % len(names)], float(values[i])


def divergence_stop(t: float, name: str, value: float, bound: float, state: np.ndarray) -> Stop:
    """The :class:`Stop` of a run in which ``name`` became non-finite or passed ``bound``."""
    what = f"{name} = {value:.3e} passed the divergence bound {bound:.3g}" if np.isfinite(value) else \
        f"{name} became {value}"
    return Stop(Status.DIVERGED, float(t), f"diverged at t = {t:.4f} s: {what}; the closed loop is unstable here "
                f"(try other gains or initial state; raise simulation.divergence_bound if such "
                f"values are genuine)", quantity=name, value=value, detected_at=float(t),
                state=[float(v) for v in np.ravel(state)])


def region_stop(loop: Any, t: float, state: np.ndarray, detected_at: float | None = None,
                zero: Zero | None = None) -> Stop:
    """The :class:`Stop` of a run whose plant reached the border of its map's region at ``t`` (state there).

    ``zero``: the controller's next predicted zero of its denominator, when it is close
    enough to be what drove the plant there (the message says so).
    """
    plant = loop.plant
    x = np.ravel(loop.split(np.asarray(state, dtype=float))[0])
    name = plant.validity_signal
    value = float(x[plant.state_names.index(name)]) if name in plant.state_names else None
    message = plant.left_region_message(float(t), x)
    details: dict[str, Any] = {"validity": plant.validity}
    if zero is not None:
        info = loop.controller.singularity
        message += (f"; {info.denominator} has a predicted zero at t = {zero.time:.4f} s, "
                    f"{zero.time - t:.3g} s later, where {info.ratio} = {info.numerator}/{info.denominator} grows "
                    "without bound: the controller's singularity is what drives the machine to the limit")
        details["next_zero"] = zero.time
    message += f"; {plant.left_region_advice()}"
    return Stop(Status.LEFT_REGION, float(t), message, quantity=name, value=value,
                detected_at=float(t if detected_at is None else detected_at), state=[float(v) for v in np.ravel(state)],
                details=details)


def border_time(margin: Callable[[float], float], t_in: float, t_out: float) -> float:
    """Where a margin positive at ``t_in`` and not at ``t_out`` reaches zero, by bisection (to rounding).

    The time returned has a positive margin (the last instant inside), within rounding of the border.
    """
    a, b = float(t_in), float(t_out)
    for _ in range(200):
        m = 0.5 * (a + b)
        if m <= a or m >= b:
            break
        if margin(m) > 0:
            a = m
        else:
            b = m
    return a


def singular_stop(loop: Any, zero: Zero, detected_at: float, state: np.ndarray, den: float | None,
                  num: float | None) -> Stop:
    """The :class:`Stop` of a run that met a zero of its controller's denominator it cannot pass."""
    info = loop.controller.singularity
    d, n, r = info.denominator, info.numerator, info.ratio
    xi = np.ravel(loop.chained(np.asarray(state, dtype=float))) if loop.has_chained else np.ravel(state)
    where = ", ".join(f"{v:.6g}" for v in xi[:3])
    rates = ", ".join(f"{v:.6g}" for v in xi[3:6])
    state_text = f"xi = ({where}), xi_dot = ({rates})" if loop.has_chained else f"x = ({where})"
    N = zero.numerator if zero.numerator is not None else num
    if zero.kind == "crossing":
        event = f"{d} = xi1'' crosses zero" if d == "D" else f"{d} crosses zero"
    elif zero.kind == "tangency":
        event = f"{d} touches zero"
    else:
        event = f"{d} stays at zero (within rounding) from t = {zero.time:.4f} s to {zero.end:.4f} s"
    n_text = "undefined" if N is None or not np.isfinite(N) else f"{N:.3e}"
    if zero.verdict == "singular":
        what = f"{event} while {n} = {n_text} does not vanish, so {r} = {n}/{d} is unbounded"
    elif N == 0.0:
        what = f"{event} while {n} = 0 too: {r} = {n}/{d} is 0/0 there (verdict: undetermined)"
    else:
        err = zero.numerator_noise if zero.numerator_noise is not None else float("nan")
        what = (f"{event} while {n} = {n_text} is within its error ({err:.1e}) of zero: whether "
                f"{r} = {n}/{d} stays bounded cannot be decided in floating point (verdict: undetermined)")
    hint = ("try other gains or initial state (labc design --search), a [plan], law.sacrificed = 'damped', or the "
            "sampled controller with simulation.on_singularity = 'continue'") if d == "D" else \
        "try other gains or initial state"
    if zero.kind != "crossing" and zero.time <= detected_at and d == "D" and zero.time == 0.0:
        if loop.task == "positioning" and np.all(np.abs(xi[:6]) == 0.0):
            hint = "the state starts at the target (the origin, at rest): there is nothing to position"
        elif loop.task == "positioning":
            hint = ("the initial state makes D = k11 e1' + k10 e1 = 0 at t = 0: start with another xi1 or xi1', "
                    "change k10 or k11, or use a [plan]")
        else:
            hint = ("a constant xi1 reference started on gives D = 0: give xi1_ref a non-zero second derivative, "
                    "start off it, or use a [plan]")
    at = f"; at t = {detected_at:.4f} s {state_text}" + (f", {d} = {den:.3e}" if den is not None else "")
    remark = " (the paper's Remark 2)" if d == "D" else ""  # Remark 2 is about LABC's D
    message = f"singularity at t = {zero.time:.4f} s: {what}{remark}{at}; {hint}"
    return Stop(Status.SINGULAR, float(zero.time), message, quantity=d, value=den, detected_at=float(detected_at),
                state=[float(v) for v in np.ravel(state)],
                details={"D": den, "N": N, "verdict": zero.verdict, "kind": zero.kind,
                         "N_error": zero.numerator_noise})


def judge(loop: Any, zero: Zero, t: float, x: np.ndarray, rtol: float, atol: float,
          references: Any = None) -> Zero:
    """A zero with the numerator of the loop's controller at ``(t, x)`` and its verdict.

    Parameters
    ----------
    loop : ClosedLoop
        The loop (its controller has a ``singularity``).
    zero : Zero
        The zero to judge.
    t : float
        Where to evaluate the numerator (the zero's time).
    x : ndarray
        Plant state at ``t``.
    rtol, atol : float
        Tolerances of the run (0 for an exact-flow sampled run): the numerator's error.
    references : References, optional
        The references of this member of a batch (default: the loop's).
    """
    return judge_many(loop, [zero], np.array([t], dtype=float), np.asarray(x, dtype=float)[None, :], rtol, atol,
                      references=references)[0]


def judge_many(loop: Any, zeros: list[Zero], times: np.ndarray, states: np.ndarray, rtol: float, atol: float,
               members: np.ndarray | None = None, references: Any = None) -> list[Zero]:
    """Judge several zeros at once: zero r with the numerator at ``(times[r], states[r])``.

    ``members[r]``, when given, is the batch member (of the references) row r belongs to;
    otherwise the references are shared. ``references`` replaces the loop's. This is the
    computation of :func:`judge`, on arrays.
    """
    info = loop.controller.singularity
    refs_obj = loop.references if references is None else references
    t = np.asarray(times, dtype=float).reshape(-1)
    orders = loop.controller.reference_orders
    refs = refs_obj.evaluate(t, orders) if members is None else refs_obj.evaluate_members(t, orders, members)
    xc = loop.controller_state(np.asarray(states, dtype=float))
    controller = loop.controller if members is None else loop.controller.members(members)
    with np.errstate(all="ignore"):
        ev = controller.evaluate(t, xc, refs)
        num = np.broadcast_to(np.asarray(ev.signals[info.numerator], dtype=float), t.shape)
        err = np.broadcast_to(np.asarray(controller.numerator_error(t, xc, refs, rtol, atol), dtype=float), t.shape)
    structural = controller.structurally_removable(refs_obj)
    return [z.judged(float(num[r]), float(err[r]), structural) for r, z in enumerate(zeros)]


def judge_ahead(loop: Any, zero: Zero, before: tuple[float, np.ndarray], at: tuple[float, np.ndarray], rtol: float,
                atol: float) -> Zero:
    """Judge a zero the run is approaching: the numerator extrapolated linearly from two points before it.

    Near a pole the state cannot be trusted at the zero itself, but the numerator is smooth
    there (LABC's N does not depend on D): its values at the last two regular points of the
    run, extended to the zero, give the numerator there to second order in the distance.
    """
    (ta, xa), (tb, xb) = before, at
    near = judge(loop, zero, tb, xb, rtol, atol)
    if tb <= ta or near.numerator is None:
        return near
    far = judge(loop, zero, ta, xa, rtol, atol)
    if far.numerator is None or not np.isfinite(far.numerator):
        return near
    slope = (near.numerator - far.numerator) / (tb - ta)
    numerator = near.numerator + slope * (zero.time - tb)
    return zero.judged(numerator, near.numerator_noise, loop.controller.structurally_removable(loop.references))


def sample_zeros(t: np.ndarray, den: np.ndarray, num: np.ndarray, num_err: np.ndarray, den_noise: np.ndarray,
                 structural: bool) -> list[Zero]:
    """Zeros of sampled denominator values, each judged with the numerator interpolated there."""
    out = []
    for z in find_zeros(t, den, den_noise):
        n = float(np.interp(z.time, t, num))
        e = float(np.interp(z.time, t, num_err))
        if z.kind == "interval":
            inside = (t >= z.time) & (t <= z.end)
            n = float(num[inside][np.argmax(np.abs(num[inside]))]) if inside.any() else n
        out.append(z.judged(n, e, structural))
    return out


def rounding(values: np.ndarray) -> np.ndarray:
    """Rounding level of computed values (100 eps times their magnitude)."""
    return rounding_core(np.asarray(values, dtype=float))


def rounding_core(value):
    """:func:`rounding` as arithmetic only: NumPy applies it to arrays, Numba compiles it for a number
    (the compiled sampled engine asks with it whether a denominator sample is definitely non-zero)."""
    return 100.0 * EPS * np.abs(value)


__all__ = ["DIVERGENCE_BOUND", "RunRecord", "divergence_stop", "first_bad", "runaway", "judge", "judge_ahead", "judge_many", "sample_zeros",
           "singular_stop", "stops_run", "verdict"]
