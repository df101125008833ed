"""Limits on the size and magnitude of user input, checked before any work starts.

Scenario files and expressions come from people (and sometimes from programs that go
wrong). Every limit below turns input that would hang, overflow or exhaust memory into a
one-line message that names the key, the limit and how to raise it. The values are plain
module constants, read when a check runs: a program that needs more sets, for instance,
``labc.limits.MAX_DURATION = 1e7`` before loading its scenario. ``docs/limits.md`` lists
every limit with the reason for its value.

The module also runs symbolic work on user expressions (SymPy differentiation and
integration) in a worker process with a time limit, :func:`bounded_call`, because SymPy
can take hours, or all the memory, on a short formula such as ``(1+t)**100*sin(t)``.

Helpers that check text (:func:`expression_text_problem`) return a problem description,
so the caller raises its own error type; helpers that check scenarios raise
:class:`~labc.errors.ScenarioError` with the file name in front.
"""

from __future__ import annotations

import contextlib
import gc
import math
import multiprocessing
import os
import pickle
import re
import reprlib
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from labc.errors import LabcError, ScenarioError

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_TOML_DEPTH",
    "MAX_EXPRESSION_LENGTH",
    "MAX_EXPRESSION_DEPTH",
    "MAX_FUNCTION_CALLS",
    "MAX_EXPONENT",
    "MAX_EXPRESSION_NODES",
    "DIFFERENTIATION_TIMEOUT",
    "INTEGRATION_TIMEOUT",
    "WORKER_MEMORY",
    "USE_WORKER",
    "MAX_DURATION",
    "MAX_STATE",
    "PLAN_HORIZON_RANGE",
    "GAIN_RANGE",
    "RTOL_RANGE",
    "ATOL_RANGE",
    "MAX_XI2_EZ_RANGE",
    "DIVERGENCE_BOUND_RANGE",
    "MAX_WALL_TIME",
    "MAX_INPUT_LIMIT",
    "MAX_EPSILON",
    "MAX_MAGNITUDE",
    "MAX_INTEGRATOR_STEPS",
    "MAX_STUDY_STEPS",
    "DEFAULT_MAX_ROWS",
    "MAX_ROWS_RANGE",
    "ROW_BYTES",
    "MAX_SWEEP_POINTS",
    "MAX_SWEEP_TIMESERIES_BYTES",
    "RANGES",
    "REASONS",
    "BoundedCallError",
    "shown",
    "check_file_size",
    "check_toml_text",
    "check_data_depth",
    "toml_depth",
    "expression_text_problem",
    "count_nodes",
    "check_number",
    "check_run_length",
    "check_rows",
    "estimated_rows",
    "bounded_call",
    "worker_session",
]

# -- files ---------------------------------------------------------------------------------

#: Largest scenario file read, bytes. A scenario is a few kB; 1 MB leaves room for long
#: comments and stops a wrong path (a data file, a disk image) from being read at all.
MAX_FILE_BYTES = 1_000_000

#: Deepest nesting of arrays and inline tables (and of dotted keys) in a scenario file. A
#: scenario needs 2; Python's TOML reader recurses per level and fails near 1000 levels.
MAX_TOML_DEPTH = 50

# -- expressions ---------------------------------------------------------------------------

#: Longest expression text, characters.
MAX_EXPRESSION_LENGTH = 1000

#: Deepest nesting of an expression: open parentheses (function calls included) plus the
#: unary signs and ``**`` operators chained at each level (``t**t**t`` is 2 deep,
#: ``sin(cos(t))`` 2). Measured on the text, before it is parsed. Every level multiplies
#: the size of the 4th derivative (``sin`` nested 12 deep has a 4th derivative of 50 000
#: nodes), and the parser and SymPy recurse per level.
MAX_EXPRESSION_DEPTH = 20

#: Most function calls in one expression. A reference needs a handful; texts made of
#: hundreds of calls make every later step (derivatives, their evaluation) slow.
MAX_FUNCTION_CALLS = 50

#: Largest absolute value of a constant exponent, as written and after SymPy combines
#: powers (``(t**50)**3`` is ``t**150``). Guards e.g. ``10**10**10``.
MAX_EXPONENT = 100

#: Largest size (nodes of the SymPy tree) of an expression and of each of its derivatives
#: up to the 4th. Beyond about this size lambdifying takes seconds and every evaluation
#: during a simulation is slow; ``sin`` nested 10 deep (22 000 nodes at order 4) or a
#: product of 12 sines (27 000) are refused. A derivative that would be more than twice
#: the limit (predicted from the growth of the previous orders) is refused before SymPy
#: computes it.
MAX_EXPRESSION_NODES = 20_000

#: Seconds the worker may spend differentiating one expression (4 orders, with checks).
DIFFERENTIATION_TIMEOUT = 10.0

#: Seconds the worker may spend building one admissible xi3 reference (the double
#: integral, its derivatives and the numerical check of the closed form).
INTEGRATION_TIMEOUT = 20.0

#: Bytes of address space the worker may add to what it starts with (Linux only).
WORKER_MEMORY = 2 * 1024**3

#: Run symbolic work in a worker process (False: in this process, without a time limit).
USE_WORKER = True

# -- magnitudes ----------------------------------------------------------------------------

#: Longest ``duration``, seconds (11.6 days). Longer horizons overflow the references
#: (``duration = 1e308``) or allocate beyond any memory (``1e12`` asks for 728 TiB).
MAX_DURATION = 1e6

#: Range of ``plan.horizon`` and ``study.plan_horizon``, seconds (and at most the duration).
#: The planned references have terms in 1/T**5: shorter horizons overflow them (1e-300 s
#: divided by zero).
PLAN_HORIZON_RANGE = (1e-3, 1e6)

#: Largest magnitude of initial states, numeric references, ``reference.xi3_initial`` and
#: ``plan.excursion``. The closed loop multiplies states (xi2 u1, e1 e2); values of 1e150
#: overflow float64 within one step.
MAX_STATE = 1e6

#: Range of each gain k_ij. 1e8 admits very fast error dynamics (poles near 1e4 rad/s);
#: beyond it the closed loop is too stiff for any integrator, and below 1e-6 the error
#: equations do not converge within any duration allowed here.
GAIN_RANGE = (1e-6, 1e8)

#: Range of ``simulation.rtol``: below 1e-14 double precision cannot honour it.
RTOL_RANGE = (1e-14, 1.0)

#: Range of ``simulation.atol``: below 1e-16 the integrator's steps shrink without end as
#: the states approach zero (a run to the origin never finishes).
ATOL_RANGE = (1e-16, 1.0)

#: Range of ``simulation.max_xi2_ez`` (the default is 1e4).
MAX_XI2_EZ_RANGE = (1e-6, 1e15)

#: Range of ``simulation.divergence_bound`` (the default is 1e8); beyond 1e100 products of
#: states overflow before the bound is reached.
DIVERGENCE_BOUND_RANGE = (1e-6, 1e100)

#: Largest ``simulation.wall_time``, seconds.
MAX_WALL_TIME = 1e6

#: Largest ``limits.u1`` and ``limits.u2``.
MAX_INPUT_LIMIT = 1e12

#: Largest ``law.epsilon``, ``plan.epsilon`` and ``study.damped_epsilon``.
MAX_EPSILON = 1e6

#: Largest magnitude of any other number of a scenario (plant parameters, study tolerance).
MAX_MAGNITUDE = 1e12

# -- run size ------------------------------------------------------------------------------

#: Most integrator steps a ``simulation.max_step`` may force (duration / max_step). At
#: about 1.4 ms a step (DOP853, the LABC loop) that is 25 minutes.
MAX_INTEGRATOR_STEPS = 1_000_000

#: Most RK4 steps of a study (duration / study.step), each over every sample.
MAX_STUDY_STEPS = 1_000_000

#: Default of ``simulation.max_rows``: most output rows of a continuous run (duration /
#: output_step) and most samples of a sampled run (duration / sample_time, every sample is
#: kept in memory). With :data:`ROW_BYTES` that is about 1.2 GB.
DEFAULT_MAX_ROWS = 1_000_000

#: Accepted values of ``simulation.max_rows``.
MAX_ROWS_RANGE = (1, 10**12)

#: Peak memory per output row of ``labc run``, bytes (measured: states, signals, the CSV
#: text and result), used to state what a refused run would have needed.
ROW_BYTES = 1200

#: Most grid points of one ``labc sweep`` (the product of the lengths of its ``--grid``
#: axes). Each point is a full run (0.1 s to seconds): 1e5 points are a day of computing
#: on two cores, and their summaries about 25 MB.
MAX_SWEEP_POINTS = 100_000

#: Largest ``timeseries.nc`` of ``labc sweep --save-timeseries``, bytes before compression
#: (points x kept rows x columns x 8): the time series are held in memory until written.
MAX_SWEEP_TIMESERIES_BYTES = 2_000_000_000

#: Key -> (name of the constant holding its limit, signed). A constant that is a pair is the
#: range (low, high); a single number is the largest magnitude, of either sign when
#: ``signed``, else of a number that must be > 0 (the scenario checks positivity itself).
#: A key is the dotted key of the scenario without an index (``initial.xi[2]`` is
#: ``initial.xi``); ``gains.*`` covers every gain. Other keys: :data:`MAX_MAGNITUDE`.
#: The constants are read when a check runs, so changing one takes effect at once.
RANGES: dict[str, tuple[str, bool]] = {
    "duration": ("MAX_DURATION", False),
    "initial.xi": ("MAX_STATE", True),
    "initial.xi_dot": ("MAX_STATE", True),
    "reference.xi1": ("MAX_STATE", True),
    "reference.xi2": ("MAX_STATE", True),
    "reference.xi3": ("MAX_STATE", True),
    "reference.xi3_initial": ("MAX_STATE", True),
    "plan.excursion": ("MAX_STATE", True),
    "plan.horizon": ("PLAN_HORIZON_RANGE", False),
    "study.plan_horizon": ("PLAN_HORIZON_RANGE", False),
    "plan.epsilon": ("MAX_EPSILON", False),
    "law.epsilon": ("MAX_EPSILON", False),
    "gains.*": ("GAIN_RANGE", False),
    "limits.*": ("MAX_INPUT_LIMIT", False),
    "simulation.rtol": ("RTOL_RANGE", False),
    "simulation.atol": ("ATOL_RANGE", False),
    "simulation.max_step": ("MAX_DURATION", False),
    "simulation.output_step": ("MAX_DURATION", False),
    "simulation.sample_time": ("MAX_DURATION", False),
    "simulation.max_xi2_ez": ("MAX_XI2_EZ_RANGE", False),
    "simulation.divergence_bound": ("DIVERGENCE_BOUND_RANGE", False),
    "simulation.wall_time": ("MAX_WALL_TIME", False),
    "simulation.max_rows": ("MAX_ROWS_RANGE", False),
    "study.step": ("MAX_DURATION", False),
    "study.damped_epsilon": ("MAX_EPSILON", False),
}

#: Why some limits of :data:`RANGES` are what they are, in a few words for the message.
REASONS: dict[str, str] = {
    "MAX_DURATION": "longer horizons overflow the references and the output",
    "MAX_STATE": "larger values overflow float64 in the closed loop",
    "GAIN_RANGE": "outside it the error equations are too stiff or too slow to simulate",
    "RTOL_RANGE": "double precision cannot honour a smaller rtol",
    "ATOL_RANGE": "a smaller atol makes the steps shrink without end near zero",
    "DIVERGENCE_BOUND_RANGE": "past 1e100 products of states overflow first",
    "PLAN_HORIZON_RANGE": "the planned references grow like 1/horizon**5",
}

_DOCS = "docs/limits.md"


# -- messages ------------------------------------------------------------------------------

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6


def shown(value: Any) -> str:
    """A short, one-line ``repr`` of user data for an error message.

    Long strings, huge integers and deeply nested arrays or tables are cut (``...``), so a
    message stays one readable line whatever the file holds.

    Parameters
    ----------
    value : Any
        A value read from a scenario file or given as an option.

    Returns
    -------
    str
    """
    try:
        text = _REPR.repr(value)
    except (RecursionError, ValueError):  # pragma: no cover - reprlib bounds the depth
        text = f"<{type(value).__name__}>"
    return " ".join(text.split())


def _raise_hint(constant: str) -> str:
    return f"labc.limits.{constant}, see {_DOCS}"


# -- files ---------------------------------------------------------------------------------


def check_file_size(path: str, size: int) -> None:
    """Refuse a scenario file larger than :data:`MAX_FILE_BYTES` (before reading it).

    Raises
    ------
    ScenarioError
    """
    if size > MAX_FILE_BYTES:
        raise ScenarioError(f"{path}: the file is {size:,} bytes, more than the limit of {MAX_FILE_BYTES:,} "
                            f"({_raise_hint('MAX_FILE_BYTES')}); a scenario is a few kB: check that this is the "
                            "right file")


# Strings and comments of TOML, whose brackets do not nest anything.
_TOML_SPECIAL = re.compile(r"[\[\]{}\"'#]")
_TOML_STRINGS = (
    ('"""', re.compile(r'"""(?:[^\\]|\\.)*?""""{0,2}', re.DOTALL)),
    ("'''", re.compile(r"'''.*?''''{0,2}", re.DOTALL)),
    ('"', re.compile(r'"(?:[^"\\\n]|\\.)*"')),
    ("'", re.compile(r"'[^'\n]*'")),
)


def toml_depth(text: str, limit: int | None = None) -> tuple[int, int]:
    """Deepest nesting of ``[`` and ``{`` in TOML text, found by a scan without recursion.

    Brackets inside strings and comments do not count. Table headers count while they are
    open (``[[a]]`` is 2), which is harmless. The scan stops early once ``limit`` is passed.

    Parameters
    ----------
    text : str
        TOML text (need not be valid).
    limit : int, optional
        Stop as soon as the depth exceeds this.

    Returns
    -------
    (depth, line) : tuple of int
        The deepest level found (or the first past ``limit``) and its 1-based line.
    """
    depth = deepest = 0
    where = 0
    i = 0
    while True:
        m = _TOML_SPECIAL.search(text, i)
        if m is None:
            break
        j, c = m.start(), m.group()
        i = j + 1
        if c in "[{":
            depth += 1
            if depth > deepest:
                deepest, where = depth, j
                if limit is not None and deepest > limit:
                    break
        elif c in "]}":
            depth = max(depth - 1, 0)
        elif c == "#":
            end = text.find("\n", j)
            if end < 0:
                break
            i = end + 1
        else:
            for opener, pattern in _TOML_STRINGS:
                if text.startswith(opener, j):
                    s = pattern.match(text, j)
                    if s is not None:
                        i = s.end()
                    elif len(opener) == 3:
                        # An unterminated multi-line string: the TOML reader reports it. Stop
                        # here, or every later opener would scan to the end again.
                        i = len(text)
                    else:  # unterminated on its line: skip the line
                        end = text.find("\n", j)
                        i = len(text) if end < 0 else end + 1
                    break
    return deepest, text.count("\n", 0, where) + 1


def check_toml_text(source: str, text: str) -> None:
    """Refuse TOML text too long, or nested deeper than :data:`MAX_TOML_DEPTH`, before parsing it.

    Raises
    ------
    ScenarioError
    """
    check_file_size(source, len(text.encode("utf-8", "surrogatepass")))
    depth, line = toml_depth(text, MAX_TOML_DEPTH)
    if depth > MAX_TOML_DEPTH:
        raise ScenarioError(f"{source}: line {line}: arrays or inline tables nested more than {MAX_TOML_DEPTH} "
                            f"levels deep ({_raise_hint('MAX_TOML_DEPTH')}); a scenario needs 2 at most: flatten "
                            "the value")


def check_data_depth(source: str, data: Any) -> None:
    """Refuse parsed TOML data nested deeper than :data:`MAX_TOML_DEPTH` (dotted keys ``a.b.c...``).

    Walks the data with an explicit stack (no recursion). The values of the top-level keys
    are at level 0 (``[simulation]``), so a value counts the levels the text nests it.

    Raises
    ------
    ScenarioError
    """
    stack: list[tuple[Any, int, str]] = [(data, -1, "")]
    while stack:
        value, depth, key = stack.pop()
        if depth > MAX_TOML_DEPTH:
            shown_key = key if len(key) <= 60 else key[:57] + "..."
            raise ScenarioError(f"{source}: {shown_key}: tables or arrays nested more than {MAX_TOML_DEPTH} "
                                f"levels deep ({_raise_hint('MAX_TOML_DEPTH')}); a scenario needs 2 at most: "
                                "flatten the value")
        if isinstance(value, dict):
            stack.extend((v, depth + 1, f"{key}.{k}" if key else str(k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, depth + 1, f"{key}[{i}]") for i, v in enumerate(value))


# -- expressions ---------------------------------------------------------------------------


def expression_text_problem(text: str) -> str | None:
    """What is wrong with the size of an expression text, or None: length, nesting, calls.

    The text is scanned once, without recursion and before it is parsed. Nesting counts
    open parentheses (calls included), and at each level the unary signs and ``**``
    operators chained since the last binary ``+ - * /`` or comma (see
    :data:`MAX_EXPRESSION_DEPTH`). Calls are names followed by ``(``.

    Parameters
    ----------
    text : str
        The expression as written.

    Returns
    -------
    str or None
        A problem and its fix, to follow ``expression '...':`` in a message.
    """
    if len(text) > MAX_EXPRESSION_LENGTH:
        return (f"text is {len(text)} characters long, more than the limit of {MAX_EXPRESSION_LENGTH} "
                f"({_raise_hint('MAX_EXPRESSION_LENGTH')}); shorten it or build the reference in Python")
    chain = [0]  # per open parenthesis: unary signs and ** chained at that level
    deepest, calls = 0, 0
    previous = ""  # "operand", "name", or "" (after an operator or an opening parenthesis)
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        if text.startswith("**", i):
            chain[-1] += 1
            previous, i = "", i + 2
        elif c == "(":
            calls += previous == "name"
            chain.append(0)
            previous, i = "", i + 1
        elif c == ")":
            if len(chain) > 1:
                chain.pop()
            previous, i = "operand", i + 1
            continue
        elif c in "+-":
            if previous:  # binary
                chain[-1] = 0
            else:  # unary: one more level
                chain[-1] += 1
            previous, i = "", i + 1
        elif c in "*/,":
            chain[-1] = 0
            previous, i = "", i + 1
        elif c.isalpha() or c == "_":
            j = i + 1
            while j < n and (text[j].isalnum() or text[j] == "_"):
                j += 1
            previous, i = "name", j
            continue
        elif c.isdigit() or c == ".":
            j = i + 1
            while j < n and (text[j].isalnum() or text[j] in "._"
                             or (text[j] in "+-" and text[j - 1] in "eE")):
                j += 1
            previous, i = "operand", j
            continue
        else:
            previous, i = "", i + 1
            continue
        level = len(chain) - 1 + sum(chain)
        if level > deepest:
            deepest = level
            if deepest > MAX_EXPRESSION_DEPTH:
                return (f"nested more than {MAX_EXPRESSION_DEPTH} levels deep (parentheses, calls, unary signs and "
                        f"** chains; {_raise_hint('MAX_EXPRESSION_DEPTH')}); simplify the formula")
    if calls > MAX_FUNCTION_CALLS:
        return (f"{calls} function calls, more than the limit of {MAX_FUNCTION_CALLS} "
                f"({_raise_hint('MAX_FUNCTION_CALLS')}); simplify the formula")
    return None


def _children(node: Any) -> Iterable[Any]:
    return getattr(node, "args", ())


def count_nodes(expr: Any, limit: int | None = None) -> int:
    """Nodes of a SymPy tree (every sub-expression once per occurrence), without recursion.

    Parameters
    ----------
    expr : sympy.Basic
        The expression.
    limit : int, optional
        Stop counting once the count exceeds this (the result is then ``limit + 1``).

    Returns
    -------
    int
    """
    count = 0
    stack = [expr]
    while stack:
        node = stack.pop()
        count += 1
        if limit is not None and count > limit:
            return count
        stack.extend(_children(node))
    return count


# -- numbers and run size ------------------------------------------------------------------


def _range_of(key: str) -> tuple[float, float, str]:
    """(low, high, constant name) of a key; low 0 means "> 0"."""
    base = key.split("[", 1)[0]
    entry = RANGES.get(base)
    if entry is None and "." in base:
        entry = RANGES.get(base.rsplit(".", 1)[0] + ".*")
    constant, signed = entry if entry is not None else ("MAX_MAGNITUDE", True)
    value = globals()[constant]
    if isinstance(value, tuple):
        return float(value[0]), float(value[1]), constant
    return (-float(value) if signed else 0.0), float(value), constant


def check_number(source: str, key: str, value: float) -> None:
    """Refuse a number outside the documented range of its key (see :data:`RANGES`).

    Keys without a range of their own must stay within ``MAX_MAGNITUDE`` in magnitude.

    Parameters
    ----------
    source : str
        File name for the message.
    key : str
        Dotted key, e.g. ``gains.k10`` or ``initial.xi[0]``.
    value : float
        The (finite) value.

    Raises
    ------
    ScenarioError
    """
    low, high, constant = _range_of(key)
    why = REASONS.get(constant, "")
    hint = f"{why}; {_raise_hint(constant)}" if why else _raise_hint(constant)
    if value > high:
        raise ScenarioError(f"{source}: {key}: {value:.6g} is above the limit of {high:g} ({hint}); use a smaller "
                            "value")
    if value < low and low != 0.0:
        raise ScenarioError(f"{source}: {key}: {value:.6g} is below the limit of {low:g} ({hint}); use a larger "
                            "value")


def check_run_length(source: str, key: str, duration: float, step: float, limit: int, constant: str,
                     what: str) -> None:
    """Refuse a step that makes more than ``limit`` steps over ``duration``.

    Parameters
    ----------
    source, key : str
        File name and the key of the step, for the message.
    duration, step : float
        Seconds.
    limit : int
        Most steps allowed.
    constant : str
        Name of the module constant holding ``limit`` (said in the message).
    what : str
        What one step is (``"integrator steps"``, ``"RK4 steps"``).

    Raises
    ------
    ScenarioError
    """
    steps = duration / step
    if steps > limit:
        raise ScenarioError(f"{source}: {key}: {step:g} s makes {steps:.3g} {what} over duration = {duration:g} s, "
                            f"more than the limit of {limit:,} ({_raise_hint(constant)}); use a larger {key}")


def estimated_rows(duration: float, sample_time: float | None, output_step: float | None,
                   default_output_step: float = 0.01) -> tuple[int, str]:
    """Rows (continuous) or samples (sampled) a run will hold in memory, and the key that sets them.

    Parameters
    ----------
    duration : float
        Seconds.
    sample_time : float or None
        T0 of the sampled controller (None: continuous).
    output_step : float or None
        Spacing of output rows (None: ``default_output_step``), continuous only.
    default_output_step : float
        The continuous engine's default spacing.

    Returns
    -------
    (rows, key) : tuple
    """
    if sample_time is not None:
        return int(min(math.floor(duration / sample_time + 1e-9), 1e18)) + 1, "simulation.sample_time"
    step = output_step if output_step is not None else default_output_step
    key = "simulation.output_step" if output_step is not None else "simulation.output_step (default 0.01 s)"
    return int(min(max(1, round(duration / step)), 1e18)) + 1, key


def check_rows(source: str, duration: float, sample_time: float | None, output_step: float | None,
               max_rows: int | None) -> None:
    """Refuse a run that would hold more rows than ``max_rows`` (default :data:`DEFAULT_MAX_ROWS`).

    Called before anything is allocated; the message says how much memory the run would
    have taken (about :data:`ROW_BYTES` a row).

    Raises
    ------
    ScenarioError
    """
    limit = DEFAULT_MAX_ROWS if max_rows is None else int(max_rows)
    rows, key = estimated_rows(duration, sample_time, output_step)
    if rows <= limit:
        return
    what = "samples" if sample_time is not None else "output rows"
    step = sample_time if sample_time is not None else (output_step or 0.01)
    name = "sample_time" if sample_time is not None else "output_step"
    raise ScenarioError(f"{source}: {key}: the run would hold {rows:.3g} {what} (duration {duration:g} s / {step:g} s),"
                        f" about {_bytes(rows * ROW_BYTES)} of memory, more than simulation.max_rows = {limit:,}; use "
                        f"a larger {name} or a shorter duration, or raise simulation.max_rows (labc run --max-rows)")


def _bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


# -- symbolic work in a worker ---------------------------------------------------------------


class BoundedCallError(Exception):
    """Symbolic work did not finish: ``kind`` is ``"timeout"``, ``"memory"``, ``"crashed"`` or ``"error"``.

    Attributes
    ----------
    kind : str
        Why.
    detail : str
        One line: the exception's type and message (``"error"``), the exit code
        (``"crashed"``), the time or memory limit.
    """

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


#: True in a worker process: bounded calls made there run directly (the worker's own
#: time limit covers them).
_IN_WORKER = False
_local = threading.local()


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _outcome(func: Callable[..., Any], args: tuple[Any, ...]) -> tuple[str, Any]:
    """Run ``func(*args)``: ("ok", value), ("labc", LabcError), ("memory", ""), or ("error", "Type: message")."""
    try:
        return "ok", func(*args)
    except LabcError as exc:
        return "labc", exc
    except MemoryError:
        return "memory", ""
    except Exception as exc:  # noqa: BLE001 - SymPy raises many kinds; each becomes one line
        return "error", _one_line(f"{type(exc).__name__}: {exc}")


def _serve(conn: Any, memory: int | None, parent: int) -> None:
    """Body of the worker process: quiet, memory-limited; runs jobs until told to stop."""
    global _IN_WORKER
    _IN_WORKER = True
    import signal
    import warnings

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends the worker
    _die_with_parent(parent)
    warnings.simplefilter("ignore")
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        sys.stdout = sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - lives as long as the worker
    except OSError:  # pragma: no cover - no /dev/null
        pass
    if memory is not None:
        _limit_memory(memory)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            break
        if job is None:
            break
        status, value = _outcome(*job)
        try:
            conn.send((status, value))
        except Exception as exc:  # noqa: BLE001 - e.g. a result that does not pickle
            conn.send(("error", _one_line(f"{type(exc).__name__} while returning the result: {exc}")))
    conn.close()


def _die_with_parent(parent: int) -> None:
    """Linux: have the kernel kill this worker when its parent dies (even by SIGKILL), so a
    parent killed mid-job leaves no process behind."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        return
    if os.getppid() != parent:  # the parent died before the call above
        os._exit(1)


def _limit_memory(extra: int) -> None:
    """Cap the address space of this process at its current size plus ``extra`` bytes (Linux)."""
    try:
        import resource

        with open("/proc/self/statm", encoding="ascii") as f:
            size = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        cap = size + extra
        if soft != resource.RLIM_INFINITY:
            cap = min(cap, soft)
        if hard != resource.RLIM_INFINITY:
            cap = min(cap, hard)
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    except (ImportError, OSError, ValueError):  # pragma: no cover - not Linux
        pass


def _context() -> Any:
    """The multiprocessing context of the worker: fork on Linux (cheap), spawn elsewhere; None if none."""
    if multiprocessing.current_process().daemon:
        return None  # a daemonic process may not have children
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return multiprocessing.get_context("fork")
    if "spawn" in methods:
        return multiprocessing.get_context("spawn")
    return None  # pragma: no cover


class _Worker:
    """One worker process, started at the first call; ended after a timeout (a new one starts next)."""

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self.process: Any = None
        self.conn: Any = None

    def start(self) -> bool:
        """Start the worker process unless it runs; False if it cannot be started."""
        if self.process is None:
            parent, child = self.ctx.Pipe()
            memory = WORKER_MEMORY if sys.platform.startswith("linux") else None
            process = self.ctx.Process(target=_serve, args=(child, memory, os.getpid()), daemon=True)
            # Objects that exist now are left alone by the worker's garbage collector: a
            # collection that visits them would copy every page of the forked heap.
            gc.freeze()
            try:
                process.start()
            except OSError:  # e.g. no more processes allowed
                parent.close()
                child.close()
                return False
            finally:
                gc.unfreeze()
            child.close()
            self.process, self.conn = process, parent
        return True

    def call(self, func: Callable[..., Any], args: tuple[Any, ...], timeout: float) -> tuple[str, Any] | None:
        """Run a job: its outcome, or None when no worker can be started (run it here then)."""
        if not self.start():
            return None
        try:
            try:
                self.conn.send((func, args))
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                self.close(kill=True)
                raise BoundedCallError("error", _one_line(f"{type(exc).__name__} while sending the job: {exc}")) \
                    from None
            if not self.conn.poll(timeout):
                self.close(kill=True)
                raise BoundedCallError("timeout", f"{timeout:g} s")
            return self.conn.recv()
        except (EOFError, OSError):
            if self.process is not None:
                self.process.join(1.0)
            code = self.process.exitcode if self.process is not None else None
            self.close(kill=True)
            if code == -9:
                raise BoundedCallError("memory", "the worker was killed (signal 9: out of memory?)") from None
            raise BoundedCallError("crashed", f"exit code {code}") from None
        except BaseException:
            self.close(kill=True)  # KeyboardInterrupt, or a job that does not pickle
            raise

    def close(self, kill: bool = False) -> None:
        """End the worker (asked to stop, or killed)."""
        process, conn, self.process, self.conn = self.process, self.conn, None, None
        if process is None:
            return
        try:
            if not kill:
                conn.send(None)
                process.join(1.0)
        except (OSError, ValueError):
            pass
        finally:
            if process.is_alive():
                process.kill()
            process.join()
            conn.close()


@contextlib.contextmanager
def worker_session() -> Iterator[None]:
    """Run every :func:`bounded_call` of the block in one worker process.

    One process for the whole block (a scenario's references: several expressions and an
    integral) instead of one per call; SymPy's cache is kept between the calls. Each call
    keeps its own time limit; after a timeout the next call starts a new worker.
    """
    if getattr(_local, "session", None) is not None or _IN_WORKER or not USE_WORKER:
        yield
        return
    ctx = _context()
    if ctx is None:
        yield
        return
    _local.session = _Worker(ctx)
    try:
        yield
    finally:
        session, _local.session = _local.session, None
        session.close()


def bounded_call(func: Callable[..., Any], args: tuple[Any, ...], timeout: float) -> Any:
    """``func(*args)`` in a worker process that is ended after ``timeout`` seconds.

    On Linux the worker is forked (about 10 ms); elsewhere it is spawned, which imports labc
    again (about a second). Within :func:`worker_session` one worker serves every call.
    The worker's address space may grow by :data:`WORKER_MEMORY`. Without a way to start a
    worker (inside a daemonic process, or when :data:`USE_WORKER` is False) the call runs
    here, without a time limit.

    Parameters
    ----------
    func : callable
        A module-level function (it is sent to the worker by name); its result must pickle.
    args : tuple
        Its arguments (they must pickle).
    timeout : float
        Seconds.

    Returns
    -------
    Any
        What ``func`` returned.

    Raises
    ------
    LabcError
        Whatever :class:`~labc.errors.LabcError` ``func`` raised (e.g. an ExpressionError).
    BoundedCallError
        ``func`` ran out of time or memory, the worker crashed, or ``func`` raised another
        exception (``kind = "error"``, ``detail`` = its type and message).
    KeyboardInterrupt
        The worker is ended first.
    """
    if _IN_WORKER or not USE_WORKER:
        return _result(*_outcome(func, args))
    session = getattr(_local, "session", None)
    if session is None:
        with worker_session():
            if getattr(_local, "session", None) is None:  # no worker possible here
                return _result(*_outcome(func, args))
            return bounded_call(func, args, timeout)
    outcome = session.call(func, args, timeout)
    if outcome is None:
        outcome = _outcome(func, args)
    return _result(*outcome)


def _result(status: str, value: Any) -> Any:
    if status == "ok":
        return value
    if status == "labc":
        raise value
    if status == "memory":
        raise BoundedCallError("memory", f"more than {WORKER_MEMORY / 1024**3:g} GiB")
    raise BoundedCallError("error", str(value))
