"""Controllers: the LABC law for tracking and positioning (:mod:`labc.controllers.labc`)."""

from labc.controllers.labc import (
    GAIN_NAMES,
    PAPER_LAW,
    SACRIFICED_RULES,
    Gains,
    LabcOutput,
    LawOptions,
    SacrificedVariable,
    labc_control,
    sacrificed_variable,
    second_input,
)

__all__ = [
    "GAIN_NAMES",
    "PAPER_LAW",
    "SACRIFICED_RULES",
    "Gains",
    "LabcOutput",
    "LawOptions",
    "SacrificedVariable",
    "labc_control",
    "sacrificed_variable",
    "second_input",
]
