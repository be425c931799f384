"""One real-time game, owned by the server.

The game advances on a fixed tick (150 ms by default: 400 steps in 60 s, as in the paper and the 2019 data),
scheduled on absolute deadlines (start + k * tick), so work done in a tick never shifts the next one. Each tick
a human seat plays the latest key received since the previous tick (no key: STAY); keys never queue up.

An agent seat never holds up a tick: right after each step its next action is computed in a worker thread
(jitted inference, with the recurrent state kept per game). The tick takes the action if it is ready; if not,
the agent STAYs for that tick (counted as a late step) and the action is used at the first tick after it
arrives. The agent thus always acts on the last state it saw, and its recurrent state sees every state it
acted on. An agent that watches its partner (the z-conditioned Cooperator's `hear`) is told every step's other
action, in order, before it computes its next action -- late steps included.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import functools
import time
from typing import Awaitable, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.overcooked import layouts as L
from gamma_coop.overcooked.env import Overcooked
from gamma_coop.overcooked.state import NUM_ACTIONS, SOUP, STAY, State
from gamma_coop.partners import Agent, drive


class Engine:
    """The env of one (layout, dynamics, horizon), its jitted step and the encoding of states for the client;
    shared by every game on it. The step also returns the state's `view`: what the client draws, packed in one
    int32 vector, so a tick costs one dispatch and one small copy to the host (the tick runs on the server's
    event loop, beside every other game's)."""

    def __init__(self, env: Overcooked):
        self.env = env
        self._terrain = env.layout.terrain.T.reshape(-1)      # cell order x * H + y, as the state's
        self._recipe_time = env.layout.recipe_time

        def step(state, actions):
            state, reward = env.step(None, state, actions)[:2]
            return state, reward, _view(state)

        self._step = jax.jit(step)
        self._view = jax.jit(_view)

    def step(self, state: State, actions: tuple[int, int]) -> tuple[State, float, np.ndarray]:
        """(next state, reward, the next state's view)."""
        state, reward, view = self._step(state, np.asarray(actions, np.int32))
        return state, float(reward), np.asarray(view)

    def view(self, state: State) -> np.ndarray:
        return np.asarray(self._view(state))

    def warm_up(self) -> None:
        self.view(self.env.initial_state())
        self.step(self.env.initial_state(), (STAY, STAY))

    def layout_message(self) -> dict:
        return {"grid": list(self.env.layout.grid), "width": self.env.width, "height": self.env.height,
                "name": self.env.layout.name}

    def encode(self, view: np.ndarray) -> dict:
        """The compact JSON of a state's view the client draws: players [x, y, dir, held, onions, tomatoes] and
        objects [x, y, kind, onions, tomatoes, tick, cook_time, in_pot] (tick -1: idle)."""
        cells, height = self._terrain.size, self.env.height
        pos, facing, held, held_soup, obj, soup, tick, (t,) = np.split(view, np.cumsum(
            [4, 2, 2, 4, cells, 2 * cells, cells]))
        pos, held_soup, soup = pos.reshape(2, 2), held_soup.reshape(2, 2), soup.reshape(cells, 2)
        players = [[int(pos[p, 0]), int(pos[p, 1]), int(facing[p]), int(held[p]), int(held_soup[p, 0]),
                    int(held_soup[p, 1])] for p in range(2)]
        objects = []
        for c in np.nonzero(obj)[0]:
            onions, tomatoes = (int(v) for v in soup[c])
            objects.append([int(c // height), int(c % height), int(obj[c]), onions, tomatoes, int(tick[c]),
                            int(self._recipe_time[onions, tomatoes]) if obj[c] == SOUP else 0,
                            int(self._terrain[c] == L.POT)])
        return {"t": int(t), "players": players, "objects": objects}


def _view(state: State) -> jax.Array:
    """What the client draws of a state, in one int32 vector (see Engine.encode)."""
    return jnp.concatenate([state.pos.reshape(-1), state.dir, state.held, state.held_soup.reshape(-1), state.obj,
                            state.soup.reshape(-1), state.tick, state.timestep[None]]).astype(jnp.int32)


class CompiledAgent:
    """An agent's jitted steps for one engine, through the one driver (`partners.drive`) on a batch of one seat:
    start (its params and partner state), act and hear. Shared by every game of that agent on that layout;
    `warm_up` compiles them for both seats before the first game."""

    def __init__(self, agent: Agent, engine: Engine):
        self.agent, self.engine = agent, engine
        partner, env = agent.partner, engine.env
        one = lambda state: jax.tree.map(lambda x: x[None], state)

        def start(identity, key):
            seat_params = drive.select(partner, agent.params, identity[None])
            return seat_params, drive.start(partner, seat_params, key[None])

        def act(seat_params, partner_state, state, seat, key):
            # the key is split in here: one dispatch a step, not two (agents think beside the game's tick)
            key, now = jax.random.split(key)
            obs = drive.Observations(env, one(state))[partner.obs][:, seat]
            action, partner_state = drive.act(partner, seat_params, partner_state, obs, now[None])
            return action[0], partner_state, key

        def hear(seat_params, partner_state, state, seat, other_action):
            joint = jnp.stack([other_action, other_action])[None]  # hear reads the other seat's column only
            return drive.hear(partner, seat_params, partner_state, drive.Observations(env, one(state)), seat, joint)

        self._start, self._act, self._hear = jax.jit(start), jax.jit(act), jax.jit(hear)
        self.hears = partner.hear is not None

    def hear(self, seat_params, partner_state, state: State, seat: int, other_action: int):
        """The partner state after watching the other player take `other_action` in `state`."""
        return self._hear(seat_params, partner_state, state, np.int32(seat), np.int32(other_action))

    def start(self, identity: int, key: jax.Array):
        """(params, initial partner state) of one identity."""
        return self._start(jnp.asarray(identity, jnp.int32), key)

    def act(self, seat_params, partner_state, state: State, seat: int, key) -> tuple[int, object, jax.Array]:
        """(action, partner state, the key for the next step)."""
        action, partner_state, key = self._act(seat_params, partner_state, state, np.int32(seat), key)
        return int(action), partner_state, key

    def warm_up(self) -> None:
        seat_params, partner_state = self.start(0, jax.random.PRNGKey(0))
        for seat in (0, 1):
            self.act(seat_params, partner_state, self.engine.env.initial_state(), seat, jax.random.PRNGKey(0))


class AgentSeat:
    """The agent's side of one game: its params, recurrent state and PRNG key, and the action in the making."""

    def __init__(self, compiled: CompiledAgent, identity: int, seat: int, key: jax.Array,
                 executor: concurrent.futures.Executor):
        self.compiled, self.identity, self.seat, self.executor = compiled, identity, seat, executor
        self._key, init_key = jax.random.split(key)
        self._params, self._partner_state = compiled.start(identity, init_key)
        self._pending: Optional[concurrent.futures.Future] = None
        self._heard: collections.deque = collections.deque()  # (state, other action) not yet told to the agent

    def think(self, state: State, heard: Optional[tuple[State, int]] = None) -> None:
        """Start computing the action for `state` (unless the previous one is still being computed); `heard`
        = (the previous state, the other player's action in it), for agents that watch their partner."""
        if heard is not None and self.compiled.hears:
            self._heard.append(heard)
        if self._pending is None:
            self._pending = self.executor.submit(self._compute, state)

    def take_action(self) -> Optional[int]:
        """The computed action, or None if it is not ready yet (never waits)."""
        if self._pending is None or not self._pending.done():
            return None
        action, self._pending = self._pending.result(), None
        return action

    def _compute(self, state: State) -> int:
        while self._heard:
            before, other_action = self._heard.popleft()
            self._partner_state = self.compiled.hear(self._params, self._partner_state, before, self.seat,
                                                     other_action)
        action, self._partner_state, self._key = self.compiled.act(self._params, self._partner_state, state,
                                                                   self.seat, self._key)
        return action


class Game:
    """A game between two seats, each a human (None) or an AgentSeat. `press` records a human's key; `tick`
    plays one step; `run` ticks on schedule until the horizon (or `stop`)."""

    def __init__(self, game_id: str, engine: Engine, seats: list[Optional[AgentSeat]], start: State,
                 tick_s: float, on_step: Callable[["Game", tuple[int, int], float], None] = lambda *a: None,
                 phase_s: Optional[float] = None):
        self.id, self.engine, self.seats, self.tick_s, self.on_step = game_id, engine, seats, tick_s, on_step
        self.phase_s = phase_s                # run(): tick at this offset in the loop clock's tick period (None: any)
        self.state, self.t, self.score = start, 0, 0.0
        self.view = engine.view(start)        # what the client draws of `state` (Engine.encode)
        self.horizon = engine.env.horizon
        self._keys: list[Optional[int]] = [None, None]
        self.agent_late_steps = 0
        self.rejected_messages = 0
        self.tick_times: list[float] = []     # monotonic time of every tick
        self.schedule: list[tuple[float, bool]] = []  # run(): each tick's deadline (loop time), and whether the
                                                      # schedule restarted there after falling behind
        self.stopped = False
        for seat in seats:
            if seat is not None:
                seat.think(start)

    @property
    def human_seats(self) -> list[int]:
        return [i for i, seat in enumerate(self.seats) if seat is None]

    @property
    def done(self) -> bool:
        return self.t >= self.horizon

    def press(self, seat: int, action: int) -> None:
        """A human's key: the latest one before a tick is what that tick plays."""
        if self.seats[seat] is not None or not 0 <= action < NUM_ACTIONS:
            raise ValueError(f"seat {seat} cannot play action {action}")
        self._keys[seat] = action

    def tick(self) -> tuple[tuple[int, int], float]:
        actions = []
        for i, seat in enumerate(self.seats):
            if seat is None:
                action = self._keys[i]
            else:
                action = seat.take_action()
                self.agent_late_steps += action is None
            actions.append(STAY if action is None else action)
        self._keys = [None, None]
        joint = (actions[0], actions[1])
        before = self.state
        self.state, reward, self.view = self.engine.step(self.state, joint)
        self.t += 1
        self.score += reward
        self.tick_times.append(time.monotonic())
        for i, seat in enumerate(self.seats):
            if seat is not None:
                seat.think(self.state, heard=(before, joint[1 - i]))
        self.on_step(self, joint, reward)
        return joint, reward

    async def run(self, after_tick: Callable[["Game"], Optional[Awaitable]] = lambda game: None) -> None:
        """Tick on absolute deadlines until the horizon or `stop()`. If the loop falls more than a tick behind
        (an overloaded machine), the schedule restarts from now rather than bursting to catch up."""
        loop = asyncio.get_running_loop()
        deadline, restarted = self._first_deadline(loop.time()), True
        while not self.done and not self.stopped:
            self.schedule.append((deadline, restarted))
            await asyncio.sleep(max(0.0, deadline - loop.time()))
            if self.stopped:
                break
            self.tick()
            result = after_tick(self)
            if result is not None:
                await result
            deadline, restarted = deadline + self.tick_s, False
            if loop.time() > deadline + self.tick_s:
                deadline, restarted = self._first_deadline(loop.time()), True

    def _first_deadline(self, now: float) -> float:
        """A tick from now, or up to one more so that it falls on the game's phase: games given different phases
        tick at different moments of the period instead of all at once when they started together."""
        deadline = now + self.tick_s
        return deadline if self.phase_s is None else deadline + (self.phase_s - deadline) % self.tick_s

    def stop(self) -> None:
        self.stopped = True

    def tick_intervals_ms(self) -> np.ndarray:
        return np.diff(np.asarray(self.tick_times)) * 1e3


@functools.lru_cache(maxsize=None)
def engine_for(layout: str, dynamics: Optional[str], horizon: int) -> Engine:
    return Engine(Overcooked(layout, dynamics=dynamics, horizon=horizon))
