"""The game's vocabulary and its state: actions, objects, events, observation sizes, and the `State` pytree
(fixed-shape arrays, so every function of it jits and vmaps). The rules live in `env`; conversions to
overcooked_ai's dicts in `oai_format`."""

from __future__ import annotations

import jax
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
LOSSLESS_CHANNELS = 26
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
