"""A disk cache of what SymPy makes of a reference formula, so that a run can skip SymPy.

Turning formula text into a reference costs SymPy's import (about a quarter of a second)
and its work: parsing, differentiating, integrating the admissible xi3, lambdifying. The
outcome depends only on the formula and on the versions of labc, SymPy and NumPy, so it is
kept on disk, one small JSON file per formula (or per xi3 integral):

* the NumPy code ``lambdify`` printed for each derivative (run again with the same NumPy
  namespace it had: the same functions, the same values);
* the program of each derivative for the compiled engine (:mod:`labc.compiled.programs`),
  or why it has none.

The SymPy expressions themselves are rebuilt from the formula when something asks for them.
Only formulas whose code uses NumPy alone are kept; the key holds the limits of
:mod:`labc.limits` that SymPy's work is checked against. Folder: ``$LABC_CACHE_DIR``, else
``$XDG_CACHE_HOME/labc`` (``~/.cache/labc``); ``LABC_CACHE_DIR=""`` turns the cache off. A
missing, unreadable or stale file is a miss: the reference is made by SymPy again.
"""

from __future__ import annotations

import ast
import builtins
import functools
import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

#: Bumped when the layout of an entry changes.
FORMAT = 1
#: The modules whose code decides what an entry holds: their text is part of every key.
_SOURCES = ("base.py", "expression.py", "../compiled/programs.py")


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off (``LABC_CACHE_DIR=""``)."""
    env = os.environ.get("LABC_CACHE_DIR")
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "labc" / "references"


@functools.cache
def _fingerprint() -> str:
    """labc's code that makes entries, and the SymPy and NumPy versions: a change of any is a new key."""
    from importlib.metadata import PackageNotFoundError, version

    digest = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in _SOURCES:
        digest.update((here / name).read_bytes())
    try:
        sympy_version = version("sympy")
    except PackageNotFoundError:
        sympy_version = "unknown"
    digest.update(f"{FORMAT} {sympy_version} {np.__version__}".encode())
    return digest.hexdigest()


def _limits() -> list[float]:
    """The limits (:mod:`labc.limits`, settable at run time) that decide whether SymPy's work is accepted:
    part of the key, so that a formula is checked again against changed limits."""
    from labc import limits

    return [limits.MAX_EXPRESSION_LENGTH, limits.MAX_EXPRESSION_DEPTH, limits.MAX_FUNCTION_CALLS,
            limits.MAX_EXPONENT, limits.MAX_EXPRESSION_NODES, limits.DIFFERENTIATION_TIMEOUT,
            limits.INTEGRATION_TIMEOUT, limits.WORKER_MEMORY]


def _path(kind: str, parts: list[Any]) -> Path | None:
    folder = cache_dir()
    if folder is None:
        return None
    key = hashlib.sha256(json.dumps([_fingerprint(), _limits(), kind, parts]).encode()).hexdigest()
    return folder / f"{kind}-{key[:40]}.json"


def load(kind: str, parts: list[Any]) -> dict[str, Any] | None:
    """The entry stored for (kind, parts), or None."""
    path = _path(kind, parts)
    if path is None:
        return None
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or entry.get("parts") != parts or len(entry.get("sources", ())) != 5:
        return None
    # A file is data: code and programs that are not what labc writes make the entry a miss.
    if not all(isinstance(c, str) and is_printed_arithmetic(c) for c in entry["sources"]):
        return None
    if not isinstance(entry.get("programs"), list) or not all(
            isinstance(p, str) or is_program(p) for p in entry["programs"]):
        return None
    # An admissible xi3 keeps SymPy's exact form of itself, read without eval: checked like the code.
    if "srepr" in entry and not is_sympy_repr(entry["srepr"]):
        return None
    return entry


def is_program(item: Any) -> bool:
    """Whether ``item`` is ``[ops, consts, peak]`` of a well-formed program (:mod:`labc.compiled.programs`).

    The interpreter trusts its programs (no bounds checks in the kernel): every opcode must be
    known, every constant index in range, and the stack must hold what each instruction pops,
    never deeper than ``peak`` <= STACK, ending with one value.
    """
    from labc.compiled import programs as P

    if not (isinstance(item, list) and len(item) == 3):
        return False
    ops, consts, peak = item
    if not (isinstance(ops, list) and isinstance(consts, list) and type(peak) is int and 0 < peak <= P.STACK):
        return False
    if len(ops) % 2 or not all(type(v) is int for v in ops) or not all(type(c) in (int, float) for c in consts):
        return False
    unary = set(range(P.SIN, P.ATANH + 1))
    depth = 0
    for op, arg in zip(ops[0::2], ops[1::2]):
        if op in (P.CONST, P.TRUNC, P.UNTIL, P.POLY) and not 0 <= arg < len(consts):
            return False
        if op == P.POLY:
            m = consts[arg]
            if not (float(m).is_integer() and 1 <= m and arg + int(m) < len(consts)):
                return False
        if op in (P.CONST, P.TIME):
            depth += 1
        elif P.ADD <= op <= P.POW:
            if depth < 2:
                return False
            depth -= 1
        elif op in (P.NEG, P.POLY, P.TRUNC) or op in unary:
            if depth < 1:
                return False
        elif op != P.UNTIL:
            return False
        if depth > peak:
            return False
    return depth == 1


def store(kind: str, parts: list[Any], entry: dict[str, Any]) -> None:
    """Keep an entry (atomically; a folder that cannot be written is no error: nothing is kept)."""
    path = _path(kind, parts)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({**entry, "parts": parts}), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        pass


#: The names lambdify's common subexpression elimination gives its temporaries (SymPy's ``cse``: x0, x1, ...).
_CSE_NAME = re.compile(r"x[0-9]+")
#: The largest base of a power of two numbers in printed code (with exponents up to MAX_EXPONENT).
_LARGEST_BASE = 1e15
_OPERATORS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.Mod, ast.FloorDiv)


def is_printed_arithmetic(code: str) -> bool:
    """Whether ``code`` is what ``lambdify`` prints for a formula, and nothing else.

    A file on disk is data: before its code runs, its syntax tree must be one function
    ``_lambdifygenerated(t)`` returning an expression made of numbers, ``t``, arithmetic
    operators and calls of NumPy's elementwise functions (ufuncs) and constants by name. The
    common subexpressions that ``lambdify(..., cse=True)`` takes out come first, as
    assignments ``x0 = ...``, ``x1 = ...`` of such expressions, each name assigned once and
    before it is read. A cache entry that is anything else (tampered with, or from a printer
    we do not know) is a miss, and SymPy makes the reference again.
    """
    try:
        tree = ast.parse(code, mode="exec")
    except (SyntaxError, ValueError):
        return False
    if len(tree.body) != 1 or not isinstance(fn := tree.body[0], ast.FunctionDef):
        return False
    if (fn.name != "_lambdifygenerated" or fn.decorator_list or fn.returns is not None
            or [a.arg for a in fn.args.args] != ["t"] or fn.args.args[0].annotation is not None
            or fn.args.vararg or fn.args.kwarg or fn.args.kwonlyargs or fn.args.defaults or fn.args.posonlyargs
            or getattr(fn, "type_params", None) or not fn.body or not isinstance(fn.body[-1], ast.Return)):
        return False
    assigned: dict[str, bool] = {}  # the common subexpressions so far: whether each depends on t

    def varies(node: ast.AST) -> bool:
        return any(isinstance(n, ast.Name) and (n.id == "t" or assigned.get(n.id, False)) for n in ast.walk(node))

    def ok(node: ast.AST) -> bool:
        if isinstance(node, ast.Constant):
            return type(node.value) in (int, float)
        if isinstance(node, ast.Name):
            return (node.id == "t" or node.id in assigned
                    or isinstance(getattr(np, node.id, None), (np.ufunc, float)))
        if isinstance(node, ast.BinOp):
            if not (isinstance(node.op, _OPERATORS) and ok(node.left) and ok(node.right)):
                return False
            # A power of numbers alone runs in Python's integers: 9**9**9 would take the run's memory.
            return not isinstance(node.op, ast.Pow) or varies(node) or _small_power(node)
        if isinstance(node, ast.UnaryOp):
            return isinstance(node.op, _OPERATORS) and ok(node.operand)
        if isinstance(node, ast.Call):
            f = getattr(np, node.func.id, None) if isinstance(node.func, ast.Name) else None
            # Exactly the ufunc's inputs: one more positional argument would be its output array (t itself).
            return (isinstance(f, np.ufunc) and not node.keywords and len(node.args) == f.nin
                    and all(ok(a) for a in node.args))
        return False

    for statement in fn.body[:-1]:
        if not (isinstance(statement, ast.Assign) and len(statement.targets) == 1
                and isinstance(name := statement.targets[0], ast.Name) and _CSE_NAME.fullmatch(name.id)
                and name.id not in assigned and ok(statement.value)):
            return False
        assigned[name.id] = varies(statement.value)
    return fn.body[-1].value is not None and ok(fn.body[-1].value)


def _literal(node: ast.AST) -> float | None:
    """The value of a number as lambdify prints one (``2``, ``-0.5``, ``1/3``), else None."""
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        value = _literal(node.operand)
        return None if value is None else (-value if isinstance(node.op, ast.USub) else value)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        a, b = _literal(node.left), _literal(node.right)
        return None if a is None or b is None or b == 0 else a / b
    return None


def _small_power(node: ast.BinOp) -> bool:
    """A power of two printed numbers whose value stays small (``2**(1/3)``; not ``9**999999``)."""
    from labc.limits import MAX_EXPONENT

    base, exponent = _literal(node.left), _literal(node.right)
    return (base is not None and exponent is not None and abs(base) <= _LARGEST_BASE
            and abs(exponent) <= MAX_EXPONENT)


def functions_from(sources: list[str]) -> tuple[Any, ...] | None:
    """The lambdified functions again, from the code ``lambdify`` printed (NumPy namespace, as it had).

    None when a source is not printed arithmetic (:func:`is_printed_arithmetic`): a miss.
    """
    import linecache

    if not all(isinstance(code, str) and is_printed_arithmetic(code) for code in sources):
        return None
    out = []
    for k, code in enumerate(sources):
        namespace = {**np.__dict__, "builtins": builtins, "range": range}
        local: dict[str, Any] = {}
        filename = f"<labc-cached-derivative-{k}-{hashlib.sha1(code.encode()).hexdigest()[:12]}>"
        linecache.cache[filename] = (len(code), None, code.splitlines(True), filename)  # tracebacks show it
        exec(compile(code, filename, "exec"), namespace, local)  # noqa: S102 - checked: arithmetic and ufuncs only
        out.append(local["_lambdifygenerated"])
    return tuple(out)


def entry_for(functions: tuple[Any, ...], symbolic: tuple[Any, ...]) -> dict[str, Any] | None:
    """What to keep of a reference just made: its printed code and its programs (None: not cacheable)."""
    import inspect

    from labc.compiled.programs import (  # numpy only, no Numba
        NotCompilable,
        Program,
        emit_sympy,
    )

    try:
        sources = [inspect.getsource(f) for f in functions]
    except (OSError, TypeError):
        return None
    programs: list[Any] = []
    for d in symbolic:
        prog = Program()
        try:
            emit_sympy(prog, d)
        except NotCompilable as exc:
            programs.append(str(exc))
            continue
        except RecursionError:
            return None
        programs.append([prog.ops, prog.consts, prog.peak])
    return {"sources": sources, "programs": programs}


#: SymPy's classes and functions an admissible xi3's ``srepr`` may name (what a NumPy-only
#: integral is made of), with how many arguments each takes (None: any number).
SREPR_CALLS: dict[str, int | None] = {
    "Add": None, "Mul": None, "Pow": 2, "Integer": 1, "Rational": 2, "Float": 1, "Symbol": 1,
    **{f: 1 for f in ("sin", "cos", "tan", "exp", "log", "tanh", "sinh", "cosh", "atan", "asin", "acos",
                      "asinh", "acosh", "atanh", "Abs")},
}
#: The constants an ``srepr`` may name.
SREPR_NAMES = ("pi", "E")
_FLOAT_TEXT = re.compile(r"-?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:e[-+]?[0-9]+)?")
#: Integers in an ``srepr`` have at most this many digits.
_SREPR_DIGITS = 30


def is_sympy_repr(text: Any) -> bool:
    """Whether ``text`` is the ``srepr`` of an expression in t that labc writes, and nothing else.

    Checked on its syntax tree, without SymPy: calls of :data:`SREPR_CALLS` with their numbers
    of arguments, ``Symbol('t', real=True)``, ``Integer`` and ``Rational`` of integers of at
    most 30 digits, ``Float`` of a decimal text with an integer ``precision``, the constants
    :data:`SREPR_NAMES`, and numeric exponents up to ``labc.limits.MAX_EXPONENT``. A cache
    entry whose ``srepr`` is anything else is a miss. :func:`labc.references.base.expression_from_srepr`
    then builds the expression from the same tree by calling those classes; nothing is evaluated.
    """
    from labc.limits import MAX_EXPONENT

    if not isinstance(text, str) or len(text) > 1_000_000:
        return False
    try:
        tree = ast.parse(text, mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return False

    def integer(node: ast.AST) -> bool:
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            node = node.operand
        return (isinstance(node, ast.Constant) and type(node.value) is int
                and abs(node.value) < 10 ** _SREPR_DIGITS)

    def number(node: ast.AST) -> float | None:
        """The value of a numeric node (Integer, Rational, Float), else None."""
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
            return None
        a = node.args
        if node.func.id == "Integer":
            return float(a[0].value if isinstance(a[0], ast.Constant) else -a[0].operand.value)
        if node.func.id == "Rational":
            p, q = (x.value if isinstance(x, ast.Constant) else -x.operand.value for x in a)
            return p / q if q else None
        if node.func.id == "Float":
            return float(a[0].value)
        return None

    def ok(node: ast.AST, depth: int = 0) -> bool:
        if depth > 200:
            return False
        if isinstance(node, ast.Name):
            return node.id in SREPR_NAMES
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in SREPR_CALLS):
            return False
        name, args, keywords = node.func.id, node.args, node.keywords
        arity = SREPR_CALLS[name]
        if (arity is not None and len(args) != arity) or any(isinstance(a, ast.Starred) for a in args):
            return False
        if name == "Symbol":
            return (isinstance(args[0], ast.Constant) and args[0].value == "t" and len(keywords) == 1
                    and keywords[0].arg == "real" and isinstance(keywords[0].value, ast.Constant)
                    and keywords[0].value.value is True)
        if name == "Float":
            return (isinstance(args[0], ast.Constant) and isinstance(args[0].value, str)
                    and _FLOAT_TEXT.fullmatch(args[0].value) is not None and len(args[0].value) < 64
                    and all(k.arg == "precision" and isinstance(k.value, ast.Constant)
                            and type(k.value.value) is int and 0 < k.value.value <= 1000 for k in keywords))
        if keywords:
            return False
        if name in ("Integer", "Rational"):
            return all(integer(a) for a in args) and (name == "Integer" or not _is_zero(args[1]))
        if name == "Pow":
            exponent = number(args[1]) if ok(args[1], depth + 1) else None
            if exponent is not None and abs(exponent) > MAX_EXPONENT:
                return False
        return bool(args) and all(ok(a, depth + 1) for a in args)

    return ok(tree.body)


def _is_zero(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and node.value == 0
