"""Property tests: objects appear and disappear only by the rules; players never overlap."""

import jax
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gamma_coop.overcooked import Overcooked
from gamma_coop.overcooked.state import DISH, ONION, SOUP, TOMATO
from gamma_coop.overcooked.layouts import POT

ENVS = {name: Overcooked(name, dynamics=dyn, random_start_pos=True, random_object_prob=0.4)
        for name, dyn in (("cramped_room", "old"), ("coordination_ring", "old"), ("counter_circuit", "new"),
                          ("multi_strategy_counter", "old"))}
STEPS = 60
_rollout = {name: jax.jit(lambda key, actions, env=env: _run(env, key, actions)) for name, env in ENVS.items()}


def _run(env, key, actions):
    start = env.reset(key)

    def body(state, a):
        next_state, reward, info = env.step(None, state, a)
        return next_state, (state, next_state, info)
    return jax.lax.scan(body, start, actions)[1]


def _counts(s):
    """Per state: dishes (plain), onions and tomatoes anywhere (loose or in soups), soups outside pots."""
    held, obj, soup, held_soup = s.held, s.obj, s.soup, s.held_soup
    is_soup = obj == SOUP
    dishes = (held == DISH).sum(-1) + (obj == DISH).sum(-1)
    onions = ((held == ONION).sum(-1) + (obj == ONION).sum(-1) + (soup[..., 0] * is_soup).sum(-1)
              + (held_soup[..., 0] * (held == SOUP)).sum(-1))
    tomatoes = ((held == TOMATO).sum(-1) + (obj == TOMATO).sum(-1) + (soup[..., 1] * is_soup).sum(-1)
                + (held_soup[..., 1] * (held == SOUP)).sum(-1))
    return dishes, onions, tomatoes


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(sorted(ENVS)), seed=st.integers(0, 2**31 - 1),
       interact_share=st.floats(0.1, 0.8))
def test_objects_are_conserved_and_players_never_overlap(name, seed, interact_share):
    env = ENVS[name]
    rng = np.random.default_rng(seed)
    moves = rng.integers(0, 5, (STEPS, 2))
    actions = np.where(rng.random((STEPS, 2)) < interact_share, 5, moves).astype(np.int32)
    before, after, info = jax.tree.map(np.asarray, _rollout[name](jax.random.PRNGKey(seed % 1000), actions))
    ev = info["events"]
    # players: distinct floor cells, at most one step apart
    pos = after.pos
    assert not np.any(np.all(pos[:, 0] == pos[:, 1], -1))
    assert np.all(env.layout.terrain[pos[..., 1], pos[..., 0]] == 0)
    assert np.all(np.abs(pos - before.pos).sum(-1) <= 1)
    d0, o0, t0 = _counts(before)
    d1, o1, t1 = _counts(after)
    delivered = ev["soup_delivery"][..., None] * before.held_soup  # [T, 2, 2] ingredients leaving the game
    from_dispensers = ev["dispenser_pickup"]
    # dishes: only dispensers create them; picking up a soup turns a dish into a soup
    soup_from_pot = ev["soup_pickup"] * (1 - ev["counter_pickup"])
    np.testing.assert_array_equal(d1 - d0, (from_dispensers * ev["dish_pickup"]).sum(-1) - soup_from_pot.sum(-1))
    np.testing.assert_array_equal(o1 - o0, (from_dispensers * ev["onion_pickup"]).sum(-1) - delivered[..., 0].sum(-1))
    np.testing.assert_array_equal(t1 - t0, (from_dispensers * ev["tomato_pickup"]).sum(-1) - delivered[..., 1].sum(-1))
    # a soup outside a pot only ever appears by a pickup from a pot and leaves by delivery
    is_pot = env.layout.terrain.T.reshape(-1) == POT

    def loose(s):
        return (s.held == SOUP).sum(-1) + ((s.obj == SOUP) & ~is_pot).sum(-1)

    np.testing.assert_array_equal(loose(after) - loose(before), soup_from_pot.sum(-1) - ev["soup_delivery"].sum(-1))
