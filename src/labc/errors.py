"""Exceptions with one-line messages meant for people (the CLI prints them as they are).

Every error labc raises on purpose is a :class:`LabcError`; each is also the built-in
exception Python code expects for its kind (``ValueError`` for a bad value,
``TypeError`` for a wrong type, ``OSError`` for a file that cannot be written).
"""

from __future__ import annotations


class LabcError(Exception):
    """Base class of every error labc raises on purpose."""


class ScenarioError(LabcError, ValueError):
    """A scenario file, option or argument is wrong: the message names the field and the fix."""


class LabcTypeError(LabcError, TypeError):
    """An argument of the wrong type: the message names it and what it should be."""


class SimulationError(LabcError, RuntimeError):
    """The integrator failed for a reason other than a detected singularity."""


class OutputError(LabcError, OSError):
    """Results cannot be written (disk full, no permission, a folder in use): the message says where and why."""
