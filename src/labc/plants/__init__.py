"""Plants: the :class:`Plant` contract, the registry, and the second-order chained form."""

from labc.plants.base import CHAINED_INPUT_NAMES, CHAINED_STATE_NAMES, PLANTS, Plant, register_plant
from labc.plants.chained_form import (
    STATE_NAMES,
    STATE_SIZE,
    ChainedForm,
    chained_form_rhs,
    zero_order_hold_step,
)

__all__ = [
    "CHAINED_INPUT_NAMES",
    "CHAINED_STATE_NAMES",
    "PLANTS",
    "STATE_NAMES",
    "STATE_SIZE",
    "ChainedForm",
    "Plant",
    "chained_form_rhs",
    "register_plant",
    "zero_order_hold_step",
]
