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

import builtins
import functools
import hashlib
import json
import os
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
    return entry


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


def functions_from(sources: list[str]) -> tuple[Any, ...]:
    """The lambdified functions again, from the code ``lambdify`` printed (NumPy namespace, as it had)."""
    import linecache

    out = []
    for k, code in enumerate(sources):
        namespace = {**np.__dict__, "builtins": builtins, "range": range}
        local: dict[str, Any] = {}
        filename = f"<labc-cached-derivative-{k}-{hashlib.sha1(code.encode()).hexdigest()[:12]}>"
        linecache.cache[filename] = (len(code), None, code.splitlines(True), filename)  # tracebacks show it
        exec(compile(code, filename, "exec"), namespace, local)  # noqa: S102 - code lambdify printed, kept by us
        out.append(local["_lambdifygenerated"])
    return tuple(out)


def entry_for(functions: tuple[Any, ...], symbolic: tuple[Any, ...]) -> dict[str, Any] | None:
    """What to keep of a reference just made: its printed code and its programs (None: not cacheable)."""
    import inspect

    from labc.compiled.programs import NotCompilable, Program, emit_sympy  # numpy only, no Numba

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
