"""Both players acting on the same thing in the same step, against overcooked-ai 1.1.0 in both dynamics:
scripted scenarios, so the rare interleavings that random differential play seldom makes are checked on every
CI run. overcooked-ai resolves player 0's INTERACT first and player 1's sees its result."""

import jax
import numpy as np
import pytest

import oracle
from gamma_coop.overcooked import INTERACT, STAY, Overcooked

N, S, E, W = (0, -1), (0, 1), (1, 0), (-1, 0)
ACTION = {N: 0, S: 1, E: 2, W: 3}


def _held(name, pos):
    return None if name is None else {"name": name, "position": list(pos)}


def _soup(pos, onions, tick=-1, tomatoes=0):
    return {"name": "soup", "position": list(pos), "cooking_tick": tick,
            "_ingredients": [{"name": "onion", "position": list(pos)}] * onions
            + [{"name": "tomato", "position": list(pos)}] * tomatoes}


# layout, players ((position, facing, held)), objects on the grid, joint actions
SCENARIOS = {
    # two dish dispensers, one cooking pot: only the first pickup is a useful one (the second player already
    # sees the first player's dish)
    "both pick up dishes": ("asymmetric_advantages", [((3, 3), S, None), ((5, 3), S, None)],
                            [_soup((4, 2), 3, 5)], [(INTERACT, INTERACT)]),
    "both pick up dishes, two cooking pots": ("asymmetric_advantages", [((3, 3), S, None), ((5, 3), S, None)],
                                              [_soup((4, 2), 3, 5), _soup((4, 3), 3, 5)], [(INTERACT, INTERACT)]),
    # one counter between the two players: a drop and a pickup in one step, in both seat orders
    "player 0 drops where player 1 picks up": ("counter_circuit_o_1order", [((3, 1), S, "onion"), ((3, 3), N, None)],
                                               [], [(INTERACT, INTERACT), (INTERACT, INTERACT)]),
    "player 1 drops where player 0 picks up": ("counter_circuit_o_1order", [((3, 3), N, None), ((3, 1), S, "onion")],
                                               [], [(INTERACT, INTERACT), (INTERACT, INTERACT)]),
    "both pick up one object": ("counter_circuit_o_1order", [((3, 1), S, None), ((3, 3), N, None)],
                                [{"name": "dish", "position": [3, 2]}], [(INTERACT, INTERACT)]),
    # one pot between the two players
    "both put onions into one pot": ("asymmetric_advantages", [((3, 3), E, "onion"), ((5, 3), W, "onion")],
                                     [_soup((4, 3), 1)], [(INTERACT, INTERACT), (INTERACT, INTERACT)]),
    "both put onions into an empty pot": ("asymmetric_advantages", [((3, 3), E, "onion"), ((5, 3), W, "onion")],
                                          [], [(INTERACT, INTERACT)]),
    "the third onion and a dish at once": ("asymmetric_advantages", [((3, 3), E, "onion"), ((5, 3), W, "dish")],
                                           [_soup((4, 3), 2)], [(INTERACT, INTERACT)] * 3),
    "both reach for a finished soup": ("asymmetric_advantages", [((3, 3), E, "dish"), ((5, 3), W, "dish")],
                                       [_soup((4, 3), 3, 20)], [(INTERACT, INTERACT), (INTERACT, INTERACT)]),
    "an empty hand starts the pot while an onion goes in": ("asymmetric_advantages",
                                                            [((3, 3), E, None), ((5, 3), W, "onion")],
                                                            [_soup((4, 3), 1)], [(INTERACT, INTERACT)] * 2),
    # (in the old dynamics any 3 ingredients start cooking by themselves, tomatoes too)
    "a tomato as the third ingredient": ("asymmetric_advantages", [((3, 3), E, "tomato"), ((5, 3), W, None)],
                                         [_soup((4, 3), 2)], [(INTERACT, STAY)] + [(STAY, STAY)] * 2),
    "two tomatoes and an onion": ("asymmetric_advantages", [((3, 3), E, "onion"), ((5, 3), W, "tomato")],
                                  [_soup((4, 3), 0, tomatoes=1)], [(INTERACT, INTERACT)] + [(STAY, STAY)] * 2),
    "a swap of places is blocked": ("asymmetric_advantages", [((3, 3), E, None), ((5, 3), W, None)], [],
                                    [(ACTION[E], ACTION[W]), (STAY, ACTION[W])]),
}


@pytest.mark.parametrize("dynamics", ["new", "old"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_simultaneous_interactions_match_overcooked_ai(scenario, dynamics):
    layout, players, objects, actions = SCENARIOS[scenario]
    env = Overcooked(layout, dynamics=dynamics)
    start = env.from_oai_dict({"players": [{"position": list(p), "orientation": list(o), "held_object": _held(h, p)}
                                           for p, o, h in players],
                               "objects": objects, "timestep": 0,
                               "all_orders": [{"ingredients": ["onion"] * 3}], "bonus_orders": []})
    mdp = oracle.oracle_mdp(env)
    theirs = oracle.to_oracle_state(env, start)
    ours = start
    for t, joint in enumerate(actions):
        where = f"{scenario} ({dynamics}), step {t}"
        ours, reward, info = env.step(None, ours, np.asarray(joint, np.int32))
        theirs, oinfo = mdp.get_state_transition(theirs, [oracle.oai_mdp.Action.INDEX_TO_ACTION[a] for a in joint])
        assert oracle.canonical(env.to_oai_dict(jax.tree.map(np.asarray, ours))) == oracle.canonical(
            theirs.to_dict()), where
        assert float(reward) == sum(oinfo["sparse_reward_by_agent"]), where
        np.testing.assert_array_equal(np.asarray(info["shaped_reward"]), oinfo["shaped_reward_by_agent"], where)
        for name, flags in oinfo["event_infos"].items():
            if name in info["events"] and name != "tomato_pickup":  # ours also counts counter tomato pickups
                np.testing.assert_array_equal(np.asarray(info["events"][name]), flags, f"{name}, {where}")
