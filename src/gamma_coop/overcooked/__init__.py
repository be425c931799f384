"""Overcooked in JAX, step for step overcooked_ai 1.1.0 (old and new dynamics)."""

from gamma_coop import prng_lowering as _prng_lowering

_prng_lowering.use_unrolled()  # before any program is built: every layer that builds one imports this or the nets

from gamma_coop.overcooked.state import ACTION_NAMES, ENCODINGS, EVENTS, INTERACT, NUM_ACTIONS, STAY, State
from gamma_coop.overcooked.env import Overcooked, example_obs, observe
from gamma_coop.overcooked.layouts import Layout, LayoutError, layout_names, load_layout, parse_layout

__all__ = ["ACTION_NAMES", "EVENTS", "INTERACT", "NUM_ACTIONS", "STAY", "Layout", "LayoutError", "Overcooked",
           "State", "ENCODINGS", "example_obs", "layout_names", "load_layout", "observe", "parse_layout"]
