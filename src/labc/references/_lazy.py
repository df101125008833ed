"""SymPy, imported on first use: a run whose references come from the cache never loads it.

``sympy`` here stands for the module: the first attribute read imports SymPy (about a
quarter of a second) and hands the attribute over; later reads are plain lookups.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


class _LazyModule:
    """A module imported when one of its attributes is first read."""

    __slots__ = ("_name", "_module")

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str) -> Any:
        module = self._module
        if module is None:
            module = importlib.import_module(self._name)
            object.__setattr__(self, "_module", module)
        return getattr(module, attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"


#: SymPy, loaded on first attribute access.
sympy: Any = _LazyModule("sympy")
