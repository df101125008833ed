"""Every Python block of docs/interop.md, executed in order in one namespace (as the extending.md test does)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("control")


def test_interop_examples_run(tmp_path, monkeypatch):
    text = (Path(__file__).resolve().parents[1] / "docs" / "interop.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 6
    monkeypatch.chdir(tmp_path)  # the examples write run.nc, run.mat, errors.png
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "docs/interop.md", "exec"), namespace)  # noqa: S102 - our own documentation
    assert (tmp_path / "run.nc").is_file() and (tmp_path / "run.mat").is_file() and (tmp_path / "errors.png").is_file()
    assert namespace["lagged"].success and namespace["again"].status == "completed"
