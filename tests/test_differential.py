"""Differential tests: our env against overcooked-ai 1.1.0, step by step, on every layout it ships."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import oracle  # overcooked-ai is a test dependency: a missing oracle fails, it does not skip
from gamma_coop.overcooked import Overcooked, layout_names
from gamma_coop.overcooked.layouts import PAPER_LAYOUTS, load_layout

TWO_PLAYER = [n for n in layout_names() if load_layout(n).num_players == 2]
STEPS = 4_000         # on the paper's layouts, both dynamics (rare interleavings: test_simultaneous.py)
OTHER_STEPS = 800     # the other shipped layouts (new dynamics): same rules; rare cases in test_simultaneous.py
SPARSE_LAYOUTS = {"corridor": 3_000, "small_corridor": 3_000}  # long walks: no shaped event in 1,200 random steps
EPISODE = 400
# Interact-heavy random actions make pickups, drops, pots and collisions frequent.
ACTION_P = np.array([0.14, 0.14, 0.14, 0.14, 0.08, 0.36])
SHARED_EVENTS = ("onion_pickup", "dish_pickup", "soup_pickup", "onion_drop", "tomato_drop", "dish_drop",
                 "soup_drop", "potting_onion", "potting_tomato", "soup_delivery")


def _our_rollouts(env, seed, episodes):
    """Start states (even episodes standard, odd ones random) and per-step results of our env, in one jitted call
    (one compilation per layout; eager resets would compile dozens of small ops)."""
    random_env = Overcooked(env.layout, env.dynamics, env.horizon, random_start_pos=True, random_object_prob=0.5)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    rng = np.random.default_rng(seed)
    actions = rng.choice(6, size=(episodes, EPISODE, 2), p=ACTION_P).astype(np.int32)

    def episode(key, standard, acts):
        start = jax.tree.map(lambda a, b: jnp.where(standard, a, b), env.reset(key), random_env.reset(key))

        def body(state, a):
            lossless, featurized = env.lossless_obs(state), env.featurized_obs(state)
            state, reward, info = env.step(None, state, a)
            return state, (state, reward, info, lossless, featurized)
        return start, jax.lax.scan(body, start, acts)[1]

    standard = np.arange(episodes) % 2 == 0
    run = jax.jit(jax.vmap(episode))  # compiled as the whole suite is (conftest): the env's integer rules are exact
    starts, results = jax.tree.map(np.asarray, run(keys, standard, actions))
    return ([jax.tree.map(lambda a: a[e], starts) for e in range(episodes)], actions,
            [jax.tree.map(lambda a: a[e], results) for e in range(episodes)])


def _assert_equal(ours, theirs, where):
    if not np.array_equal(ours, theirs):  # the fast check first: assert_array_equal costs ~0.1 ms a call
        np.testing.assert_array_equal(ours, theirs, err_msg=where)


def _check_layout(name, dynamics, steps=STEPS, seed=0):
    env = Overcooked(name, dynamics=dynamics, horizon=EPISODE)
    mdp = oracle.oracle_mdp(env)
    planner = oracle.oracle_planner(mdp)
    episodes = -(-steps // EPISODE)
    starts, actions, results = _our_rollouts(env, seed, episodes)
    counts = {k: 0 for k in SHARED_EVENTS + ("sparse", "shaped")}
    for e in range(episodes):
        state = oracle.to_oracle_state(env, starts[e])
        next_states, rewards, infos, lossless, featurized = results[e]
        for t in range(EPISODE):
            where = f"{name}/{dynamics} episode {e} step {t}"
            expected = np.asarray(mdp.lossless_state_encoding(state, horizon=EPISODE))
            _assert_equal(lossless[t], expected, f"lossless obs, {where}")
            _assert_equal(featurized[t], np.asarray(mdp.featurize_state(state, planner)), f"featurized obs, {where}")
            joint = [oracle.oai_mdp.Action.INDEX_TO_ACTION[a] for a in actions[e, t]]
            state, oinfo = mdp.get_state_transition(state, joint)
            ours = jax.tree.map(lambda a: a[t], next_states)
            assert oracle.canonical(env.to_oai_dict(ours)) == oracle.canonical(state.to_dict()), where
            assert rewards[t] == sum(oinfo["sparse_reward_by_agent"]), where
            _assert_equal(infos["shaped_reward"][t], oinfo["shaped_reward_by_agent"], where)
            for k in SHARED_EVENTS:
                _assert_equal(infos["events"][k][t], oinfo["event_infos"][k], f"{k}, {where}")
                counts[k] += int(infos["events"][k][t].sum())
            tomato_from_counter = infos["events"]["tomato_pickup"][t] & infos["events"]["counter_pickup"][t]
            _assert_equal(tomato_from_counter, oinfo["event_infos"]["tomato_pickup"], where)
            counts["sparse"] += rewards[t] > 0
            counts["shaped"] += int(np.sum(infos["shaped_reward"][t] > 0))
    return counts


@pytest.mark.slow
@pytest.mark.parametrize("name", TWO_PLAYER)
def test_new_dynamics_against_overcooked_ai(name):
    counts = _check_layout(name, "new", STEPS if name in PAPER_LAYOUTS else SPARSE_LAYOUTS.get(name, OTHER_STEPS))
    assert counts["shaped"] > 0 or name in ("you_shall_not_pass",), counts


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in PAPER_LAYOUTS])
def test_old_dynamics_against_overcooked_ai(name):
    counts = _check_layout(name, "old")
    assert counts["potting_onion"] > 0 and counts["dish_pickup"] > 0, counts


@pytest.mark.parametrize("name,dynamics", [("cramped_room", "new"), ("cramped_room", "old"),
                                           ("counter_circuit", "new"), ("bonus_order_test", "new")])
def test_short_differential(name, dynamics):
    _check_layout(name, dynamics, steps=800, seed=1)
