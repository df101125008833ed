"""Metadata of results: labc version, git revision, versions of the numerical stack, time."""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np


@lru_cache(maxsize=1)
def package_version() -> str:
    """Installed version of labc (read once: the package metadata does not change while it runs)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("labc")
    except PackageNotFoundError:
        return "unknown"


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@lru_cache(maxsize=1)
def git_revision() -> str | None:
    """Git commit labc runs from: its source tree (editable install), or else the working
    folder when that is a checkout of labc (``pip install .`` from a clone). None otherwise."""
    for folder in (Path(__file__).resolve().parent, Path.cwd()):
        top = _git(["rev-parse", "--show-toplevel"], folder)
        if top is None:
            continue
        pyproject = Path(top) / "pyproject.toml"
        try:
            is_labc = 'name = "labc"' in pyproject.read_text(encoding="utf-8")
        except OSError:
            is_labc = False
        rev = _git(["rev-parse", "HEAD"], folder) if is_labc else None
        if rev is not None and len(rev) == 40:
            dirty = _git(["status", "--porcelain", "--untracked-files=no"], folder)
            return rev + ("-dirty" if dirty else "")
    return None


def run_metadata(simulator: dict[str, Any], **more: Any) -> dict[str, Any]:
    """Metadata for a result: versions, revision, time of the run, simulator settings, and ``more``."""
    import scipy

    return {
        "labc_version": package_version(),
        "git_revision": git_revision(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "simulator": simulator,
        **more,
    }
