"""The scenarios shipped with the package (light: no numerical libraries are imported here)."""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any


def shipped_scenarios() -> dict[str, Any]:
    """Names of the scenarios shipped with the package, mapped to their resources."""
    folder = resources.files("labc") / "scenarios"
    return {entry.name[:-5]: entry for entry in folder.iterdir() if entry.name.endswith(".toml")}


def shipped_description(name: str) -> str:
    """The ``description`` of a shipped scenario, read from its TOML text without validating it."""
    try:
        return str(tomllib.loads(shipped_scenarios()[name].read_text(encoding="utf-8")).get("description", ""))
    except (KeyError, tomllib.TOMLDecodeError, OSError):
        return ""
