"""Shared fixtures: small scenarios written as TOML files, as users write them."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

# The reference cache (labc.references.cache) of the tests is their own, not the user's;
# subprocesses (the CLI tests) inherit it.
os.environ.setdefault("LABC_CACHE_DIR", tempfile.mkdtemp(prefix="labc-test-cache-"))

SMALL_TRACKING = """
name = "small-tracking"
controller = "tracking"
duration = 4.0
[initial]
xi = [1.1, 0.0, 0.05]
xi_dot = [0.0, 0.0, 0.0]
[gains]
k10 = 1.0
k11 = 2.0
k20 = 4.0
k21 = 4.0
k30 = 9.0
k31 = 6.0
[reference]
xi1 = "0.5*t**2 + 1"
xi3 = "0.1*t**2 + 0.2*sin(t)"
[simulation]
method = "DOP853"
rtol = 1e-10
atol = 1e-12
output_step = 0.05
"""


@pytest.fixture
def small_tracking_file(tmp_path: Path) -> Path:
    """The issue's example scenario with a short horizon."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL_TRACKING, encoding="utf-8")
    return path


@pytest.fixture
def write_toml(tmp_path: Path):
    """Write a TOML text to a file and return its path."""

    def write(text: str, name: str = "scenario.toml") -> Path:
        path = tmp_path / name
        path.write_text(text, encoding="utf-8")
        return path

    return write
