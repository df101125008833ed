"""Halved RK4 steps where the error asks for them: the rule every batch engine follows, written once.

With ``BatchOptions.local_tolerance`` set, a batch member's RK4 step of length ``h`` is tried
whole first. When the error estimated for it is too large (:func:`too_coarse`), its two
halves are tried instead, each in the same way, down to ``h / 2**MAX_LEVEL``. The steps that
are kept are the leaves of that tree, taken in time order; a member is at a *node*
``(level, index)`` of it: the step of length ``h / 2**level`` that starts ``index`` such
lengths into RK4 step ``k`` (:func:`node_step`, :func:`next_node`).

The error estimate is free: RK4's stages k1, k2, k3 with the derivative at the step's end in
place of k4, weighted (1/6, 1/3, 1/3, 1/6), form an order-3 formula (it meets the order
conditions up to order 3), so ``h/6 (k4 - f(x_new))`` estimates the error of that formula,
which for small steps is larger than RK4's own (of order h^4 against h^5). The derivative at the
step's end is the next step's k1, which the engines compute anyway.

The functions are plain arithmetic on floats and 1-D arrays: the python batch engine calls
them as they are and Numba compiles them into the compiled batch engine's kernels
(``register_jitable``), so both engines take the same steps. The members of a batch walk their
halvings each at its own pace: the python engine steps them together, each at its own time.
"""

from __future__ import annotations

from numba.extending import register_jitable

#: Deepest halving: steps of ``h / 2**MAX_LEVEL`` are kept whatever their estimated error.
MAX_LEVEL = 12
#: The step a local tolerance is stated for: at step h the engines use ``tolerance (h / REFERENCE_STEP)**4``
#: (:func:`scaled_tolerance`), so that halving the step divides the error RK4 makes by 16 everywhere.
REFERENCE_STEP = 0.08


def scaled_tolerance(tolerance: float | None, step: float) -> float | None:
    """The local tolerance at RK4 step ``step`` of one stated for :data:`REFERENCE_STEP` (None: fixed steps).

    RK4's error over a run falls as the fourth power of the step; scaling the tolerance of the
    halved steps the same way keeps the two parts of a run (coarse steps, halved ones) in step,
    so that the step-halving estimate of the accuracy covers both.
    """
    if tolerance is None:
        return None
    return float(tolerance) * (float(step) / REFERENCE_STEP) ** 4


@register_jitable
def node_step(t0, k, h, level, index):
    """Start and length of node ``(level, index)`` of RK4 step ``k`` from ``t0`` (level 0: the step itself)."""
    t = t0 + k * h
    if level == 0:
        return t, h
    hs = h / (1 << level)
    return t + index * hs, hs


@register_jitable
def next_node(level, index):
    """The node after ``(level, index)`` in time order; level 0 when the RK4 step is done."""
    index += 1
    while level > 0 and index % 2 == 0:
        index //= 2
        level -= 1
    return level, index


@register_jitable
def after_node(k, level, index):
    """Where a member goes after keeping node ``(level, index)`` of RK4 step ``k``: ``(k, level, index)`` of the
    next node, the whole step ``k + 1`` once step k is done."""
    level, index = next_node(level, index)
    if level == 0:
        return k + 1, 0, 0
    return k, level, index


@register_jitable
def too_coarse(hs, k4, f_new, x, x_new, tol, level):
    """Whether a kept RK4 step from ``x`` to ``x_new`` of length ``hs`` is to be halved instead.

    It is when, for some state i, ``abs(hs / 6 * (k4[i] - f_new[i]))`` (the estimate of the module
    docstring) exceeds ``tol * max(1, abs(x[i]), abs(x_new[i]))`` or is not finite. Never at
    :data:`MAX_LEVEL`, nor with ``tol <= 0`` (fixed steps).
    """
    if tol <= 0.0 or level >= MAX_LEVEL:
        return False
    for i in range(x.shape[0]):
        scale = max(1.0, abs(x[i]), abs(x_new[i]))
        e = abs(hs / 6 * (k4[i] - f_new[i]))
        if not e <= tol * scale:  # NaN too
            return True
    return False
