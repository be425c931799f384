"""The game loop: fixed ticks on absolute deadlines, the latest key per tick, STAY by default, an agent that never
holds up a tick; agents loaded from a population directory."""

import asyncio
import concurrent.futures
import threading
import time

import jax
import numpy as np
import pytest

from gamma_coop.overcooked.layouts import POT
from gamma_coop.overcooked.state import EAST, INTERACT, NORTH, SOUP, STAY, WEST
from gamma_coop.study.agents import AgentSourceError, check_source, load_agent
from gamma_coop.study.bench import untrained_population
from gamma_coop.study.game import AgentSeat, CompiledAgent, Game, engine_for
from study_support import SMALL_NET


@pytest.fixture(scope="module")
def engine():
    engine = engine_for("cramped_room", None, 400)
    engine.warm_up()
    return engine


def _humans(engine, horizon_ticks=None, tick_s=0.01):
    steps = []
    game = Game("g", engine, [None, None], engine.env.initial_state(), tick_s,
                on_step=lambda g, actions, reward: steps.append(actions))
    if horizon_ticks is not None:
        game.horizon = horizon_ticks
    return game, steps


def test_latest_key_per_tick_and_stay_by_default(engine):
    game, steps = _humans(engine)
    game.press(0, NORTH)
    game.press(0, EAST)       # the later key replaces the earlier one: no queue
    game.press(1, INTERACT)
    game.tick()
    game.tick()               # nobody pressed anything since the last tick
    game.press(1, WEST)
    game.tick()
    assert steps == [(EAST, INTERACT), (STAY, STAY), (STAY, WEST)]
    assert game.t == 3
    with pytest.raises(ValueError):
        game.press(0, 6)


def test_the_state_follows_the_env(engine):
    game, _ = _humans(engine)
    state = engine.env.initial_state()
    for a in [(EAST, WEST), (NORTH, INTERACT), (INTERACT, STAY)]:
        game.press(0, a[0])
        game.press(1, a[1])
        game.tick()
        state, _, _ = engine.env.step(None, state, np.array(a))
    for ours, env_state in zip(jax.tree.leaves(game.state), jax.tree.leaves(state)):
        np.testing.assert_array_equal(ours, env_state)
    encoded = engine.encode(game.view)
    assert encoded["t"] == 3 and len(encoded["players"]) == 2


def _drawn(engine, state) -> dict:
    """What the client is to draw, read from the state itself (the oracle of the packed view)."""
    s, height = jax.device_get(state), engine.env.height
    players = [[*map(int, s.pos[p]), int(s.dir[p]), int(s.held[p]), *map(int, s.held_soup[p])] for p in range(2)]
    terrain = engine.env.layout.terrain.T.reshape(-1)
    objects = [[int(c // height), int(c % height), int(s.obj[c]), *map(int, s.soup[c]), int(s.tick[c]),
                int(engine.env.layout.recipe_time[tuple(s.soup[c])]) if s.obj[c] == SOUP else 0,
                int(terrain[c] == POT)] for c in np.nonzero(s.obj)[0]]
    return {"t": int(s.timestep), "players": players, "objects": objects}


def test_the_view_sent_to_the_client_is_the_state(engine):
    game, _ = _humans(engine)
    rng = np.random.default_rng(0)
    seen_soup = False
    for _ in range(300):  # random play: onions and dishes carried, soups in pots, cooking, delivered
        game.press(0, int(rng.integers(6)))
        game.press(1, int(rng.integers(6)))
        game.tick()
        assert engine.encode(game.view) == _drawn(engine, game.state)
        seen_soup |= any(o[2] == SOUP for o in _drawn(engine, game.state)["objects"])
    assert seen_soup


class _SlowAgent:
    """Stands in for a CompiledAgent whose inference takes longer than a tick until released."""
    hears = False

    def __init__(self):
        self.release = threading.Event()
        self.calls = 0

    def start(self, identity, key):
        return None, None

    def act(self, params, partner_state, state, seat, key):
        self.calls += 1
        self.release.wait(5)
        return INTERACT, partner_state, key


def test_a_late_agent_stays_and_never_blocks_the_tick(engine):
    agent = _SlowAgent()
    with concurrent.futures.ThreadPoolExecutor(1) as executor:
        seat = AgentSeat(agent, 0, 1, jax.random.PRNGKey(0), executor)
        steps = []
        game = Game("g", engine, [None, seat], engine.env.initial_state(), 0.01,
                    on_step=lambda g, actions, reward: steps.append(actions))
        started = time.monotonic()
        for _ in range(3):
            game.tick()
        assert time.monotonic() - started < 4.0      # the agent's 5 s wait (one would be 15 s) held up nothing
        assert steps == [(STAY, STAY)] * 3 and game.agent_late_steps == 3
        agent.release.set()
        deadline = time.monotonic() + 5
        while seat._pending is not None and not seat._pending.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert agent.calls == 1                      # no second computation was queued while one was running
        game.tick()                                  # the action computed meanwhile is played now
        assert steps[-1] == (STAY, INTERACT) and game.agent_late_steps == 3
        assert seat._pending is not None             # and the next one starts (it may already have run)


def test_ticks_keep_to_absolute_deadlines(engine):
    """Work inside a tick (here 15 ms each) must not push the schedule back: after 30 ticks of 50 ms the game
    has run 29 intervals, not 29 intervals plus 30 x 15 ms."""
    game, _ = _humans(engine, horizon_ticks=30, tick_s=0.05)

    asyncio.run(game.run(after_tick=lambda _: time.sleep(0.015)))   # blocks the loop, as slow work would
    assert game.t == 30 and len(game.schedule) == 30
    # The recorded schedule, not wall-clock jitter: every deadline is the last one + 50 ms (sleeping a tick after
    # the work would make it 65 ms), except where a stalled machine made the loop restart the schedule.
    deadlines = np.array([d for d, _ in game.schedule])
    kept = ~np.array([restarted for _, restarted in game.schedule])[1:]
    np.testing.assert_allclose(np.diff(deadlines)[kept], 0.05, atol=1e-9)
    assert kept.sum() >= 5  # restarts are rare even on a loaded machine; a broken schedule (65 ms) always differs
    assert all(later >= deadline for (deadline, _), later in zip(game.schedule, game.tick_times))


def test_games_started_together_tick_at_their_own_phases(engine):
    """Games with phases 0, 1/3 and 2/3 of the tick, started at the same moment, tick at those offsets of the loop
    clock's period (the recorded schedule, whatever the machine's jitter), not all at once."""
    tick_s = 0.03
    games = [Game(f"g{i}", engine, [None, None], engine.env.initial_state(), tick_s, phase_s=i * tick_s / 3)
             for i in range(3)]
    for game in games:
        game.horizon = 10

    async def together():
        await asyncio.gather(*[game.run() for game in games])
    asyncio.run(together())
    for i, game in enumerate(games):
        deadlines = np.array([d for d, _ in game.schedule])
        offsets = (deadlines - i * tick_s / 3) % tick_s
        np.testing.assert_allclose(np.minimum(offsets, tick_s - offsets), 0, atol=1e-9, err_msg=game.id)


def test_population_agent_plays_either_seat(tmp_path, engine):
    path = untrained_population(tmp_path / "runs", "cramped_room", SMALL_NET)
    roots = [(tmp_path / "runs").resolve()]
    load = lambda spec: load_agent(check_source(spec, tmp_path, roots), spec)  # as the study's pool does
    agent = load(f"population:runs/{path.name}:init")
    assert agent.identities == ("init",) and agent.layout == "cramped_room"
    compiled = CompiledAgent(agent, engine)
    compiled.warm_up()
    with concurrent.futures.ThreadPoolExecutor(1) as executor:
        for seat_index in (0, 1):
            seat = AgentSeat(compiled, 0, seat_index, jax.random.PRNGKey(seat_index), executor)
            seat.think(engine.env.initial_state())
            seat._pending.result(30)
            assert 0 <= seat.take_action() < 6
    with pytest.raises(AgentSourceError, match="no member 'nope'"):
        load(f"population:runs/{path.name}:nope")
    with pytest.raises(AgentSourceError, match="not a population"):
        load("population:runs")


def test_an_agent_that_watches_its_partner_hears_every_human_action(engine):
    """A mimic agent plays the human's previous key: STAY first, then what the human pressed a tick before."""
    import jax.numpy as jnp

    from gamma_coop.partners import Partner
    from gamma_coop.partners import Agent
    mimic = Partner("mimic", 1, lambda params, key: jnp.asarray(STAY, jnp.int32),
                    lambda params, heard, obs, key: (heard, heard), "featurized",
                    hear_obs="featurized", hear=lambda params, state, other_obs, other_action: other_action)
    compiled = CompiledAgent(Agent(mimic, jnp.zeros((1, 1)), ("mimic",), source="mimic"), engine)
    keys = [NORTH, EAST, INTERACT, WEST]
    with concurrent.futures.ThreadPoolExecutor(1) as executor:
        seat = AgentSeat(compiled, 0, 1, jax.random.PRNGKey(0), executor)
        steps = []
        game = Game("g", engine, [None, seat], engine.env.initial_state(), 0.01,
                    on_step=lambda g, actions, reward: steps.append(actions))
        for key in keys:
            seat._pending.result(30)
            game.press(0, key)
            game.tick()
        seat._pending.result(30)
        game.tick()
    assert [agent for _, agent in steps] == [STAY] + keys
