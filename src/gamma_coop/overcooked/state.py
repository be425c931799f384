"""The game's vocabulary and its state: actions, objects, events, observation sizes, the `State` pytree
(fixed-shape arrays, so every function of it jits and vmaps), and the check of actions given eagerly. The rules
live in `env`; conversions to overcooked_ai's dicts in `oai_format`."""

from __future__ import annotations

import jax
import numpy as np
from flax import struct

# Actions, in overcooked_ai's index order.
NORTH, SOUTH, EAST, WEST, STAY, INTERACT = range(6)
ACTION_NAMES = ("N", "S", "E", "W", "STAY", "INTERACT")
NUM_ACTIONS = 6

# What can lie on a cell or be held.
NOTHING, ONION, TOMATO, DISH, SOUP = range(5)
OBJECT_NAMES = (None, "onion", "tomato", "dish", "soup")

EVENTS = ("onion_pickup", "tomato_pickup", "dish_pickup", "soup_pickup",  # from anywhere
          "dispenser_pickup", "counter_pickup",
          "onion_drop", "tomato_drop", "dish_drop", "soup_drop",          # placements on counters
          "counter_drop", "potting_onion", "potting_tomato", "cooking_start", "soup_delivery")

URGENCY_STEPS = 40
# The lossless grid's channels, in order: overcooked_ai's `lossless_state_encoding` layers, seen by one player
# ("self": its player_{i} layers, which come first; "other": the other player's).
PLAYER_CHANNELS = ("self_loc", "other_loc", *(f"self_orientation_{d}" for d in range(4)),
                   *(f"other_orientation_{d}" for d in range(4)))      # orientation d: an index into N, S, E, W
TERRAIN_CHANNELS = ("pot_loc", "counter_loc", "onion_disp_loc", "tomato_disp_loc", "dish_disp_loc", "serve_loc")
OBJECT_CHANNELS = ("onions_in_pot", "tomatoes_in_pot", "onions_in_soup", "tomatoes_in_soup",
                   "soup_cook_time_remaining", "soup_done", "dishes", "onions", "tomatoes", "urgency")
LOSSLESS_CHANNEL_NAMES = PLAYER_CHANNELS + TERRAIN_CHANNELS + OBJECT_CHANNELS
LOSSLESS_CHANNELS = len(LOSSLESS_CHANNEL_NAMES)  # 26
FEATURIZED_SIZE = 96
ENCODINGS = ("lossless", "featurized")  # the two observations: overcooked_ai's lossless grid and featurize_state


@struct.dataclass
class State:
    pos: jax.Array          # int32[2, 2]  (x, y) of each player
    dir: jax.Array          # int32[2]     orientation, an index into N, S, E, W
    held: jax.Array         # int32[2]     object held by each player
    held_soup: jax.Array    # int32[2, 2]  (onions, tomatoes) of a held soup
    obj: jax.Array          # int32[N]     object lying on each cell (pots hold SOUP)
    soup: jax.Array         # int32[N, 2]  (onions, tomatoes) of the soup on each cell
    tick: jax.Array         # int32[N]     cooking tick of that soup; -1 while idle
    timestep: jax.Array     # int32[]
    all_orders: jax.Array   # bool[4, 4]   recipes (onions, tomatoes) that are orders
    bonus_orders: jax.Array  # bool[4, 4]  recipes worth the order bonus


def traced(x) -> bool:
    """Whether `x` holds values unknown until run time (inside jit or vmap)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(x))


def check_actions(actions) -> None:
    """Refuse what is not a pair of integer actions in 0..5, where the values are known (not a tracer): the
    jitted step would read -1 as an orientation and 6, 7 as no-ops."""
    if traced(actions):
        return
    a = np.asarray(actions)
    if a.shape != (2,) or not np.issubdtype(a.dtype, np.integer) or a.min() < 0 or a.max() >= NUM_ACTIONS:
        raise ValueError(f"actions must be two integers in 0..{NUM_ACTIONS - 1} (one per player), got "
                         f"{a.tolist() if a.size <= 8 else a.shape} of dtype {a.dtype}")
