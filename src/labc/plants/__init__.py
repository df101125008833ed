"""Plants: the :class:`Plant` contract, the registry, the second-order chained form and machines that reduce to it."""

from labc.plants.base import CHAINED_INPUT_NAMES, CHAINED_STATE_NAMES, PLANTS, Plant, register_plant
from labc.plants.chained_form import (
    STATE_NAMES,
    STATE_SIZE,
    ChainedForm,
    chained_form_rhs,
    zero_order_hold_step,
)
from labc.plants.hovercraft import Hovercraft
from labc.plants.planar import PLANAR_STATE_NAMES, PlanarMachine
from labc.plants.ppr import PPRManipulator

__all__ = [
    "CHAINED_INPUT_NAMES",
    "CHAINED_STATE_NAMES",
    "PLANTS",
    "STATE_NAMES",
    "STATE_SIZE",
    "ChainedForm",
    "Hovercraft",
    "PLANAR_STATE_NAMES",
    "PPRManipulator",
    "PlanarMachine",
    "Plant",
    "chained_form_rhs",
    "register_plant",
    "zero_order_hold_step",
]
