"""The two observations of a state, per player: overcooked_ai's lossless grid (channels named in
`state.LOSSLESS_CHANNEL_NAMES`) and its 96 featurized values. Pure functions of an `Overcooked` (its layout's
tables) and a state; `Overcooked.lossless_obs` / `.featurized_obs` check the state and call them."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gamma_coop.overcooked import layouts as L
from gamma_coop.overcooked.state import (DISH, LOSSLESS_CHANNELS, OBJECT_CHANNELS, ONION, SOUP, TOMATO,
                                         URGENCY_STEPS, State)


def lossless(env, state: State) -> jax.Array:
    """[2, W, H, 26] per-player grids of `env`'s state, equal to overcooked_ai's `lossless_state_encoding`:
    channels LOSSLESS_CHANNEL_NAMES."""
    n = env.num_cells
    dtype = env.obs_dtype
    on_grid = state.obj
    is_soup = on_grid == SOUP
    in_pot = env._is_pot & is_soup
    idle = state.tick < 0
    cooking_or_ready = in_pot & ~idle
    player_at = jnp.arange(n)[None, :] == env.cell(state.pos)[:, None]  # [2, N]
    # Two players, written out: reductions over the player axis would split XLA's fusions.
    at0, at1 = player_at[0], player_at[1]
    holding = lambda kind: (at0 & (state.held[0] == kind)) | (at1 & (state.held[1] == kind))
    soup0, soup1 = at0 & (state.held[0] == SOUP), at1 & (state.held[1] == SOUP)
    # Soups outside pots (on counters, in hands) count as done, with their ingredients in channels 18-19.
    done_soup = (is_soup & ~env._is_pot) | soup0 | soup1
    onions = state.soup[:, 0] * is_soup + soup0 * state.held_soup[0, 0] + soup1 * state.held_soup[1, 0]
    tomatoes = state.soup[:, 1] * is_soup + soup0 * state.held_soup[0, 1] + soup1 * state.held_soup[1, 1]
    cook_left = env.cook_time(state.soup) - state.tick
    pot_idle = in_pot & idle
    shown = cooking_or_ready | done_soup
    objects = {"onions_in_pot": onions * pot_idle, "tomatoes_in_pot": tomatoes * pot_idle,
               "onions_in_soup": onions * shown, "tomatoes_in_soup": tomatoes * shown,
               "soup_cook_time_remaining": cook_left * cooking_or_ready,
               "soup_done": (cooking_or_ready & (cook_left <= 0)) | done_soup,
               "dishes": (on_grid == DISH) | holding(DISH), "onions": (on_grid == ONION) | holding(ONION),
               "tomatoes": (on_grid == TOMATO) | holding(TOMATO),
               "urgency": jnp.broadcast_to(env.horizon - state.timestep < URGENCY_STEPS, (n,))}
    # One stack of [N] uint8 vectors: on XLA:CPU far cheaper than concatenating wider or int32 pieces.
    layers = jnp.stack([objects[name].astype(dtype) for name in OBJECT_CHANNELS], -1)
    shared = jnp.concatenate([env._static_channels, layers], -1)  # [N, 16]: TERRAIN_, OBJECT_CHANNELS
    facing = player_at[:, :, None] & (jnp.arange(4) == state.dir[:, None, None])  # [2, N, 4]
    mine = jnp.concatenate([player_at[:, :, None], facing], -1).astype(dtype)  # [2, N, 5] for each viewer
    theirs = mine[::-1]
    views = jnp.concatenate([mine[..., :1], theirs[..., :1], mine[..., 1:], theirs[..., 1:],  # PLAYER_CHANNELS
                             jnp.broadcast_to(shared, (2, *shared.shape))], -1)
    return views.reshape(2, env.width, env.height, LOSSLESS_CHANNELS)

def featurized(env, state: State) -> jax.Array:
    """[2, 96] float32 per-player features of `env`'s state, equal to overcooked_ai's `featurize_state`
    (NO_COUNTERS_PARAMS)."""
    in_pot = env._is_pot & (state.obj == SOUP)
    idle = state.tick < 0
    cook_time = env.cook_time(state.soup)
    ready = in_pot & ~idle & (state.tick >= cook_time)
    full = in_pot & (~idle | (state.soup.sum(-1) >= L.MAX_INGREDIENTS))
    cook_left = jnp.where(in_pot & ~idle, jnp.maximum(0, cook_time - state.tick), 0)
    pot_info = jnp.concatenate([  # [N, 8]: exists, empty, full, cooking, ready, onions, tomatoes, time left
        jnp.stack([jnp.ones_like(in_pot), ~in_pot, full, in_pot & ~idle & ~ready, ready], -1),
        state.soup * in_pot[:, None], cook_left[:, None]], -1).astype(jnp.float32)
    cells = jnp.arange(env.num_cells)

    def block(p):
        xy = state.pos[p]
        here = cells == env.cell(xy)
        facing = jnp.arange(4) == state.dir[p]
        closest = pick(facing[:, None], pick(here[:, None, None], env._closest)).reshape(6, 2)  # or -1
        found = closest[:, 0] >= 0
        deltas = jnp.where(found[:, None], closest - xy, 0).astype(jnp.float32)  # [6, 2]
        h = state.held[p]
        not_holding = lambda kind: (h != kind).astype(jnp.float32)
        soup_counts = state.held_soup[p].astype(jnp.float32) * (h == SOUP)

        def pot(j):
            at = cells == env.cell(closest[4 + j])
            info = pick(at[:, None], pot_info)
            return jnp.where(found[4 + j], jnp.concatenate([info, deltas[4 + j]]), 0.0)

        zero2 = jnp.zeros(2, jnp.float32)
        return jnp.concatenate([
            jax.nn.one_hot(state.dir[p], 4),
            jnp.stack([h == ONION, h == SOUP, h == DISH, h == TOMATO]).astype(jnp.float32),
            deltas[0] * not_holding(ONION), deltas[1] * not_holding(TOMATO), deltas[2] * not_holding(DISH),
            zero2, soup_counts,  # soups lie only on counters, which the planner never targets
            deltas[3], zero2,    # serving cell; the closest empty counter is never found either
            pot(0), pot(1), pick(here[:, None], env._walls)])

    blocks = [block(0), block(1)]
    rel = (state.pos[1] - state.pos[0]).astype(jnp.float32)
    own_pos = state.pos.astype(jnp.float32)
    return jnp.stack([jnp.concatenate([blocks[0], blocks[1], rel, own_pos[0]]),
                      jnp.concatenate([blocks[1], blocks[0], -rel, own_pos[1]])])


def pick(mask: jax.Array, values: jax.Array) -> jax.Array:
    """values[i] for the one True entry of mask, as a masked sum: cheaper than a gather once vmapped."""
    return jnp.sum(jnp.where(mask, values, jnp.zeros_like(values)), 0)
