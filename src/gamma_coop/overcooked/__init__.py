"""Overcooked in JAX, step for step overcooked_ai 1.1.0 (old and new dynamics)."""

from gamma_coop.overcooked.env import (ACTION_NAMES, EVENTS, INTERACT, NUM_ACTIONS, STAY, Overcooked,
                                       State)
from gamma_coop.overcooked.layouts import Layout, LayoutError, layout_names, load_layout, parse_layout

__all__ = ["ACTION_NAMES", "EVENTS", "INTERACT", "NUM_ACTIONS", "STAY", "Layout", "LayoutError", "Overcooked",
           "State", "layout_names", "load_layout", "parse_layout"]
