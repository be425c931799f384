"""The game's rules, one situation at a time, written as overcooked_ai state dicts."""

import jax
import numpy as np
import pytest

from gamma_coop.overcooked import Overcooked
from gamma_coop.overcooked.state import DISH, EAST, INTERACT, NORTH, NOTHING, ONION, SOUP, SOUTH, STAY, TOMATO, WEST

# cramped_room:      x: 01234
#                  y=0  XXPXX
#                  y=1  O  2O
#                  y=2  X1  X
#                  y=3  XDXSX
N_, S_, E_, W_ = (0, -1), (0, 1), (1, 0), (-1, 0)


def player(pos, orientation=N_, held=None):
    return {"position": pos, "orientation": orientation, "held_object": held}


def obj(name, pos):
    return {"name": name, "position": pos}


def soup(pos, onions=0, tomatoes=0, tick=-1):
    return {"name": "soup", "position": pos, "cooking_tick": tick,
            "_ingredients": [obj("onion", pos)] * onions + [obj("tomato", pos)] * tomatoes}


def make(layout="cramped_room", dynamics="old", players=None, objects=(), horizon=400):
    env = Overcooked(layout, dynamics=dynamics, horizon=horizon)
    state = env.from_oai_dict({"players": players, "objects": list(objects)})
    return env, state


def step(env, state, a0, a1=STAY):
    return env.step(None, state, np.array([a0, a1]))


def held(state, i):
    return int(state.held[i])


def cell(env, x, y):
    return x * env.height + y


# ------------------------------------------------------------------------------------------- counters
def test_counter_put_down_and_pick_up():
    env, s = make(players=[player((1, 2), W_, obj("onion", (1, 2))), player((3, 1))])
    s, r, info = step(env, s, INTERACT)
    assert held(s, 0) == NOTHING and int(s.obj[cell(env, 0, 2)]) == ONION
    assert info["events"]["onion_drop"].tolist() == [1, 0] and info["events"]["counter_drop"].tolist() == [1, 0]
    s, r, info = step(env, s, INTERACT)
    assert held(s, 0) == ONION and int(s.obj[cell(env, 0, 2)]) == NOTHING
    assert info["events"]["onion_pickup"].tolist() == [1, 0] and info["events"]["counter_pickup"].tolist() == [1, 0]


def test_counter_full_hand_on_occupied_counter_does_nothing():
    env, s = make(players=[player((1, 2), W_, obj("dish", (1, 2))), player((3, 1))], objects=[obj("onion", (0, 2))])
    s2, _, info = step(env, s, INTERACT)
    assert held(s2, 0) == DISH and int(s2.obj[cell(env, 0, 2)]) == ONION
    assert sum(int(v.sum()) for v in info["events"].values()) == 0


def test_empty_hand_on_empty_counter_does_nothing():
    env, s = make(players=[player((1, 2), W_), player((3, 1))])
    s2, _, _ = step(env, s, INTERACT)
    assert held(s2, 0) == NOTHING and int(s2.obj.sum()) == 0


def test_soup_can_be_put_on_a_counter_and_stays_done():
    env, s = make(players=[player((1, 2), W_, soup((1, 2), 3, 0, 20)), player((3, 1))])
    s, _, info = step(env, s, INTERACT)
    c = cell(env, 0, 2)
    assert int(s.obj[c]) == SOUP and s.soup[c].tolist() == [3, 0] and int(s.tick[c]) == 20
    assert info["events"]["soup_drop"].tolist() == [1, 0]
    obs = np.asarray(env.lossless_obs(s))
    assert obs[0, 0, 2, 18] == 3 and obs[0, 0, 2, 21] == 1


# ----------------------------------------------------------------------------------------- dispensers
def test_a_soup_dict_past_its_cook_time_reads_as_finished():
    """overcooked-ai accepts a cooking tick past the cook time (play never makes one); we read it as ready, so
    the observation's cook-time-remaining is 0 (not 253 wrapped in uint8) and the soup is picked up as served."""
    env, s = make(players=[player((2, 1), N_, obj("dish", (2, 1))), player((3, 1))],
                  objects=[soup((2, 0), 3, 0, 23)])
    pot = cell(env, 2, 0)
    assert int(s.tick[pot]) == 20
    obs = np.asarray(env.lossless_obs(s))
    assert obs[0, 2, 0, 21] == 1 and obs[0, 2, 0, 20] == 0   # ready, 0 ticks left
    s, _, _ = step(env, s, INTERACT)
    assert held(s, 0) == SOUP and s.held_soup[0].tolist() == [3, 0]


@pytest.mark.parametrize("pos,orientation,expected", [((1, 1), W_, ONION), ((3, 1), E_, ONION),
                                                      ((1, 2), S_, DISH)])
def test_dispensers_give_one_to_an_empty_hand(pos, orientation, expected):
    other = (2, 2) if pos != (2, 2) else (3, 2)
    env, s = make(players=[player(pos, orientation), player(other)])
    s, _, info = step(env, s, INTERACT)
    assert held(s, 0) == expected
    assert info["events"]["dispenser_pickup"].tolist() == [1, 0]
    s2, _, _ = step(env, s, INTERACT)  # a full hand takes nothing more
    assert held(s2, 0) == expected


def test_tomato_dispenser():
    # bonus_order_test: XXPXX / O  2T / X1  X / XDXSX
    env, s = make("bonus_order_test", "new", players=[player((3, 1), E_), player((1, 2))])
    s, _, info = step(env, s, INTERACT)
    assert held(s, 0) == TOMATO and info["events"]["tomato_pickup"].tolist() == [1, 0]


# ---------------------------------------------------------------------------------------------- pots
def test_adding_ingredients_and_full_pot():
    env, s = make(players=[player((2, 1), N_, obj("onion", (2, 1))), player((3, 1))],
                  objects=[soup((2, 0), 2)])
    s, _, info = step(env, s, INTERACT)
    pot = cell(env, 2, 0)
    assert held(s, 0) == NOTHING and s.soup[pot].tolist() == [3, 0]
    assert info["shaped_reward"].tolist() == [3, 0] and info["events"]["potting_onion"].tolist() == [1, 0]
    # old dynamics: the third onion starts the pot, which ticks to 1 in the same step
    assert int(s.tick[pot]) == 1
    s = s.replace(held=s.held.at[0].set(ONION))
    s2, _, info = step(env, s, INTERACT)
    assert held(s2, 0) == ONION and info["shaped_reward"].tolist() == [0, 0]  # a cooking pot is full


def test_both_players_pot_in_order_player0_first():
    # asymmetric_advantages: the pot at (4,2) is reachable from (3,2) facing east and (5,2) facing west
    env, s = make("asymmetric_advantages", players=[player((3, 2), E_, obj("onion", (3, 2))),
                                                    player((5, 2), W_, obj("onion", (5, 2)))],
                  objects=[soup((4, 2), 2)])
    s, _, info = step(env, s, INTERACT, INTERACT)
    assert s.soup[cell(env, 4, 2)].tolist() == [3, 0] and held(s, 0) == NOTHING and held(s, 1) == ONION
    assert info["shaped_reward"].tolist() == [3, 0]


def test_new_dynamics_interact_starts_cooking_old_does_not():
    players = [player((2, 1), N_), player((3, 1))]
    pot = (2, 0)
    env, s = make(dynamics="new", players=players, objects=[soup(pot, 1)])
    s2, _, info = step(env, s, INTERACT)
    assert int(s2.tick[cell(env, *pot)]) == 1 and info["events"]["cooking_start"].tolist() == [1, 0]
    env, s = make(dynamics="old", players=players, objects=[soup(pot, 2)])
    s2, _, _ = step(env, s, INTERACT)
    assert int(s2.tick[cell(env, *pot)]) == -1


def test_new_dynamics_never_start_by_themselves():
    env, s = make(dynamics="new", players=[player((2, 1)), player((3, 1))], objects=[soup((2, 0), 3)])
    for _ in range(3):
        s, _, _ = step(env, s, STAY)
    assert int(s.tick[cell(env, 2, 0)]) == -1


def test_cooking_and_readiness():
    env, s = make(players=[player((2, 1), N_, obj("dish", (2, 1))), player((3, 1))],
                  objects=[soup((2, 0), 3, 0, 1)])
    pot = cell(env, 2, 0)
    for t in range(2, 20):  # not ready yet: a dish interact does nothing
        s, _, info = step(env, s, INTERACT)
        assert int(s.tick[pot]) == t and held(s, 0) == DISH and info["shaped_reward"].tolist() == [0, 0]
    s, _, _ = step(env, s, STAY)
    assert int(s.tick[pot]) == 20
    s, _, _ = step(env, s, STAY)
    assert int(s.tick[pot]) == 20  # a ready soup stops ticking
    obs = np.asarray(env.lossless_obs(s))
    assert obs[0, 2, 0, 21] == 1 and obs[0, 2, 0, 20] == 0
    s, _, info = step(env, s, INTERACT)
    assert held(s, 0) == SOUP and int(s.obj[pot]) == NOTHING and s.held_soup[0].tolist() == [3, 0]
    assert info["shaped_reward"].tolist() == [5, 0] and info["events"]["soup_pickup"].tolist() == [1, 0]


def test_delivery_rewards():
    env, s = make(players=[player((3, 2), S_, soup((3, 2), 3, 0, 20)), player((1, 1))])
    s, r, info = step(env, s, INTERACT)
    assert float(r) == 20 and held(s, 0) == NOTHING and info["sparse_reward"].tolist() == [20, 0]
    assert info["events"]["soup_delivery"].tolist() == [1, 0]
    # a soup that is no order is worth nothing: a mixed soup on multi_strategy_counter (S at (5,2))
    env, s = make("multi_strategy_counter", players=[player((4, 2), E_, soup((4, 2), 2, 1, 20)), player((1, 1))])
    _, r, _ = step(env, s, INTERACT)
    assert float(r) == 0
    env, s = make("multi_strategy_counter", players=[player((4, 2), E_, soup((4, 2), 0, 3, 20)), player((1, 1))])
    _, r, _ = step(env, s, INTERACT)
    assert float(r) == 20


def test_bonus_order_doubles_value():
    # bonus_order_test: orders 3 onions (10), 3 tomatoes (20, bonus), onion+tomato (15, bonus); S at (3,3)
    env, s = make("bonus_order_test", "new", players=[player((3, 2), S_, soup((3, 2), 0, 3, 15)), player((1, 1))])
    _, r, _ = step(env, s, INTERACT)
    assert float(r) == 40
    env, s = make("bonus_order_test", "new", players=[player((3, 2), S_, soup((3, 2), 3, 0, 20)), player((1, 1))])
    _, r, _ = step(env, s, INTERACT)
    assert float(r) == 10


# ------------------------------------------------------------------------------------- dish shaping
@pytest.mark.parametrize("pot_soup,counter_dish,partner_dish,expected", [
    (None, False, False, 0),                 # no pot needs a dish
    (soup((2, 0), 3, 0, 5), False, False, 3),   # cooking pot
    (soup((2, 0), 1), False, False, 3),        # partially full pot counts
    (soup((2, 0), 3, 0, 5), True, False, 0),    # a dish already lies on a counter
    (soup((2, 0), 3, 0, 5), False, True, 0),    # the partner already holds a dish for the only pot
])
def test_dish_pickup_shaping(pot_soup, counter_dish, partner_dish, expected):
    objects = ([pot_soup] if pot_soup else []) + ([obj("dish", (4, 2))] if counter_dish else [])
    env, s = make(players=[player((1, 2), S_), player((3, 1), N_, obj("dish", (3, 1)) if partner_dish else None)],
                  objects=objects)
    s, _, info = step(env, s, INTERACT)
    assert held(s, 0) == DISH and info["shaped_reward"].tolist() == [expected, 0]


# ---------------------------------------------------------------------------------------- movement
def test_moves_turns_and_walls():
    env, s = make(players=[player((1, 2)), player((3, 1))])
    s, _, _ = step(env, s, EAST)
    assert s.pos[0].tolist() == [2, 2] and int(s.dir[0]) == EAST
    s, _, _ = step(env, s, SOUTH)  # counter below: turn only
    assert s.pos[0].tolist() == [2, 2] and int(s.dir[0]) == SOUTH
    s, _, _ = step(env, s, INTERACT)  # interact never moves or turns
    assert s.pos[0].tolist() == [2, 2] and int(s.dir[0]) == SOUTH


def test_collision_same_target_both_stay_but_turn():
    env, s = make(players=[player((1, 1)), player((3, 1))])
    s, _, _ = step(env, s, EAST, WEST)
    assert s.pos.tolist() == [[1, 1], [3, 1]] and s.dir.tolist() == [EAST, WEST]


def test_collision_swap_both_stay():
    env, s = make(players=[player((1, 1)), player((2, 1))])
    s, _, _ = step(env, s, EAST, WEST)
    assert s.pos.tolist() == [[1, 1], [2, 1]]


def test_following_into_the_cell_being_left_is_allowed():
    env, s = make(players=[player((1, 1)), player((2, 1))])
    s, _, _ = step(env, s, EAST, EAST)
    assert s.pos.tolist() == [[2, 1], [3, 1]]


def test_blocked_mover_does_not_block_by_its_target():
    # player 1 walks into a wall (stays), player 0 moves onto its own free target
    env, s = make(players=[player((1, 1)), player((3, 1))])
    s, _, _ = step(env, s, SOUTH, NORTH)
    assert s.pos.tolist() == [[1, 2], [3, 1]]


# ---------------------------------------------------------------------------------- episode & obs
def test_horizon_done_and_urgency():
    env, s = make(players=[player((1, 1)), player((3, 1))], horizon=45)
    obs = np.asarray(env.lossless_obs(s))
    assert obs[..., 25].max() == 0
    for t in range(45):
        s, _, info = step(env, s, STAY)
        assert bool(info["done"]) == (t == 44)
    assert np.asarray(env.lossless_obs(s))[..., 25].min() == 1


def test_autoreset_returns_a_fresh_start():
    env = Overcooked("cramped_room", horizon=3)
    s = env.reset(jax.random.PRNGKey(0))
    for _ in range(3):
        s, _, info = env.step_autoreset(jax.random.PRNGKey(1), s, np.array([EAST, WEST]))
    assert bool(info["done"]) and int(s.timestep) == 0 and s.pos.tolist() == env.layout.start_positions.tolist()


def test_random_starts_are_valid_and_vary():
    env = Overcooked("coordination_ring", random_start_pos=True, random_object_prob=0.5)
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 200))
    pos = np.asarray(states.pos)
    assert not np.any(np.all(pos[:, 0] == pos[:, 1], -1))
    floor = env.layout.terrain[pos[..., 1], pos[..., 0]] == 0
    assert floor.all() and len({tuple(p.reshape(-1)) for p in pos}) > 20
    assert set(np.unique(np.asarray(states.held))) == {NOTHING, ONION, DISH, SOUP}
    soups = np.asarray(states.obj) == SOUP
    assert soups.any() and np.all(np.asarray(states.soup).sum(-1)[soups] >= 1)


def test_obs_shapes_and_egocentric_order():
    env, s = make("asymmetric_advantages", players=[player((6, 2), E_), player((1, 3), W_)])
    lossless = np.asarray(env.lossless_obs(s))
    assert lossless.shape == (2, 9, 5, 26) and lossless.dtype == np.uint8
    assert lossless[0, 6, 2, 0] == 1 and lossless[0, 1, 3, 1] == 1 and lossless[1, 1, 3, 0] == 1
    assert lossless[0, 6, 2, 2 + EAST] == 1 and lossless[1, 6, 2, 6 + EAST] == 1
    featurized = np.asarray(env.featurized_obs(s))
    assert featurized.shape == (2, 96) and featurized.dtype == np.float32
    assert featurized[0, -2:].tolist() == [6, 2] and featurized[1, -2:].tolist() == [1, 3]


def test_jit_and_vmap():
    env = Overcooked("counter_circuit_o_1order")
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 8))
    actions = np.random.default_rng(0).integers(0, 6, (8, 2))
    states, rewards, info = jax.jit(jax.vmap(env.step))(jax.random.split(jax.random.PRNGKey(1), 8), states, actions)
    assert rewards.shape == (8,) and info["shaped_reward"].shape == (8, 2)
    assert jax.jit(jax.vmap(env.lossless_obs))(states).shape == (8, 2, 8, 5, 26)


def test_equal_games_are_one_static_argument():
    """Jitted code takes the env as a static argument: a second instance of the same game must reuse the
    compiled program; another horizon, dynamics or layout is another game."""
    a, b = Overcooked("cramped_room"), Overcooked("cramped_room")
    assert a == b and hash(a) == hash(b)
    assert a != Overcooked("cramped_room", horizon=100) and a != Overcooked("cramped_room", dynamics="new")
    assert a != Overcooked("asymmetric_advantages") and a != Overcooked("cramped_room", random_start_pos=True)
    traced = []

    def reset(env, key):
        traced.append(env)  # runs only while tracing, i.e. once per compilation
        return env.reset(key)

    reset = jax.jit(reset, static_argnums=0)
    reset(a, jax.random.PRNGKey(0))
    reset(b, jax.random.PRNGKey(1))
    assert len(traced) == 1
    reset(Overcooked("cramped_room", horizon=100), jax.random.PRNGKey(2))
    assert len(traced) == 2
