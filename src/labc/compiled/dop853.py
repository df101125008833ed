"""SciPy's DOP853 integrator, ported to Numba step for step.

A port of :class:`scipy.integrate.DOP853` (the explicit Runge-Kutta method of order
8(5,3) of Dormand and Prince, as SciPy writes it in Python) with the same coefficients,
step-size control, initial-step selection and dense output. On the same problem and
tolerances it takes the same steps and returns the same numbers: every floating-point
operation is SciPy's, in SciPy's order, and the sums that SciPy hands to BLAS
(``np.dot``) are handed to BLAS here too, in the same shapes, so that the same kernels
add them up in the same order. Where NumPy or Python calls the C library's ``pow``
(``x ** 2`` on a NumPy scalar, ``n ** 0.5``), so does this module (:func:`libm_pow`),
because LLVM would otherwise rewrite ``x ** 2`` as ``x * x`` and round differently.

Only forward integration (``t_bound > t``) with scalar ``rtol`` and ``atol`` is supported.

The caller drives the integration in pieces, so that it stays responsive (Ctrl-C,
progress) between calls::

    f, h = initial_state(rhs, fparams, iparams, t0, y, t_bound, rtol, atol, max_step, 0.0)
    work = work_array(y.size)
    while True:
        status, t, t_old, h, i_out, *_ = advance(rhs, check, fparams, iparams, t, y, f, h, t_bound,
                                                 rtol, atol, max_step, 1000, t_out, i_out, y_out,
                                                 stop_times, i_stop, work, -1, 0, component)
        if status != 1:
            break

``rhs`` and ``check`` are Numba-compiled functions (``numba.njit``) with the signatures
:data:`RHS_SIGNATURE` and :data:`CHECK_SIGNATURE`. They are passed as first-class
functions: the integrator is compiled once (and cached on disk), whatever the problem,
and calls them through a pointer. Compile them with ``error_model="numpy"`` and do not
let them raise: an exception cannot cross a first-class function call.

The coefficients are those of ``scipy/integrate/_ivp/dop853_coefficients.py`` (SciPy,
BSD-3-Clause license), copied digit for digit.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = [
    "CHECK_SIGNATURE",
    "RHS_SIGNATURE",
    "SCAN_SIGNATURE",
    "WORK_ROWS",
    "advance",
    "component",
    "dense_eval",
    "initial_state",
    "libm_pow",
    "work_array",
]

# ---------------------------------------------------------------------------------------------
# Coefficients: scipy/integrate/_ivp/dop853_coefficients.py, digit for digit.

N_STAGES = 12
N_STAGES_EXTENDED = 16
INTERPOLATOR_POWER = 7

C_FULL = np.array([0.0,
                   0.526001519587677318785587544488e-01,
                   0.789002279381515978178381316732e-01,
                   0.118350341907227396726757197510,
                   0.281649658092772603273242802490,
                   0.333333333333333333333333333333,
                   0.25,
                   0.307692307692307692307692307692,
                   0.651282051282051282051282051282,
                   0.6,
                   0.857142857142857142857142857142,
                   1.0,
                   1.0,
                   0.1,
                   0.2,
                   0.777777777777777777777777777778])

A_FULL = np.zeros((N_STAGES_EXTENDED, N_STAGES_EXTENDED))
A_FULL[1, 0] = 5.26001519587677318785587544488e-2

A_FULL[2, 0] = 1.97250569845378994544595329183e-2
A_FULL[2, 1] = 5.91751709536136983633785987549e-2

A_FULL[3, 0] = 2.95875854768068491816892993775e-2
A_FULL[3, 2] = 8.87627564304205475450678981324e-2

A_FULL[4, 0] = 2.41365134159266685502369798665e-1
A_FULL[4, 2] = -8.84549479328286085344864962717e-1
A_FULL[4, 3] = 9.24834003261792003115737966543e-1

A_FULL[5, 0] = 3.7037037037037037037037037037e-2
A_FULL[5, 3] = 1.70828608729473871279604482173e-1
A_FULL[5, 4] = 1.25467687566822425016691814123e-1

A_FULL[6, 0] = 3.7109375e-2
A_FULL[6, 3] = 1.70252211019544039314978060272e-1
A_FULL[6, 4] = 6.02165389804559606850219397283e-2
A_FULL[6, 5] = -1.7578125e-2

A_FULL[7, 0] = 3.70920001185047927108779319836e-2
A_FULL[7, 3] = 1.70383925712239993810214054705e-1
A_FULL[7, 4] = 1.07262030446373284651809199168e-1
A_FULL[7, 5] = -1.53194377486244017527936158236e-2
A_FULL[7, 6] = 8.27378916381402288758473766002e-3

A_FULL[8, 0] = 6.24110958716075717114429577812e-1
A_FULL[8, 3] = -3.36089262944694129406857109825
A_FULL[8, 4] = -8.68219346841726006818189891453e-1
A_FULL[8, 5] = 2.75920996994467083049415600797e1
A_FULL[8, 6] = 2.01540675504778934086186788979e1
A_FULL[8, 7] = -4.34898841810699588477366255144e1

A_FULL[9, 0] = 4.77662536438264365890433908527e-1
A_FULL[9, 3] = -2.48811461997166764192642586468
A_FULL[9, 4] = -5.90290826836842996371446475743e-1
A_FULL[9, 5] = 2.12300514481811942347288949897e1
A_FULL[9, 6] = 1.52792336328824235832596922938e1
A_FULL[9, 7] = -3.32882109689848629194453265587e1
A_FULL[9, 8] = -2.03312017085086261358222928593e-2

A_FULL[10, 0] = -9.3714243008598732571704021658e-1
A_FULL[10, 3] = 5.18637242884406370830023853209
A_FULL[10, 4] = 1.09143734899672957818500254654
A_FULL[10, 5] = -8.14978701074692612513997267357
A_FULL[10, 6] = -1.85200656599969598641566180701e1
A_FULL[10, 7] = 2.27394870993505042818970056734e1
A_FULL[10, 8] = 2.49360555267965238987089396762
A_FULL[10, 9] = -3.0467644718982195003823669022

A_FULL[11, 0] = 2.27331014751653820792359768449
A_FULL[11, 3] = -1.05344954667372501984066689879e1
A_FULL[11, 4] = -2.00087205822486249909675718444
A_FULL[11, 5] = -1.79589318631187989172765950534e1
A_FULL[11, 6] = 2.79488845294199600508499808837e1
A_FULL[11, 7] = -2.85899827713502369474065508674
A_FULL[11, 8] = -8.87285693353062954433549289258
A_FULL[11, 9] = 1.23605671757943030647266201528e1
A_FULL[11, 10] = 6.43392746015763530355970484046e-1

A_FULL[12, 0] = 5.42937341165687622380535766363e-2
A_FULL[12, 5] = 4.45031289275240888144113950566
A_FULL[12, 6] = 1.89151789931450038304281599044
A_FULL[12, 7] = -5.8012039600105847814672114227
A_FULL[12, 8] = 3.1116436695781989440891606237e-1
A_FULL[12, 9] = -1.52160949662516078556178806805e-1
A_FULL[12, 10] = 2.01365400804030348374776537501e-1
A_FULL[12, 11] = 4.47106157277725905176885569043e-2

A_FULL[13, 0] = 5.61675022830479523392909219681e-2
A_FULL[13, 6] = 2.53500210216624811088794765333e-1
A_FULL[13, 7] = -2.46239037470802489917441475441e-1
A_FULL[13, 8] = -1.24191423263816360469010140626e-1
A_FULL[13, 9] = 1.5329179827876569731206322685e-1
A_FULL[13, 10] = 8.20105229563468988491666602057e-3
A_FULL[13, 11] = 7.56789766054569976138603589584e-3
A_FULL[13, 12] = -8.298e-3

A_FULL[14, 0] = 3.18346481635021405060768473261e-2
A_FULL[14, 5] = 2.83009096723667755288322961402e-2
A_FULL[14, 6] = 5.35419883074385676223797384372e-2
A_FULL[14, 7] = -5.49237485713909884646569340306e-2
A_FULL[14, 10] = -1.08347328697249322858509316994e-4
A_FULL[14, 11] = 3.82571090835658412954920192323e-4
A_FULL[14, 12] = -3.40465008687404560802977114492e-4
A_FULL[14, 13] = 1.41312443674632500278074618366e-1

A_FULL[15, 0] = -4.28896301583791923408573538692e-1
A_FULL[15, 5] = -4.69762141536116384314449447206
A_FULL[15, 6] = 7.68342119606259904184240953878
A_FULL[15, 7] = 4.06898981839711007970213554331
A_FULL[15, 8] = 3.56727187455281109270669543021e-1
A_FULL[15, 12] = -1.39902416515901462129418009734e-3
A_FULL[15, 13] = 2.9475147891527723389556272149
A_FULL[15, 14] = -9.15095847217987001081870187138

B = A_FULL[N_STAGES, :N_STAGES].copy()

E3 = np.zeros(N_STAGES + 1)
E3[:-1] = B.copy()
E3[0] -= 0.244094488188976377952755905512
E3[8] -= 0.733846688281611857341361741547
E3[11] -= 0.220588235294117647058823529412e-1

E5 = np.zeros(N_STAGES + 1)
E5[0] = 0.1312004499419488073250102996e-1
E5[5] = -0.1225156446376204440720569753e+1
E5[6] = -0.4957589496572501915214079952
E5[7] = 0.1664377182454986536961530415e+1
E5[8] = -0.3503288487499736816886487290
E5[9] = 0.3341791187130174790297318841
E5[10] = 0.8192320648511571246570742613e-1
E5[11] = -0.2235530786388629525884427845e-1

# The first 3 rows of the interpolant are computed separately (see _prepare_dense).
D = np.zeros((INTERPOLATOR_POWER - 3, N_STAGES_EXTENDED))
D[0, 0] = -0.84289382761090128651353491142e+1
D[0, 5] = 0.56671495351937776962531783590
D[0, 6] = -0.30689499459498916912797304727e+1
D[0, 7] = 0.23846676565120698287728149680e+1
D[0, 8] = 0.21170345824450282767155149946e+1
D[0, 9] = -0.87139158377797299206789907490
D[0, 10] = 0.22404374302607882758541771650e+1
D[0, 11] = 0.63157877876946881815570249290
D[0, 12] = -0.88990336451333310820698117400e-1
D[0, 13] = 0.18148505520854727256656404962e+2
D[0, 14] = -0.91946323924783554000451984436e+1
D[0, 15] = -0.44360363875948939664310572000e+1

D[1, 0] = 0.10427508642579134603413151009e+2
D[1, 5] = 0.24228349177525818288430175319e+3
D[1, 6] = 0.16520045171727028198505394887e+3
D[1, 7] = -0.37454675472269020279518312152e+3
D[1, 8] = -0.22113666853125306036270938578e+2
D[1, 9] = 0.77334326684722638389603898808e+1
D[1, 10] = -0.30674084731089398182061213626e+2
D[1, 11] = -0.93321305264302278729567221706e+1
D[1, 12] = 0.15697238121770843886131091075e+2
D[1, 13] = -0.31139403219565177677282850411e+2
D[1, 14] = -0.93529243588444783865713862664e+1
D[1, 15] = 0.35816841486394083752465898540e+2

D[2, 0] = 0.19985053242002433820987653617e+2
D[2, 5] = -0.38703730874935176555105901742e+3
D[2, 6] = -0.18917813819516756882830838328e+3
D[2, 7] = 0.52780815920542364900561016686e+3
D[2, 8] = -0.11573902539959630126141871134e+2
D[2, 9] = 0.68812326946963000169666922661e+1
D[2, 10] = -0.10006050966910838403183860980e+1
D[2, 11] = 0.77771377980534432092869265740
D[2, 12] = -0.27782057523535084065932004339e+1
D[2, 13] = -0.60196695231264120758267380846e+2
D[2, 14] = 0.84320405506677161018159903784e+2
D[2, 15] = 0.11992291136182789328035130030e+2

D[3, 0] = -0.25693933462703749003312586129e+2
D[3, 5] = -0.15418974869023643374053993627e+3
D[3, 6] = -0.23152937917604549567536039109e+3
D[3, 7] = 0.35763911791061412378285349910e+3
D[3, 8] = 0.93405324183624310003907691704e+2
D[3, 9] = -0.37458323136451633156875139351e+2
D[3, 10] = 0.10409964950896230045147246184e+3
D[3, 11] = 0.29840293426660503123344363579e+2
D[3, 12] = -0.43533456590011143754432175058e+2
D[3, 13] = 0.96324553959188282948394950600e+2
D[3, 14] = -0.39177261675615439165231486172e+2
D[3, 15] = -0.14972683625798562581422125276e+3

# The slices SciPy's DOP853 class takes of them.
A = A_FULL[:N_STAGES, :N_STAGES].copy()
C = C_FULL[:N_STAGES].copy()
A_EXTRA = A_FULL[N_STAGES + 1:].copy()
C_EXTRA = C_FULL[N_STAGES + 1:].copy()

# ---------------------------------------------------------------------------------------------
# SciPy's step-size constants (rk.py, common.py).

SAFETY = 0.9  #: Multiply steps computed from asymptotic behaviour of errors by this.
MIN_FACTOR = 0.2  #: Minimum allowed decrease in a step size.
MAX_FACTOR = 10.0  #: Maximum allowed increase in a step size.
ORDER = 8
ERROR_ESTIMATOR_ORDER = 7
ERROR_EXPONENT = -1.0 / (ERROR_ESTIMATOR_ORDER + 1)
EPS = float(np.finfo(float).eps)
MIN_RTOL = 100 * EPS  #: SciPy raises a smaller ``rtol`` to this (with a warning; here silently).

# ---------------------------------------------------------------------------------------------
# The scratch array: its rows.

ROW_K = 0  #: 16 rows: the stages, SciPy's ``K_extended`` (the first 13 are its ``K``).
ROW_F = ROW_K + N_STAGES_EXTENDED  #: 7 rows: the interpolant's coefficients, SciPy's ``F``.
ROW_Y_OLD = ROW_F + INTERPOLATOR_POWER  #: the state at the start of the last accepted step.
ROW_Y_NEW = ROW_Y_OLD + 1  #: the step's result before it is accepted.
ROW_STAGE = ROW_Y_NEW + 1  #: the state a stage is evaluated at.
ROW_TMP = ROW_STAGE + 1  #: a linear combination of the stages.
ROW_SCALE = ROW_TMP + 1  #: ``atol + max(|y|, |y_new|) * rtol``.
ROW_SPAN = ROW_SCALE + 1  #: 2 rows: ``[ROW_SPAN, 0]`` and ``[ROW_SPAN + 1, 0]`` are the interpolant's
#: ``t_old`` and ``t`` (NaN while it holds none).
WORK_ROWS = ROW_SPAN + 2  #: rows of the ``work`` array :func:`advance` needs.

# ---------------------------------------------------------------------------------------------
# Signatures: the callbacks are first-class functions of these types, so that the integrator
# is compiled once for every problem and can be cached.

_VEC = types.Array(types.float64, 1, "C")
_IVEC = types.Array(types.int64, 1, "C")
_MAT = types.Array(types.float64, 2, "C")

#: ``rhs(t, y, fparams, iparams, out) -> None``: writes dy/dt into ``out``.
RHS_SIGNATURE = types.void(types.float64, _VEC, _VEC, _IVEC, _VEC)
#: ``check(t, y, f, fparams, iparams) -> int``: nonzero stops :func:`advance`.
CHECK_SIGNATURE = types.int64(types.float64, _VEC, _VEC, _VEC, _IVEC)
#: ``scanned(y, fparams, iparams, scan) -> float``: the value :func:`advance` scans for zeros at a state
#: of the dense output (:func:`component`: ``y[scan]``).
SCAN_SIGNATURE = types.float64(_VEC, _VEC, _IVEC, types.int64)
_RHS = types.FunctionType(RHS_SIGNATURE)
_CHECK = types.FunctionType(CHECK_SIGNATURE)
_SCANNED = types.FunctionType(SCAN_SIGNATURE)

_JIT = dict(cache=True, error_model="numpy")


@intrinsic
def libm_pow(typingctx, x, y):
    """``pow(x, y)`` of the C library: what ``**`` on Python floats and NumPy scalars calls.

    For use inside ``numba.njit`` functions. The call is marked ``nobuiltin`` so that
    LLVM does not rewrite it (``pow(x, 2.0)`` into ``x * x``, ``pow(x, 0.5)`` into
    ``sqrt(x)``): the C library's ``pow`` is not always correctly rounded, so those
    rewrites change the last bit now and then (about 1 value in 1000 for ``x ** 2``).
    A right-hand side ported from Python that must give the same floats as the original
    should write a Python-float or NumPy-scalar ``x ** p`` as ``libm_pow(x, p)``
    (NumPy *arrays* squared are ``x * x``: keep those as products).

    Parameters
    ----------
    x, y : float
        Base and exponent.

    Returns
    -------
    float
        ``pow(x, y)``.
    """
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType(), ir.DoubleType()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "pow")
        fn.attributes.add("nobuiltin")
        x_, y_ = args
        return builder.call(fn, [context.cast(builder, x_, signature.args[0], types.float64),
                                 context.cast(builder, y_, signature.args[1], types.float64)])

    return sig, codegen


@numba.njit(**_JIT)
def _pymin(a, b):
    """Python's ``min(a, b)``: ``a`` unless ``b < a`` (so a NaN ``b`` loses)."""
    return b if b < a else a


@numba.njit(**_JIT)
def _pymax(a, b):
    """Python's ``max(a, b)``: ``a`` unless ``b > a`` (so a NaN ``b`` loses)."""
    return b if b > a else a


@numba.njit(**_JIT)
def _combine(K, coef, s, out):
    """``out = K[:s].T @ coef[:s]``, summed by the BLAS kernel NumPy uses.

    Parameters
    ----------
    K : ndarray of float64, shape (m, n), C-contiguous
        Stages in rows.
    coef : ndarray of float64, shape (>= s,)
        Weights of the first ``s`` stages.
    s : int
        Number of stages combined.
    out : ndarray of float64, shape (n,)
        Result.
    """
    if K.shape[1] == 1:
        # NumPy computes a one-row matrix times a vector as a dot product (ddot, not dgemv).
        out[0] = np.dot(K[:s].reshape(s), coef[:s])
    else:
        np.dot(K[:s].T, coef[:s], out)


@numba.njit(**_JIT)
def _norm2(x):
    """``np.linalg.norm(x)``: ``sqrt(x.dot(x))``, the dot product by BLAS as in NumPy."""
    return math.sqrt(np.dot(x, x))


@numba.njit(**_JIT)
def _rms(x):
    """``scipy.integrate._ivp.common.norm``: the RMS norm ``norm(x) / x.size ** 0.5``."""
    return _norm2(x) / libm_pow(float(x.size), 0.5)


@numba.njit(**_JIT)
def _rk_step(rhs, fparams, iparams, t, y, f, h, work):
    """One Runge-Kutta step (SciPy's ``rk_step``): ``y_new`` and ``f_new`` into ``work``.

    Parameters
    ----------
    rhs : first-class function of type :data:`RHS_SIGNATURE`
        Right-hand side.
    fparams : ndarray of float64
        Real parameters passed to ``rhs``.
    iparams : ndarray of int64
        Integer parameters passed to ``rhs``.
    t : float
        Start of the step.
    y, f : ndarray of float64, shape (n,)
        State and derivative at ``t``.
    h : float
        Step.
    work : ndarray of float64, shape (WORK_ROWS, n)
        Scratch: the stages go to rows ``ROW_K`` to ``ROW_K + 12`` (the last one is
        ``f_new``), the result to ``ROW_Y_NEW``.
    """
    n = y.size
    K = work[ROW_K:ROW_K + N_STAGES + 1]
    stage = work[ROW_STAGE]
    dy = work[ROW_TMP]
    y_new = work[ROW_Y_NEW]
    K[0, :] = f
    for s in range(1, N_STAGES):
        _combine(K, A[s], s, dy)
        for i in range(n):
            stage[i] = y[i] + dy[i] * h
        rhs(t + C[s] * h, stage, fparams, iparams, K[s])
    _combine(K, B, N_STAGES, dy)
    for i in range(n):
        y_new[i] = y[i] + h * dy[i]
    rhs(t + h, y_new, fparams, iparams, K[N_STAGES])


@numba.njit(**_JIT)
def _error_norm(work, h, n):
    """DOP853's ``_estimate_error_norm``: the 5th- and 3rd-order estimates blended.

    Parameters
    ----------
    work : ndarray of float64, shape (WORK_ROWS, n)
        Holds the step's 13 stages and the error scale.
    h : float
        Step.
    n : int
        Number of states.

    Returns
    -------
    float
        The scaled error norm; the step is accepted when it is below 1.
    """
    K = work[ROW_K:ROW_K + N_STAGES + 1]
    scale = work[ROW_SCALE]
    err = work[ROW_TMP]
    _combine(K, E5, N_STAGES + 1, err)
    for i in range(n):
        err[i] = err[i] / scale[i]
    # norm(...) ** 2 on a NumPy scalar is the C library's pow(., 2), not a product.
    err5_norm_2 = libm_pow(_norm2(err), 2.0)
    _combine(K, E3, N_STAGES + 1, err)
    for i in range(n):
        err[i] = err[i] / scale[i]
    err3_norm_2 = libm_pow(_norm2(err), 2.0)
    if err5_norm_2 == 0 and err3_norm_2 == 0:
        return 0.0
    denom = err5_norm_2 + 0.01 * err3_norm_2
    return abs(h) * err5_norm_2 / math.sqrt(denom * n)


@numba.njit(**_JIT)
def _prepare_dense(rhs, fparams, iparams, t_old, h, y, f, work):
    """The interpolant of the last accepted step (SciPy's ``DOP853._dense_output_impl``).

    Evaluates the three extra stages and writes the 7 rows of ``F`` into ``work``.

    Parameters
    ----------
    rhs : first-class function of type :data:`RHS_SIGNATURE`
        Right-hand side.
    fparams, iparams : ndarray
        Parameters passed to ``rhs``.
    t_old : float
        Start of the step.
    h : float
        The step, ``t - t_old``.
    y, f : ndarray of float64, shape (n,)
        State and derivative at the end of the step.
    work : ndarray of float64, shape (WORK_ROWS, n)
        Holds the step's stages and ``y_old``; receives the extra stages and ``F``.
    """
    n = y.size
    K = work[ROW_K:ROW_K + N_STAGES_EXTENDED]
    y_old = work[ROW_Y_OLD]
    stage = work[ROW_STAGE]
    dy = work[ROW_TMP]
    for j in range(A_EXTRA.shape[0]):
        s = N_STAGES + 1 + j
        _combine(K, A_EXTRA[j], s, dy)
        for i in range(n):
            stage[i] = y_old[i] + dy[i] * h
        rhs(t_old + C_EXTRA[j] * h, stage, fparams, iparams, K[s])
    F = work[ROW_F:ROW_F + INTERPOLATOR_POWER]
    f_old = K[0]
    for i in range(n):
        delta_y = y[i] - y_old[i]
        F[0, i] = delta_y
        F[1, i] = h * f_old[i] - delta_y
        F[2, i] = 2 * delta_y - h * (f[i] + f_old[i])
    # F[3:] = h * (D @ K), the product by BLAS (dgemm) as in NumPy.
    F3 = F[3:]
    np.dot(D, K, F3)
    for r in range(INTERPOLATOR_POWER - 3):
        for i in range(n):
            F3[r, i] = h * F3[r, i]


@numba.njit(inline="always", **_JIT)
def _dense_component(F, y_old, x, i):
    """Component ``i`` of the dense output at the fraction ``x`` of the step: Horner-like in x and
    1 - x, from the last row of F back to the first, as SciPy."""
    y = 0.0
    for k in range(INTERPOLATOR_POWER):
        y += F[INTERPOLATOR_POWER - 1 - k, i]
        if k % 2 == 0:
            y *= x
        else:
            y *= 1 - x
    return y + y_old[i]


@numba.njit(types.void(_MAT, types.float64, types.float64, types.float64, _VEC), **_JIT)
def dense_eval(work, t_old, h, s, out):
    """The last accepted step's dense output at time ``s`` (SciPy's ``Dop853DenseOutput``).

    Parameters
    ----------
    work : ndarray of float64, shape (WORK_ROWS, n)
        The scratch array that :func:`advance` filled.
    t_old : float
        Start of the last accepted step (``t_old`` returned by :func:`advance`).
    h : float
        Its length, ``t - t_old`` with ``t`` and ``t_old`` returned by :func:`advance`.
    s : float
        Time, in ``[t_old, t_old + h]`` (outside it the polynomial extrapolates).
    out : ndarray of float64, shape (n,)
        Receives the state at ``s``.
    """
    n = out.size
    F = work[ROW_F:ROW_F + INTERPOLATOR_POWER]
    y_old = work[ROW_Y_OLD]
    x = (s - t_old) / h
    for i in range(n):
        out[i] = _dense_component(F, y_old, x, i)


@numba.njit(types.Tuple((_VEC, types.float64))(_RHS, _VEC, _IVEC, types.float64, _VEC, types.float64,
                                               types.float64, types.float64, types.float64, types.float64),
            **_JIT)
def initial_state(rhs, fparams, iparams, t0, y0, t_bound, rtol, atol, max_step, first_step):
    """The derivative at the start and the first step size, as SciPy's ``RungeKutta.__init__``.

    Parameters
    ----------
    rhs : numba function of signature :data:`RHS_SIGNATURE`
        Right-hand side ``rhs(t, y, fparams, iparams, out)``.
    fparams : ndarray of float64
        Real parameters passed to ``rhs``.
    iparams : ndarray of int64
        Integer parameters passed to ``rhs``.
    t0 : float
        Initial time.
    y0 : ndarray of float64, shape (n,)
        Initial state.
    t_bound : float
        End of the integration, ``>= t0``.
    rtol, atol : float
        Tolerances (``rtol`` below ``100 * eps`` is raised to it, as SciPy does).
    max_step : float
        Largest step (``np.inf`` for none).
    first_step : float
        The first step if positive; otherwise it is chosen by SciPy's
        ``select_initial_step`` (one more evaluation of ``rhs``).

    Returns
    -------
    f0 : ndarray of float64, shape (n,)
        ``rhs(t0, y0)``.
    h0 : float
        The first step to propose to :func:`advance` (at most ``max_step``).
    """
    n = y0.size
    rtol = _pymax(rtol, MIN_RTOL)
    f0 = np.empty(n)
    rhs(t0, y0, fparams, iparams, f0)
    if first_step > 0:
        return f0, _pymin(first_step, max_step)
    # select_initial_step (scipy/integrate/_ivp/common.py), forward direction.
    if n == 0:
        return f0, np.inf
    interval_length = abs(t_bound - t0)
    if interval_length == 0.0:
        return f0, 0.0
    direction = 1.0
    scale = np.empty(n)
    x = np.empty(n)
    for i in range(n):
        scale[i] = atol + abs(y0[i]) * rtol
    for i in range(n):
        x[i] = y0[i] / scale[i]
    d0 = _rms(x)
    for i in range(n):
        x[i] = f0[i] / scale[i]
    d1 = _rms(x)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = _pymin(h0, interval_length)
    y1 = np.empty(n)
    for i in range(n):
        y1[i] = y0[i] + h0 * direction * f0[i]
    f1 = np.empty(n)
    rhs(t0 + h0 * direction, y1, fparams, iparams, f1)
    for i in range(n):
        x[i] = (f1[i] - f0[i]) / scale[i]
    d2 = _rms(x) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = _pymax(1e-6, h0 * 1e-3)
    else:
        h1 = libm_pow(0.01 / _pymax(d1, d2), 1 / (ERROR_ESTIMATOR_ORDER + 1))
    return f0, _pymin(_pymin(_pymin(100 * h0, h1), interval_length), max_step)


@numba.njit(inline="always", **_JIT)
def _step_dense_output(rhs, fparams, iparams, t_old, t, h, y, f, work):
    """The dense output of the step just accepted, and its span in ``work``; returns the evaluations it cost."""
    _prepare_dense(rhs, fparams, iparams, t_old, h, y, f, work)
    work[ROW_SPAN, 0] = t_old
    work[ROW_SPAN + 1, 0] = t
    return 3


@numba.njit(types.float64(_VEC, _VEC, _IVEC, types.int64), **_JIT)
def component(y, fparams, iparams, scan):
    """The scanned value of a plain component: ``y[scan]`` (a ``scanned`` function for :func:`advance`)."""
    return y[scan]


@numba.njit(**_JIT)
def _may_cross_zero(work, t_old, t_new, h, scanned, fparams, iparams, scan, points):
    """False when ``scanned`` of the step's dense output has one strict sign at ``points`` times.

    ``h = t_new - t_old``; the times are those of ``np.linspace(t_old, t_new, points)`` (``i * step + t_old``,
    the last one the end of the step); a value within ``4 eps`` of the largest counts as
    zero, so that rounding cannot hide a change of sign from the caller's own scan.
    """
    y_old = work[ROW_Y_OLD]
    F = work[ROW_F:ROW_F + INTERPOLATOR_POWER]
    state = work[ROW_TMP]  # free once the step is accepted (dense_eval reads F and y_old only)
    n = y_old.size
    step = h / (points - 1)
    first = 0.0
    largest = 0.0
    smallest = np.inf
    for j in range(points):
        s = t_new if j == points - 1 else j * step + t_old
        x = (s - t_old) / h
        for i in range(n):
            state[i] = _dense_component(F, y_old, x, i)
        v = scanned(state, fparams, iparams, scan)
        if not (v > 0.0 or v < 0.0):  # zero or NaN
            return True
        if j == 0:
            first = v
        elif (v > 0.0) != (first > 0.0):
            return True
        largest = _pymax(largest, abs(v))
        smallest = _pymin(smallest, abs(v))
    return smallest <= 4.0 * 2.220446049250313e-16 * largest


_ADVANCE_RESULT = types.Tuple((types.int64, types.float64, types.float64, types.float64, types.int64,
                               types.int64, types.int64, types.int64, types.int64))


@numba.njit(_ADVANCE_RESULT(_RHS, _CHECK, _VEC, _IVEC, types.float64, _VEC, _VEC, types.float64, types.float64,
                            types.float64, types.float64, types.float64, types.int64, _VEC, types.int64, _MAT,
                            _VEC, types.int64, _MAT, types.int64, types.int64, _SCANNED),
            **_JIT)
def advance(rhs, check, fparams, iparams, t, y, f, h, t_bound, rtol, atol, max_step, max_steps,
            t_out, i_out, y_out, stop_times, i_stop, work, scan, scan_points, scanned):
    """Take up to ``max_steps`` accepted DOP853 steps from ``(t, y, f)`` towards ``t_bound``.

    Each step is SciPy's ``RungeKutta._step_impl``: the proposed step is clipped to
    ``max_step`` and to the minimum step ``10 * (nextafter(t, inf) - t)``, shortened to
    end on ``t_bound``, and retried with a smaller one (factor
    ``max(0.2, 0.9 * err ** (-1/8))``) while the error norm is ``>= 1``; an accepted
    step proposes the next one ``min(10, 0.9 * err ** (-1/8))`` times longer (at most
    as long after a rejection).

    After each accepted step ``[t_old, t_new]``, in this order:

    1. every output time ``t_out[i_out:]`` that is ``<= t_new`` gets the step's dense
       output in ``y_out[i_out]`` and ``i_out`` advances, as ``solve_ivp`` does with
       ``t_eval`` (an output at the start time is written after the first step); but if
       the step has passed a stop time, ``stop_times[i_stop] <= t_new``, only the outputs
       strictly before it are written;
    2. ``code = check(t_new, y_new, f_new, fparams, iparams)``;
    3. with ``scan >= 0``, ``scanned(state, fparams, iparams, scan)`` of the step's dense
       output (component ``scan`` with :func:`component`) is evaluated at ``scan_points``
       evenly spaced times from ``t_old`` to ``t_new`` (as ``np.linspace`` spaces them): the
       step *may cross zero* unless every value is nonzero, of the sign of the first, and
       larger than rounding (``4 eps`` of the largest);
    4. the call returns with status 3 if the step passed a stop time, else with status 4
       if it may cross zero, else with status 2 if ``code`` is nonzero, else with status 0
       if ``t_new`` is ``t_bound``.

    On entry, if ``work`` holds the interpolant of a step that ends at ``t`` (the previous
    call's last step), the outputs of that step not written yet (those at or after the
    stop time it passed) are written from it, up to the next stop time; and a stop time
    ``stop_times[i_stop] <= t`` returns status 3 at once, without a step. So a caller that
    handles a stop time, moves ``i_stop`` past it and calls again gets the outputs of the
    run without stops, bit for bit.

    Parameters
    ----------
    rhs : numba function of signature :data:`RHS_SIGNATURE`
        Right-hand side ``rhs(t, y, fparams, iparams, out)``: writes dy/dt into ``out``.
    check : numba function of signature :data:`CHECK_SIGNATURE`
        ``check(t, y, f, fparams, iparams) -> int``, called after every accepted step.
    fparams : ndarray of float64
        Real parameters for ``rhs`` and ``check``.
    iparams : ndarray of int64
        Integer parameters for ``rhs`` and ``check``.
    t : float
        Current time.
    y, f : ndarray of float64, shape (n,)
        State and derivative at ``t``; updated in place to those at the returned ``t``.
    h : float
        Proposed step size (from :func:`initial_state` or the previous call).
    t_bound : float
        End of the integration (``t_bound >= t``: forward only).
    rtol, atol : float
        Tolerances; ``rtol`` below ``100 * eps`` is raised to it, as SciPy does.
    max_step : float
        Largest step (``np.inf`` for none).
    max_steps : int
        Most accepted steps this call takes.
    t_out : ndarray of float64, shape (m,)
        Ascending output times, none before the initial time.
    i_out : int
        Index of the first output time not written yet.
    y_out : ndarray of float64, shape (m, n)
        Receives the states at ``t_out`` in rows.
    stop_times : ndarray of float64, shape (k,)
        Ascending times the caller wants to hear about (may be empty).
    i_stop : int
        Index of the next stop time; the caller moves it past a stop time it has handled.
    work : ndarray of float64, shape (WORK_ROWS, n)
        Scratch: a new one from :func:`work_array` for a new run, then the same one on
        every call. Afterwards it holds the interpolant of the last accepted step, for
        :func:`dense_eval` (after status -1 only if that step had outputs).
    scan : int
        A component whose zeros the caller looks for on every step's dense output (the
        interpolant is then made after every step, 3 evaluations of ``rhs``); -1: none.
        Passed to ``scanned``, which may compute the value it stands for from the state.
    scan_points : int
        How many points of each step the scan evaluates (at least 2).
    scanned : numba function of signature :data:`SCAN_SIGNATURE`
        The scanned value at a state: :func:`component` for component ``scan`` itself, or a
        function of the state (a machine's xi1, through its map).

    Returns
    -------
    status : int
        0 reached ``t_bound``; 1 took ``max_steps`` steps; 2 ``check`` returned nonzero;
        3 a stop time was passed (``stop_times[i_stop] <= t``); 4 the scanned component
        may cross zero in the last step (its outputs are written); -1 the step size fell
        below the spacing of floating-point numbers at ``t`` (SciPy's "Required step size
        is less than spacing between numbers."): ``t``, ``y`` and ``f`` are those of the
        last accepted step.
    t : float
        Time reached.
    t_old : float
        Start of the last accepted step, whose interpolant ``work`` holds: use
        ``dense_eval(work, t_old, t - t_old, s, out)``. If the call took no step, that of
        the previous call's last step, or ``t`` if ``work`` holds none.
    h : float
        Proposed size of the next step (pass it to the next call).
    i_out : int
        Index of the first output not written yet.
    n_accepted, n_rejected : int
        Steps accepted and rejected in this call.
    n_fev : int
        Evaluations of ``rhs`` in this call: 12 a trial step, and 3 a step whose
        interpolant was needed (outputs in it, or the last step of the call).
    code : int
        The value ``check`` returned after the last step (0 if it was not called).
    """
    n = y.size
    rtol = _pymax(rtol, MIN_RTOL)
    direction = 1.0
    n_accepted = 0
    n_rejected = 0
    n_fev = 0
    code = 0
    h_abs = h
    t_old = t
    n_out = t_out.size

    if n == 0:
        # SciPy's OdeSolver.step: nothing to integrate.
        t = max(t, t_bound)
        while i_out < n_out and t_out[i_out] <= t:
            i_out += 1
        return 0, t, t, h_abs, i_out, 0, 0, 0, 0

    # Outputs left over from the previous call's last step (it passed a stop time): that
    # step's interpolant is still in work, and solve_ivp would take them from it.
    held = work[ROW_SPAN + 1, 0] == t
    if held:
        t_old = work[ROW_SPAN, 0]
        limit = stop_times[i_stop] if i_stop < stop_times.size else np.inf
        while i_out < n_out and t_out[i_out] <= t and t_out[i_out] < limit:
            dense_eval(work, t_old, t - t_old, t_out[i_out], y_out[i_out])
            i_out += 1
    if i_stop < stop_times.size and stop_times[i_stop] <= t:
        # Already passed (two stop times in one step, or one at the start): say so at once.
        return 3, t, t_old, h_abs, i_out, 0, 0, 0, 0

    if t >= t_bound:
        # SciPy's OdeSolver.step: nothing to integrate; outputs up to t are the state itself.
        while i_out < n_out and t_out[i_out] <= t:
            y_out[i_out, :] = y
            i_out += 1
        return 0, t, t_old, h_abs, i_out, 0, 0, 0, 0

    K = work[ROW_K:ROW_K + N_STAGES + 1]
    y_old = work[ROW_Y_OLD]
    y_new = work[ROW_Y_NEW]
    scale = work[ROW_SCALE]
    h_step = 0.0  # the last accepted step, t - t_old
    dense_ready = True  # work holds the interpolant of the last accepted step (or no step yet)
    status = 1

    while n_accepted < max_steps:
        # --- RungeKutta._step_impl ---
        min_step = 10 * abs(np.nextafter(t, direction * np.inf) - t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step

        step_accepted = False
        step_rejected = False
        failed = False
        t_new = t
        step = 0.0
        while not step_accepted:
            if h_abs < min_step:
                failed = True
                break
            step = h_abs * direction
            t_new = t + step
            if direction * (t_new - t_bound) > 0:
                t_new = t_bound
            step = t_new - t
            h_abs = abs(step)

            _rk_step(rhs, fparams, iparams, t, y, f, step, work)
            n_fev += N_STAGES
            for i in range(n):
                a, b = abs(y[i]), abs(y_new[i])
                # np.maximum: a NaN in either gives NaN.
                m = a if (a >= b or a != a) else b
                scale[i] = atol + m * rtol
            error_norm = _error_norm(work, step, n)

            if error_norm < 1:
                if error_norm == 0:
                    factor = MAX_FACTOR
                else:
                    factor = _pymin(MAX_FACTOR, SAFETY * libm_pow(error_norm, ERROR_EXPONENT))
                if step_rejected:
                    factor = _pymin(1.0, factor)
                h_abs *= factor
                step_accepted = True
            else:
                h_abs *= _pymax(MIN_FACTOR, SAFETY * libm_pow(error_norm, ERROR_EXPONENT))
                step_rejected = True
                n_rejected += 1

        if failed:
            status = -1
            break

        # Accepted: (t, y, f) <- (t_new, y_new, f_new); y_old keeps the start for the interpolant.
        y_old[:] = y
        y[:] = y_new
        f[:] = K[N_STAGES]
        t_old = t
        t = t_new
        h_step = step
        n_accepted += 1
        dense_ready = False
        work[ROW_SPAN, 0] = np.nan
        work[ROW_SPAN + 1, 0] = np.nan

        # --- after the step, as solve_ivp's loop around solver.step() ---
        stop_hit = i_stop < stop_times.size and stop_times[i_stop] <= t
        limit = stop_times[i_stop] if stop_hit else np.inf
        while i_out < n_out and t_out[i_out] <= t and t_out[i_out] < limit:
            if not dense_ready:
                n_fev += _step_dense_output(rhs, fparams, iparams, t_old, t, h_step, y, f, work)
                dense_ready = True
            dense_eval(work, t_old, h_step, t_out[i_out], y_out[i_out])
            i_out += 1

        code = check(t, y, f, fparams, iparams)
        if stop_hit:
            status = 3
            break
        if scan >= 0:
            if not dense_ready:
                n_fev += _step_dense_output(rhs, fparams, iparams, t_old, t, h_step, y, f, work)
                dense_ready = True
            if _may_cross_zero(work, t_old, t, h_step, scanned, fparams, iparams, scan, scan_points):
                status = 4
                break
        if code != 0:
            status = 2
            break
        if direction * (t - t_bound) >= 0:
            status = 0
            break

    if status != -1 and not dense_ready:
        # Leave the last accepted step's interpolant in work, for dense_eval and the next call.
        # (After a failure the trial steps have overwritten its stages.)
        _prepare_dense(rhs, fparams, iparams, t_old, h_step, y, f, work)
        n_fev += 3
        work[ROW_SPAN, 0] = t_old
        work[ROW_SPAN + 1, 0] = t
    return status, t, t_old, h_abs, i_out, n_accepted, n_rejected, n_fev, code


def work_array(n: int) -> np.ndarray:
    """A scratch array for :func:`advance` and :func:`dense_eval`.

    Parameters
    ----------
    n : int
        Number of states.

    Returns
    -------
    ndarray of float64, shape (WORK_ROWS, n)
        Holding no interpolant yet.
    """
    work = np.empty((WORK_ROWS, n))
    work[ROW_SPAN:ROW_SPAN + 2] = np.nan
    return work
