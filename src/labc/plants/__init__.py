"""Plants: the second-order chained form (state order in :mod:`labc.plants.chained_form`)."""

from labc.plants.chained_form import STATE_NAMES, STATE_SIZE, chained_form_rhs, zero_order_hold_step

__all__ = ["STATE_NAMES", "STATE_SIZE", "chained_form_rhs", "zero_order_hold_step"]
