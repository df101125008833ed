"""Exceptions with one-line messages meant for people (the CLI prints them as they are)."""

from __future__ import annotations


class LabcError(Exception):
    """Base class of every error labc raises on purpose."""


class ScenarioError(LabcError, ValueError):
    """A scenario file or option is wrong: the message names the field and the fix."""


class SimulationError(LabcError, RuntimeError):
    """The integrator failed for a reason other than a detected singularity."""
