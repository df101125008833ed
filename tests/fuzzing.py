"""A seeded generator of hostile scenario files, and a runner of the ``labc`` command on them.

Used by ``tests/test_fuzz.py`` (a sample, in the default suite) and by
``benchmarks/fuzz_corpus.py`` (the whole corpus). Every case is one TOML file (or
garbage) and one command, ``labc run FILE --out out --no-figures`` or ``labc analyze
FILE``, run in a separate process in its own empty folder, with a time limit and a cap on
its address space. A case passes when:

* the exit code is one of 0, 1, 2, 3, 4, and exactly 2 when the input is bad;
* stderr holds at most one line (exactly one, ``labc: ...``, when the exit code is not 0),
  with no ``Traceback`` and no ``internal error`` anywhere in the output;
* nothing is written outside the output folder (the folder is listed after the run);
* it ends within the time limit.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Seconds a case may take.
CASE_TIMEOUT = 60.0
#: Address space of a case's process, bytes.
CASE_MEMORY = 2 * 1024**3
#: Exit codes a case may end with.
EXIT_CODES = (0, 1, 2, 3, 4)


# -- TOML writing ---------------------------------------------------------------------------


class Raw(str):
    """Text written into the TOML file as it is (a datetime, a broken value)."""


def _value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _key(k: str) -> str:
    bare = k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k)
    return k if bare else json.dumps(k, ensure_ascii=False)


def toml_text(data: dict[str, Any]) -> str:
    """TOML for a scenario-shaped dict: top-level values, then one ``[table]`` per dict value."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def base_tracking() -> dict[str, Any]:
    """A small valid tracking scenario (2 s, 41 rows)."""
    return {
        "name": "fuzz", "controller": "tracking", "duration": 2.0,
        "initial": {"xi": [1.1, 0.0, 0.05], "xi_dot": [0.0, 0.0, 0.0]},
        "gains": {"k10": 1.0, "k11": 2.0, "k20": 4.0, "k21": 4.0, "k30": 9.0, "k31": 6.0},
        "reference": {"xi1": "0.5*t**2 + 1", "xi3": "0.1*t**2 + 0.2*sin(t)"},
        "simulation": {"rtol": 1e-8, "atol": 1e-10, "output_step": 0.05, "wall_time": 20.0},
    }


def base_positioning() -> dict[str, Any]:
    """A small valid positioning scenario."""
    return {
        "name": "fuzz-pos", "controller": "positioning", "duration": 2.0,
        "initial": {"xi": [1.0, 0.0, 1e-3]},
        "gains": {"k10": 0.15, "k11": 0.15, "k20": 0.45, "k21": 0.45, "k30": 0.95, "k31": 0.95},
        "simulation": {"output_step": 0.05, "wall_time": 20.0},
    }


# -- cases ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One hostile input and the command run on it.

    Attributes
    ----------
    kind : str
        The generator that made it.
    name : str
        A short description.
    data : bytes
        The file.
    command : str
        ``"run"`` or ``"analyze"``.
    bad : bool
        The input is bad for this command: exit code 2 is required.
    slow : bool
        Expected to take long (a SymPy time limit): left out of the default sample.
    default_out : bool
        ``labc run`` without ``--out`` (outputs go to ``labc-out/<name>``).
    """

    kind: str
    name: str
    data: bytes
    command: str
    bad: bool
    slow: bool = False
    default_out: bool = False


INJECTIONS = (
    "__import__('os').system('touch pwned')",
    "().__class__.__bases__[0].__subclasses__()",
    "eval('1')", "exec('import os')", "open('pwned', 'w')", "lambda: 0", "[x for x in (1,)]",
    "t.__class__", "globals()", "sin.__globals__", "f'{t}'", "__builtins__", "sympify('t')",
    "t if 1 else 0", "import os", "os.system('touch pwned')", "(t:=1)", "sin(t); open('pwned','w')",
    "getattr(t, 'x')", "Symbol('x')", "S.Zero", "t\n__import__('os')", "\x00t", "t)", "breakpoint()",
    "sin(t)(1)", "t[0]", "{'a': t}", "*t", "t ** (lambda: 1)()", "0 or __import__('os')", "e.__class__",
    "pi.__doc__", "sin(t, __import__('os'))", "sin(x=t)", "'\\x41'", "b't'", "...", "None", "True + t",
    "1j*t", "t @ t", "t ^ 2", "~t", "not t", "t < 1", "t % 2", "t // 2", "t << 2", "async", "await t",
    "yield t",
)

HOSTILE_EXPRESSIONS: tuple[tuple[str, str, bool], ...] = (
    # (reference key, expression, slow)
    ("xi3", "sin(" * 40 + "t" + ")" * 40, False),
    ("xi3", "sin(" * 199 + "t" + ")" * 199, False),
    ("xi3", "**".join(["t"] * 100), False),
    ("xi3", "*".join(f"sin({i + 1}*t)" for i in range(25)), False),
    ("xi3", "sin(" * 12 + "t" + ")" * 12, False),
    ("xi3", "+".join(["sin(t)"] * 60), False),
    ("xi3", "-" * 500 + "t", False),
    ("xi3", "(" * 150 + "t" + ")" * 150, False),
    ("xi3", "t" * 1001, False),
    ("xi3", "10**10**10", False),
    ("xi3", "1e999*t", False),
    ("xi3", "(t**50)**3", False),
    ("xi3", "asin(9)*t", False),
    ("xi3", "log(-1)*t", False),
    ("xi3", "1/0", False),
    ("xi3", "t**t**t**t**t**t**t", False),
    ("xi2", "1/(1+t**5)", False),
    ("xi2", "(1+t)**100*sin(t)", True),
    ("xi2", "exp(exp(exp(exp(exp(t)))))", False),
)

HOSTILE_REFERENCES = ("exp(exp(exp(exp(exp(t)))))", "log(t)", "1/t", "sqrt(t-1)", "sin(t)/t", "log(t-0.5)",
                      "1/(t-1)", "tan(t)**2/(t-1)**2")

#: (table, key, out-of-range value, bad for analyze too)
OUT_OF_RANGE: tuple[tuple[str | None, str, Any, bool], ...] = (
    (None, "duration", 1e308, True), (None, "duration", 1e12, True), (None, "duration", 1e7, True),
    (None, "duration", 10**400, True), (None, "duration", -1.0, True), (None, "duration", 0, True),
    (None, "duration", Raw("1" + "0" * 5000), True), ("gains", "k10", Raw("-" + "9" * 10000), True),
    (None, "duration", Raw("inf"), True), (None, "duration", Raw("nan"), True),
    ("initial", "xi", [1e150, 1e150, 1e150], True), ("initial", "xi_dot", [0.0, 1e7, 0.0], True),
    ("gains", "k10", 10**400, True), ("gains", "k10", 1e308, True), ("gains", "k31", 1e-300, True),
    ("gains", "k20", -1.0, True), ("gains", "k21", 0.0, True),
    ("simulation", "max_step", 1e-300, True), ("simulation", "max_step", 1e-9, True),
    ("simulation", "sample_time", 10.0, True), ("simulation", "rtol", 1e-300, True),
    ("simulation", "rtol", 1e3, True), ("simulation", "atol", 1e-300, True), ("simulation", "atol", 10.0, True),
    ("simulation", "max_xi2_ez", 1e300, True), ("simulation", "max_xi2_ez", 0.0, True),
    ("simulation", "divergence_bound", 1e308, True), ("simulation", "divergence_bound", 1e-300, True),
    ("simulation", "wall_time", 1e300, True), ("simulation", "wall_time", -5.0, True),
    ("simulation", "max_rows", 0, True), ("simulation", "max_rows", 2.5, True),
    ("simulation", "max_rows", 10**30, True),
    ("plan", "horizon", 1e-300, True),
    ("simulation", "output_step", 1e-7, False), ("simulation", "sample_time", 1e-7, False),
    ("simulation", "output_step", 1e-300, False),
)

#: (table, key, wrong value)
WRONG_TYPES: tuple[tuple[str | None, str, Any], ...] = (
    (None, "duration", "long"), (None, "duration", True), (None, "duration", [1.0]), (None, "duration", {"a": 1}),
    (None, "duration", Raw("1979-05-27T07:32:00Z")), (None, "name", 5), (None, "name", ["a"]),
    (None, "description", {"x": 1}), (None, "controller", 1), (None, "controller", "Tracking"),
    (None, "controller", "../../etc"), (None, "task", "swimming"), (None, "plant", "chained"),
    (None, "initial", [1, 2, 3]), (None, "gains", "high"), (None, "reference", 3.0), (None, "simulation", [1]),
    ("initial", "xi", [1.0, 2.0]), ("initial", "xi", [1.0, 2.0, "3"]), ("initial", "xi", "1, 2, 3"),
    ("initial", "xi", [[1.0], [2.0], [3.0]]), ("initial", "xi_dot", {"a": 1}),
    ("gains", "k10", "one"), ("gains", "k11", [1.0]), ("gains", "k20", True), ("gains", "k30", {"v": 1}),
    ("gains", "k31", Raw("07:32:00")),
    ("reference", "xi1", True), ("reference", "xi1", [1.0]), ("reference", "xi3", {"a": "t"}),
    ("reference", "xi1", ""), ("reference", "xi1", "   "),
    ("simulation", "method", "Euler"), ("simulation", "method", 45), ("simulation", "rtol", "tight"),
    ("simulation", "output_step", [0.1]), ("simulation", "sample_time", "fast"),
    ("simulation", "derivatives", "backward"), ("simulation", "on_singularity", "continue"),
    ("simulation", "on_singularity", "explode"), ("simulation", "max_rows", "many"),
)


def _toml(data: dict[str, Any]) -> bytes:
    return toml_text(data).encode("utf-8")


def _set(data: dict[str, Any], table: str | None, key: str, value: Any) -> dict[str, Any]:
    if table is None:
        data[key] = value
    else:
        data.setdefault(table, {})[key] = value
    return data


def _command(rng: random.Random) -> str:
    return "run" if rng.random() < 0.7 else "analyze"


def gen_garbage_bytes(rng: random.Random) -> Case:
    """Random bytes, often not UTF-8."""
    n = rng.choice([0, 1, 10, 200, 3000])
    data = bytes(rng.randrange(256) for _ in range(n))
    return Case("garbage_bytes", f"{n} random bytes", data, _command(rng), True)


_TOKENS = ("[", "]", "[[", "]]", "{", "}", "=", '"', "'", '"""', "a", "xi", "1", "1.5e3", "\n", ".", ",", "#",
           "true", "1979-05-27", "gains", "duration", " ", "\t", "\\", "inf", "-", "+", "\u00e9", "\u202e")


def gen_garbage_toml(rng: random.Random) -> Case:
    """A random stream of TOML tokens (rarely valid; never a scenario)."""
    data = "".join(rng.choice(_TOKENS) for _ in range(rng.randint(1, 400)))
    return Case("garbage_toml", "token soup", data.encode("utf-8"), _command(rng), True)


def gen_wrong_type(rng: random.Random) -> Case:
    """One key of a valid scenario with a value of the wrong type."""
    table, key, value = rng.choice(WRONG_TYPES)
    data = _set(base_tracking(), table, key, value)
    return Case("wrong_type", f"{table or ''}.{key} = {str(value)[:40]}", _toml(data), _command(rng), True)


def gen_unknown_key(rng: random.Random) -> Case:
    """A valid scenario with one key it does not know."""
    data = base_tracking()
    key = rng.choice(["bogus", "Duration", "xi4", "k40", "method ", "__class__", "\u0430", "k" * 3000, "a.b",
                      "", "\U0001f600", "eval"])
    table = rng.choice([None, "initial", "gains", "reference", "simulation", "plan", "law", "limits"])
    if table is None:
        data[key] = 1
    else:
        data.setdefault(table, {})[key] = 1
    return Case("unknown_key", f"{table}.{key[:20]}", _toml(data), _command(rng), True)


def gen_injection(rng: random.Random) -> Case:
    """Code instead of a formula (never executed: the parser has a whitelist)."""
    text = rng.choice(INJECTIONS)
    data = base_tracking()
    data["reference"][rng.choice(["xi1", "xi3"])] = text
    return Case("injection", text[:40], _toml(data), _command(rng), True)


def gen_deep_nesting(rng: random.Random) -> Case:
    """Arrays, inline tables or dotted keys nested past the limit."""
    depth = rng.choice([51, 60, 300, 1000, 5000])
    form = rng.choice(["array", "table", "dotted", "header"])
    text = toml_text(base_tracking())
    if form == "array":
        text += "\n[extra]\nx = " + "[" * depth + "1" + "]" * depth + "\n"
    elif form == "table":
        text += "\n[extra]\nx = " + "{a = " * depth + "1" + "}" * depth + "\n"
    elif form == "dotted":
        text = "a" + ".a" * depth + " = 1\n" + text
    else:
        text += "\n[a" + ".a" * depth + "]\nb = 1\n"
    return Case("deep_nesting", f"{form} {depth}", text.encode("utf-8"), _command(rng), True)


def gen_huge_file(rng: random.Random) -> Case:
    """A file past 1 MB (a long comment, or a long string value)."""
    text = toml_text(base_tracking())
    n = rng.choice([1_000_001, 3_000_000])
    text = text + "#" + "x" * n + "\n" if rng.random() < 0.5 else text.replace('"fuzz"', '"' + "n" * n + '"')
    return Case("huge_file", f"{n} bytes", text.encode("utf-8"), _command(rng), True)


def gen_hostile_expression(rng: random.Random) -> Case:
    """Formulas that would make SymPy or the parser hang, recurse or build huge numbers."""
    key, text, slow = rng.choice(HOSTILE_EXPRESSIONS)
    data = base_tracking()
    if key == "xi2":
        data["reference"] = {"xi1": "0.5*t**2 + 1", "xi2": text}
    else:
        data["reference"][key] = text
    return Case("hostile_expression", f"{key} = {text[:40]}", _toml(data), _command(rng), True, slow=slow)


def gen_out_of_range(rng: random.Random) -> Case:
    """A number outside its documented range (or one that makes too many rows)."""
    table, key, value, bad_for_analyze = rng.choice(OUT_OF_RANGE)
    command = _command(rng)
    data = _set(base_tracking(), table, key, value)
    return Case("out_of_range", f"{table or ''}.{key} = {str(value)[:30]}", _toml(data), command,
                bad=command == "run" or bad_for_analyze)


def gen_hostile_reference(rng: random.Random) -> Case:
    """References that overflow or are undefined at t = 0 or inside the horizon."""
    text = rng.choice(HOSTILE_REFERENCES)
    key = rng.choice(["xi1", "xi2", "xi3"])
    data = base_tracking()
    if key == "xi2":
        data["reference"] = {"xi1": "0.5*t**2 + 1", "xi2": text}
    else:
        data["reference"][key] = text
    return Case("hostile_reference", f"{key} = {text}", _toml(data), _command(rng), True)


_LEAVES = ("t", "1", "0.5", "2", "pi", "e", "0.25*t")
_FUNCTIONS = ("sin", "cos", "exp", "tanh", "atan", "sqrt", "log", "cosh")


def _formula(rng: random.Random, depth: int = 3) -> str:
    if depth == 0 or rng.random() < 0.3:
        return rng.choice(_LEAVES)
    form = rng.randrange(5)
    a = _formula(rng, depth - 1)
    if form == 0:
        return f"{rng.choice(_FUNCTIONS)}({a})"
    if form == 1:
        return f"({a})**{rng.randint(1, 3)}"
    op = rng.choice("+-*/")
    return f"({a}) {op} ({_formula(rng, depth - 1)})"


def gen_valid_random(rng: random.Random) -> Case:
    """A random valid-looking scenario with odd but admissible values: any outcome, within time."""
    data = base_tracking() if rng.random() < 0.6 else base_positioning()
    data["duration"] = rng.choice([0.5, 1.0, 2.0, 3.0])
    data["gains"] = {k: float(f"{10 ** rng.uniform(-1, 1.7):.3g}") for k in data["gains"]}
    data["initial"]["xi"] = [round(rng.uniform(-3, 3), 3) for _ in range(3)]
    sim = data["simulation"]
    sim["method"] = rng.choice(["DOP853", "RK45", "RK23", "LSODA", "Radau"])
    sim["wall_time"] = 15.0
    if rng.random() < 0.3:
        sim["sample_time"] = rng.choice([0.01, 0.05, 0.1])
        sim["output_step"] = sim["sample_time"]
        if rng.random() < 0.5:
            sim["derivatives"] = "backward"
            sim["on_singularity"] = rng.choice(["stop", "continue"])
    if rng.random() < 0.3:
        data["law"] = {"sacrificed": "damped", "epsilon": rng.choice([1e-3, 0.1])}
    if "reference" in data:
        choice = rng.random()
        if choice < 0.5:
            data["reference"] = {"xi1": f"1 + 0.5*t**2 + 0.1*({_formula(rng, 2)})", "xi3": _formula(rng)}
        elif choice < 0.8:
            data["reference"] = {"xi1": "1 + 0.5*t**2", "xi2": _formula(rng, 1)}
    default_out = rng.random() < 0.2
    if default_out:
        data["name"] = rng.choice(["../../escape", "/etc/passwd", "a/b/../../c", "..", ".hidden", "CON", "x" * 300,
                                   "na\u0000me", "\u202eevil"])
    return Case("valid_random", f"{data['controller']} {sim['method']}", _toml(data), _command(rng), False,
                default_out=default_out)


GENERATORS: dict[str, Callable[[random.Random], Case]] = {
    "garbage_bytes": gen_garbage_bytes,
    "garbage_toml": gen_garbage_toml,
    "wrong_type": gen_wrong_type,
    "unknown_key": gen_unknown_key,
    "injection": gen_injection,
    "deep_nesting": gen_deep_nesting,
    "huge_file": gen_huge_file,
    "hostile_expression": gen_hostile_expression,
    "out_of_range": gen_out_of_range,
    "hostile_reference": gen_hostile_reference,
    "valid_random": gen_valid_random,
}


def corpus(seed: int, per_kind: int) -> list[Case]:
    """``per_kind`` cases of every kind, from ``seed`` (the same seed gives the same cases)."""
    rng = random.Random(seed)
    return [make(rng) for _ in range(per_kind) for make in GENERATORS.values()]


def sample(seed: int, size: int, slow: bool = False) -> list[Case]:
    """``size`` cases with every kind present (slow ones left out unless ``slow``)."""
    cases = [c for c in corpus(seed, per_kind=max(3, size)) if slow or not c.slow]
    rng = random.Random(seed + 1)
    by_kind: dict[str, list[Case]] = {}
    for case in cases:
        by_kind.setdefault(case.kind, []).append(case)
    chosen = [group[0] for group in by_kind.values()]
    rest = [c for group in by_kind.values() for c in group[1:]]
    rng.shuffle(rest)
    return chosen + rest[: max(0, size - len(chosen))]


# -- running --------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What a case did, and what was wrong with it (``problems`` empty: passed)."""

    case: Case
    returncode: int | None
    seconds: float
    stderr: str
    problems: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.problems

    def describe(self) -> str:
        """One line for a report."""
        head = f"[{self.case.kind}] {self.case.name!r} ({self.case.command}): exit {self.returncode}, " \
               f"{self.seconds:.1f} s"
        return head + ("" if self.passed else " -- " + "; ".join(self.problems)) + \
            f" | stderr: {self.stderr.strip()[:300]!r}"


def _limits() -> None:  # runs in the child before exec
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (CASE_MEMORY, CASE_MEMORY))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def run_case(case: Case, timeout: float = CASE_TIMEOUT) -> Outcome:
    """Run one case in a fresh temporary folder and check it (see the module docstring)."""
    with tempfile.TemporaryDirectory(prefix="labc-fuzz-") as top:
        work = Path(top) / "work"
        work.mkdir()
        (work / "case.toml").write_bytes(case.data)
        args = [sys.executable, "-m", "labc", case.command, "case.toml"]
        if case.command == "run":
            args += (["--no-figures"] if case.default_out else ["--out", "out", "--no-figures"])
        env = {**os.environ, "MPLBACKEND": "Agg", "MPLCONFIGDIR": str(Path(top) / "mpl"),
               "PYTHONDONTWRITEBYTECODE": "1"}
        env.pop("LABC_PROGRESS", None)
        env.pop("LABC_DEBUG", None)
        start = time.monotonic()
        proc = subprocess.Popen(args, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                                preexec_fn=_limits, start_new_session=True)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            return Outcome(case, None, time.monotonic() - start, err.decode("utf-8", "replace"),
                           [f"did not end within {timeout:g} s"])
        seconds = time.monotonic() - start
        stdout, stderr = out.decode("utf-8", "replace"), err.decode("utf-8", "replace")
        outcome = Outcome(case, proc.returncode, seconds, stderr)
        problems = outcome.problems
        if proc.returncode not in EXIT_CODES:
            problems.append(f"exit code {proc.returncode} is not one of {EXIT_CODES}")
        if case.bad and proc.returncode != 2:
            problems.append("bad input but the exit code is not 2")
        lines = stderr.strip().splitlines()
        if proc.returncode != 0 and (len(lines) != 1 or not lines[0].startswith("labc: ")):
            problems.append(f"stderr is {len(lines)} lines, not one 'labc: ...' line")
        if proc.returncode == 0 and len(lines) > 1:
            problems.append(f"stderr is {len(lines)} lines")
        for text in (stdout, stderr):
            if "Traceback" in text or "internal error" in text:
                problems.append("a traceback or an internal error")
                break
        allowed = "out" if not case.default_out else "labc-out"
        for path in sorted(_tree(work) - {"case.toml"}):
            if case.command != "run" or not (path == allowed or path.startswith(allowed + os.sep)):
                problems.append(f"wrote {path!r} outside the output folder")
                break
        return outcome


def run_cases(cases: Iterable[Case], jobs: int = 2, timeout: float = CASE_TIMEOUT) -> list[Outcome]:
    """Run cases ``jobs`` at a time; outcomes in the order of ``cases``."""
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(lambda c: run_case(c, timeout), cases))
