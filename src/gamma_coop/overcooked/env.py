"""Overcooked in JAX, step for step the game of overcooked_ai 1.1.0 (`overcooked_mdp.py`).

The state is a pytree of fixed-shape arrays, so `reset`, `step` and both observation encodings jit and vmap.
Cells are indexed column by column, `x * H + y` (`env.cell`). Objects that lie on the grid (on counters, or soups
in pots) are stored per cell; a held object is stored with its player. A soup is a pair (onions, tomatoes) and a
cooking tick (-1 = idle).

One step, as in overcooked_ai: (1) INTERACTs, player 0 then player 1, the second seeing the first's result;
the pot states used for the dish-pickup shaping are taken once before both. (2) Movement with collisions.
(3) Environment effects: the timestep advances and cooking soups tick (the old dynamics also start any idle
3-ingredient soup first). The two dynamics differ only in how cooking starts:
  new: an empty-handed INTERACT on an idle pot with >= 1 ingredient starts it;
  old: empty-handed INTERACTs on pots do nothing; a pot starts by itself once it holds 3 ingredients.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.overcooked import layouts as L
from gamma_coop.overcooked import observations
from gamma_coop.overcooked.observations import pick as _pick
from gamma_coop.overcooked.oai_format import state_from_oai_dict, state_to_oai_dict
from gamma_coop.overcooked.spaces import Box, Discrete
from gamma_coop.overcooked.state import (DISH, EAST, ENCODINGS, EVENTS, FEATURIZED_SIZE, INTERACT, LOSSLESS_CHANNELS,
                                         NORTH, NOTHING, NUM_ACTIONS, ONION, SOUP, SOUTH, STAY, TERRAIN_CHANNELS,
                                         TOMATO, WEST, State, check_actions, traced)


class Items(NamedTuple):
    """What lies on the cells and in the hands: the part of the state the interacts change."""
    obj: jax.Array
    soup: jax.Array
    tick: jax.Array
    held: jax.Array
    held_soup: jax.Array


class Outcome(NamedTuple):
    """One player's interact: its sparse and shaped reward and its events (EVENTS, int32 0 / 1)."""
    sparse: jax.Array
    shaped: jax.Array
    events: dict


class Overcooked:
    """The game on one layout. All methods are pure functions of their arguments; jit and vmap them freely.

    random_start_pos / random_object_prob reproduce overcooked_ai's `get_random_start_state_fn`
    (HSP's and GAMMA's `random_start`): uniform start cells for both players, and with that probability
    random soups in empty pots and a random object (dish .2, onion .6, finished soup .2) in each hand.
    """

    def __init__(self, layout: L.Layout | str, dynamics: str | None = None, horizon: int = 400,
                 random_start_pos: bool = False, random_object_prob: float = 0.0):
        if not isinstance(layout, (str, L.Layout)):
            raise TypeError(f"layout must be a layout name, a .layout path or a Layout, not {type(layout).__name__} "
                            f"{layout!r}")
        # 2.5 would silently become 2, and 0 or less ends every episode before its first step
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive whole number of steps, not {horizon!r}")
        if not 0.0 <= float(random_object_prob) <= 1.0:
            raise ValueError(f"random_object_prob must be a probability in [0, 1], not {random_object_prob!r}")
        layout = L.load_layout(layout) if isinstance(layout, str) else layout
        if layout.num_players != 2:
            raise ValueError(f"layout {layout.name!r} has {layout.num_players} players; this game is for two")
        if dynamics is None:
            dynamics = layout.default_dynamics
        if dynamics not in ("old", "new"):
            raise ValueError(f"dynamics must be 'old' or 'new', not {dynamics!r}")
        if dynamics == "old" and any(o + t != 3 for o, t in zip(*np.nonzero(layout.all_orders))):
            raise ValueError(f"layout {layout.name!r}: the old dynamics need every order to have 3 ingredients")
        self.layout, self.dynamics, self.horizon = layout, dynamics, int(horizon)
        self.random_start_pos, self.random_object_prob = bool(random_start_pos), float(random_object_prob)
        # Jitted functions take the env as a static argument: equal games must compare (and hash) equal, or
        # every new instance of the same game would compile everything again.
        self._identity = (layout.name, layout.grid, repr(layout.spec), self.dynamics, self.horizon,
                          self.random_start_pos, self.random_object_prob)
        self.width, self.height = layout.width, layout.height
        self.num_cells = self.width * self.height

        # Cells are numbered column by column, c = x * H + y, so a [N, C] array reshapes straight into
        # overcooked_ai's [W, H, C] observation grids.
        terrain = layout.terrain.T.reshape(-1)
        self._terrain = jnp.asarray(terrain)
        self._is_floor = jnp.asarray(terrain == L.FLOOR)
        self._is_pot = jnp.asarray(terrain == L.POT)
        self._is_counter = jnp.asarray(terrain == L.COUNTER)
        self._cook_time = _recipe_table_fn(layout.recipe_time)
        self._recipe_value = jnp.asarray(layout.recipe_value.reshape(-1), jnp.float32)
        shaping = layout.shaping
        self._placement_reward = float(shaping["PLACEMENT_IN_POT_REW"])
        self._dish_reward = float(shaping["DISH_PICKUP_REWARD"])
        self._soup_reward = float(shaping["SOUP_PICKUP_REWARD"])

        floor = layout.cells(L.FLOOR)
        self._start_pairs = jnp.asarray([(a, b) for a in floor for b in floor if a != b], jnp.int32)  # [P, 2, 2]

        # Static parts of the observations.
        codes = {"pot_loc": L.POT, "counter_loc": L.COUNTER, "onion_disp_loc": L.ONION_DISPENSER,
                 "tomato_disp_loc": L.TOMATO_DISPENSER, "dish_disp_loc": L.DISH_DISPENSER, "serve_loc": L.SERVING}
        static = np.stack([terrain == codes[name] for name in TERRAIN_CHANNELS], -1)
        self.obs_dtype = jnp.uint8 if layout.recipe_time.max() <= 255 else jnp.int32
        self._static_channels = jnp.asarray(static, self.obs_dtype)  # [N, 6]
        tables = L.planner_tables(layout)
        closest = np.stack([tables[k] for k in ("onion", "tomato", "dish", "serving", "pot0", "pot1")], 3)
        self._closest = jnp.asarray(closest.transpose(1, 0, 2, 3, 4).reshape(self.num_cells, 4, 12))
        walls = np.zeros((self.width, self.height, 4), np.float32)
        for x, y in floor:
            for d, (dx, dy) in enumerate(L.DIRECTIONS):
                walls[x, y, d] = layout.terrain[y + dy, x + dx] != L.FLOOR
        self._walls = jnp.asarray(walls.reshape(self.num_cells, 4))

        if layout.start_state is not None:
            try:
                self._layout_start = state_from_oai_dict(self, layout.start_state)
            except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
                raise L.LayoutError(f"{layout.source}: 'start_state' is not a state of this layout "
                                    f"({err.__class__.__name__}: {err})") from None
            problems = self.state_problems(self._layout_start)
            if problems:
                raise L.LayoutError(f"{layout.source}: 'start_state' does not fit the grid: {'; '.join(problems)}")
        else:
            self._layout_start = None

    def __eq__(self, other) -> bool:
        return isinstance(other, Overcooked) and self._identity == other._identity

    def __hash__(self) -> int:
        return hash(self._identity)

    def cell(self, xy: jax.Array) -> jax.Array:
        """Cell index of (x, y) positions [..., 2]."""
        return xy[..., 0] * self.height + xy[..., 1]

    def __repr__(self) -> str:
        return f"Overcooked({self.layout.name!r}, dynamics={self.dynamics!r}, horizon={self.horizon})"

    # ----------------------------------------------------------------------------------------- reset
    def initial_state(self, positions=None) -> State:
        """The layout's standard start: players on their start cells facing north, empty hands and pots."""
        if self._layout_start is not None and positions is None:
            return self._layout_start
        if positions is not None and not traced(positions):  # given by a caller (reset draws them in jit)
            problems = self.position_problems(np.asarray(positions))
            if problems:
                raise ValueError(f"start positions {np.asarray(positions).tolist()} do not fit layout "
                                 f"{self.layout.name!r}: {'; '.join(problems)}")
        positions = jnp.asarray(self.layout.start_positions if positions is None else positions, jnp.int32)
        n = self.num_cells
        return State(pos=positions, dir=jnp.zeros(2, jnp.int32), held=jnp.zeros(2, jnp.int32),
                     held_soup=jnp.zeros((2, 2), jnp.int32), obj=jnp.zeros(n, jnp.int32),
                     soup=jnp.zeros((n, 2), jnp.int32), tick=jnp.full(n, -1, jnp.int32),
                     timestep=jnp.zeros((), jnp.int32), all_orders=jnp.asarray(self.layout.all_orders),
                     bonus_orders=jnp.asarray(self.layout.bonus_orders))

    def position_problems(self, pos: np.ndarray) -> list[str]:
        """Why (x, y) player positions [2, 2] cannot be a state of this layout (empty: they can)."""
        if pos.shape != (2, 2) or not np.issubdtype(pos.dtype, np.integer):
            return [f"positions must be two integer (x, y) pairs, got shape {pos.shape} of {pos.dtype}"]
        problems = []
        for i, (x, y) in enumerate(pos.tolist()):
            if not (0 <= x < self.width and 0 <= y < self.height):
                problems.append(f"player {i} at {(x, y)} is outside the {self.width} x {self.height} grid")
            elif self.layout.terrain[y, x] != L.FLOOR:
                problems.append(f"player {i} at {(x, y)} is not on a floor cell")
        if not problems and pos[0].tolist() == pos[1].tolist():
            problems.append("both players on one cell")
        return problems

    def check_layout(self, state: State) -> None:
        """Refuse a state of another layout (its grids have another number of cells), which would otherwise fail
        deep inside as a broadcasting error. Shapes are known while tracing, so this costs nothing under jit."""
        cells = np.shape(state.obj)[-1:]
        if cells != (self.num_cells,):
            raise ValueError(f"the state has {cells[0] if cells else 0} grid cells but {self.layout.name} has "
                             f"{self.num_cells}: a state of another layout")

    def state_problems(self, state: State) -> list[str]:
        """Why `state` (concrete, unbatched) cannot be a state of this game: shapes, positions, orientations,
        objects, soups (empty: it can). For data read from files; play never makes such states."""
        n = self.num_cells
        shapes = {"pos": (2, 2), "dir": (2,), "held": (2,), "held_soup": (2, 2), "obj": (n,), "soup": (n, 2),
                  "tick": (n,), "timestep": (), "all_orders": (4, 4), "bonus_orders": (4, 4)}
        values = {f: np.asarray(getattr(state, f)) for f in shapes}
        wrong = [f"{f} has shape {v.shape}, not {shapes[f]}" for f, v in values.items() if v.shape != shapes[f]]
        if wrong:
            return wrong
        problems = self.position_problems(values["pos"])
        if values["dir"].min() < 0 or values["dir"].max() > 3:
            problems.append(f"orientations {values['dir'].tolist()} outside 0..3")
        for f in ("held", "obj"):
            if values[f].min() < NOTHING or values[f].max() > SOUP:
                problems.append(f"{f} has object codes outside {NOTHING}..{SOUP}")
        if values["soup"].min() < 0 or values["soup"].sum(-1).max() > L.MAX_INGREDIENTS:
            problems.append(f"a soup with a negative count or more than {L.MAX_INGREDIENTS} ingredients")
        if values["tick"].min() < -1 or int(values["timestep"]) < 0:
            problems.append("a cooking tick below -1 or a negative timestep")
        return problems

    def reset(self, key: jax.Array) -> State:
        if not self.random_start_pos and self.random_object_prob == 0.0:
            return self.initial_state()
        k_pos, k_pot, k_hand = jax.random.split(key, 3)
        if self.random_start_pos:
            positions = self._start_pairs[jax.random.randint(k_pos, (), 0, self._start_pairs.shape[0])]
        else:
            positions = jnp.asarray(self.layout.start_positions)
        state = self.initial_state(positions)
        if self.random_object_prob == 0.0:
            return state
        p = self.random_object_prob
        n = self.num_cells
        # Pots: with probability p, 1-3 onions and 0..(3-onions) tomatoes, cooking with probability p.
        kp = jax.random.split(k_pot, 3)
        fill = self._is_pot & (jax.random.uniform(kp[0], (n,)) < p)
        cooking = jax.random.uniform(kp[2], (n,)) < p
        # Hands: with probability p, a dish (.2), an onion (.6) or a finished soup (.2).
        kh = jax.random.split(k_hand, 3)
        holds = jax.random.uniform(kh[0], (2,)) < p
        kind = jax.random.choice(kh[1], jnp.array([DISH, ONION, SOUP]), (2,), p=jnp.array([0.2, 0.6, 0.2]))
        held = jnp.where(holds, kind, NOTHING)
        return state.replace(
            obj=jnp.where(fill, SOUP, NOTHING),
            soup=jnp.where(fill[:, None], _random_soup(kp[1], n), 0),
            tick=jnp.where(fill & cooking, 0, -1),
            held=held,
            held_soup=jnp.where((held == SOUP)[:, None], _random_soup(kh[2], 2), 0))

    # ------------------------------------------------------------------------------------------ step
    def cook_time(self, soup: jax.Array) -> jax.Array:
        """Cook time of soups given as [..., 2] (onions, tomatoes)."""
        return self._cook_time(soup[..., 0], soup[..., 1])

    def step(self, key: jax.Array, state: State, actions: jax.Array):
        """Advance one step. Returns (state, sparse team reward, info); `key` is unused (the game is
        deterministic) and kept so the signature matches stochastic environments. `actions`: one integer in
        0..5 per player. Called eagerly, anything else is refused with a ValueError (`check_actions`); under
        jit the values are not known while tracing, so there nothing is checked and nothing is slowed.

        The phases of overcooked_ai's `get_state_transition`: interacts (player 0 first, player 1 sees the
        result), then movement (simultaneous), then the environment's effects (pots cook)."""
        del key
        self.check_layout(state)
        check_actions(actions)
        actions = jnp.asarray(actions, jnp.int32)
        items = Items(state.obj, state.soup, state.tick, state.held, state.held_soup)
        needing_dish = self._pots_needing_a_dish(state)
        sparse, shaped, events = [], [], []
        for player in range(2):
            items, outcome = self._interact(state, player, actions[player] == INTERACT, items, needing_dish)
            sparse.append(outcome.sparse)
            shaped.append(outcome.shaped)
            events.append(outcome.events)
        pos, direction = self._move(state.pos, state.dir, actions)
        tick = self._cook(items.obj, items.soup, items.tick)
        timestep = state.timestep + 1

        new_state = state.replace(pos=pos, dir=direction, held=items.held, held_soup=items.held_soup, obj=items.obj,
                                  soup=items.soup, tick=tick, timestep=timestep)
        info = {"shaped_reward": jnp.stack(shaped), "sparse_reward": jnp.stack(sparse),
                "done": timestep >= self.horizon,
                "events": {name: jnp.stack([e[name] for e in events]) for name in EVENTS}}
        return new_state, sparse[0] + sparse[1], info

    def _pots_needing_a_dish(self, state: State) -> jax.Array:
        """Pots that make picking up a dish useful (its shaped reward): ready, cooking, or idle with 1..2
        ingredients, before the step."""
        in_pot = (state.obj == SOUP) & self._is_pot
        return jnp.sum(in_pot & ((state.tick >= 0) | (state.soup.sum(-1) < L.MAX_INGREDIENTS)))

    def _interact(self, state: State, player: int, interact: jax.Array, items: Items, needing_dish: jax.Array):
        """One player's interact with the cell it faces: (items after it, its rewards and events)."""
        obj, soup, tick, held, held_soup = items
        at = jnp.arange(self.num_cells) == self.cell(state.pos[player] + _direction_vector(state.dir[player]))
        terrain = _pick(at, self._terrain)
        h, hs = held[player], held_soup[player]
        o, c_tick = _pick(at, obj), _pick(at, tick)
        c_soup = jnp.stack([_pick(at, soup[:, 0]), _pick(at, soup[:, 1])])
        c_ready = (o == SOUP) & (c_tick >= 0) & (c_tick >= self.cook_time(c_soup))
        empty_hand = h == NOTHING

        # What the interact does, by what the player faces and holds.
        on_counter = interact & (terrain == L.COUNTER)
        drop = on_counter & ~empty_hand & (o == NOTHING)
        pick = on_counter & empty_hand & (o != NOTHING)
        dispensed = jnp.select([terrain == L.ONION_DISPENSER, terrain == L.TOMATO_DISPENSER,
                                terrain == L.DISH_DISPENSER], [ONION, TOMATO, DISH], NOTHING)
        take = interact & empty_hand & (dispensed != NOTHING)
        on_pot = interact & (terrain == L.POT)
        start = on_pot & empty_hand & (o == SOUP) & (c_tick < 0) & (self.dynamics == "new")
        serve_soup = on_pot & (h == DISH) & c_ready
        pot_full = (o == SOUP) & ((c_tick >= 0) | (c_soup.sum() >= L.MAX_INGREDIENTS))
        pour = on_pot & ((h == ONION) | (h == TOMATO)) & ~pot_full
        deliver = interact & (terrain == L.SERVING) & (h == SOUP)
        dish_useful = ~jnp.any((obj == DISH) & self._is_counter) & (jnp.sum(held == DISH) < needing_dish)

        # The faced cell after the interact.
        emptied = pick | serve_soup
        new_o = jnp.where(drop, h, jnp.where(emptied, NOTHING, jnp.where(pour, SOUP, o)))
        new_soup = jnp.where(drop, hs, jnp.where(emptied, 0, c_soup + pour * jnp.stack([h == ONION, h == TOMATO])))
        new_tick = jnp.where(drop & (h == SOUP), self.cook_time(hs),
                             jnp.where(drop | emptied, -1, jnp.where(start, 0, c_tick)))
        obj = jnp.where(at, new_o, obj)
        soup = jnp.where(at[:, None], new_soup, soup)
        tick = jnp.where(at, new_tick, tick)
        # The player's hand after the interact.
        new_h = jnp.where(drop | pour | deliver, NOTHING,
                          jnp.where(pick, o, jnp.where(take, dispensed, jnp.where(serve_soup, SOUP, h))))
        new_hs = jnp.where(emptied, c_soup, jnp.where(new_h == SOUP, hs, 0))
        me = jnp.arange(2) == player
        held = jnp.where(me, new_h, held)
        held_soup = jnp.where(me[:, None], new_hs, held_soup)

        # Its rewards and events.
        sparse = jnp.where(deliver, self._delivery_reward(state, hs), 0.0)
        shaped = (self._placement_reward * pour + self._soup_reward * serve_soup
                  + self._dish_reward * (take & (dispensed == DISH) & dish_useful))
        got = jnp.where(pick, o, jnp.where(take, dispensed, jnp.where(serve_soup, SOUP, NOTHING)))
        events = {"onion_pickup": got == ONION, "tomato_pickup": got == TOMATO, "dish_pickup": got == DISH,
                  "soup_pickup": got == SOUP, "dispenser_pickup": take, "counter_pickup": pick,
                  "onion_drop": drop & (h == ONION), "tomato_drop": drop & (h == TOMATO),
                  "dish_drop": drop & (h == DISH), "soup_drop": drop & (h == SOUP), "counter_drop": drop,
                  "potting_onion": pour & (h == ONION), "potting_tomato": pour & (h == TOMATO),
                  "cooking_start": start, "soup_delivery": deliver}
        return (Items(obj, soup, tick, held, held_soup),
                Outcome(sparse, shaped, {name: hit.astype(jnp.int32) for name, hit in events.items()}))

    def _cook(self, obj: jax.Array, soup: jax.Array, tick: jax.Array) -> jax.Array:
        """The environment's effect: every cooking soup advances a tick (under the old dynamics a full pot
        starts by itself)."""
        if self.dynamics == "old":
            tick = jnp.where((obj == SOUP) & (tick < 0) & (soup.sum(-1) == L.MAX_INGREDIENTS), 0, tick)
        return tick + ((obj == SOUP) & (tick >= 0) & (tick < self.cook_time(soup)))

    def _delivery_reward(self, state: State, soup: jax.Array) -> jax.Array:
        recipe = jnp.arange(16) == soup[0] * 4 + soup[1]
        value = _pick(recipe, self._recipe_value * state.all_orders.reshape(-1))
        return jnp.where(_pick(recipe, state.bonus_orders.reshape(-1)), self.layout.order_bonus * value, value)

    def _move(self, pos, direction, actions):
        is_move = actions < STAY
        target = pos + _direction_vector(actions) * is_move[:, None]
        free = jnp.any((self.cell(target)[:, None] == jnp.arange(self.num_cells)) & self._is_floor, -1)
        new = jnp.where(free[:, None], target, pos)
        same = jnp.all(new[0] == new[1])
        swap = jnp.all(new[0] == pos[1]) & jnp.all(new[1] == pos[0])
        new = jnp.where(same | swap, pos, new)
        return new, jnp.where(is_move, actions, direction)

    def step_autoreset(self, key: jax.Array, state: State, actions: jax.Array):
        """`step`, then a fresh `reset` where the episode ended (info["done"]). The state that ended the
        episode is not kept; its reward and info are returned as usual."""
        k_step, k_reset = jax.random.split(key)
        next_state, reward, info = self.step(k_step, state, actions)
        fresh = self.reset(k_reset)
        next_state = jax.tree.map(lambda a, b: jnp.where(info["done"], a, b), fresh, next_state)
        return next_state, reward, info

    def to_oai_dict(self, state: State) -> dict:
        """overcooked_ai's `OvercookedState.to_dict()` of one unbatched state."""
        return state_to_oai_dict(self, state)

    def from_oai_dict(self, d: dict) -> State:
        """A State from overcooked_ai's state dict (1.1.0 or the 2019 legacy format)."""
        return state_from_oai_dict(self, d)

    # ---------------------------------------------------------------------------------- observations
    def action_space(self) -> Discrete:
        """One player's actions: N, S, E, W, STAY, INTERACT."""
        return Discrete(NUM_ACTIONS)

    def observation_space(self, encoding: str = "lossless") -> Box:
        """One player's observation in `encoding`: the lossless grid [W, H, 26] (counts and timers, so its
        high is the dtype's), or the 96 featurized values."""
        if encoding == "lossless":
            dtype = np.dtype(self.obs_dtype)
            return Box(0, np.iinfo(dtype).max, (self.width, self.height, LOSSLESS_CHANNELS), dtype)
        if encoding == "featurized":
            return Box(-np.inf, np.inf, (FEATURIZED_SIZE,), np.dtype(np.float32))
        raise ValueError(f"encoding must be one of {', '.join(ENCODINGS)}, not {encoding!r}")

    def lossless_obs(self, state: State) -> jax.Array:
        """[2, W, H, 26] per-player grids, equal to overcooked_ai's `lossless_state_encoding`."""
        self.check_layout(state)
        return observations.lossless(self, state)

    def featurized_obs(self, state: State) -> jax.Array:
        """[2, 96] float32 per-player features, equal to overcooked_ai's `featurize_state` (NO_COUNTERS_PARAMS)."""
        self.check_layout(state)
        return observations.featurized(self, state)


def example_obs(layout: str, encoding: str) -> jax.Array:
    """A zero observation of one player in `encoding` on `layout` (to initialise networks): its
    `observation_space`'s shape and dtype."""
    space = _game(layout).observation_space(encoding)
    return jnp.zeros(space.shape, space.dtype)


@functools.lru_cache(maxsize=32)
def _game(layout: str) -> Overcooked:
    return Overcooked(layout)


def observe(env, encoding: str, states) -> jax.Array:
    """Both players' observations [E, 2, ...] of a batch of states [E], in `encoding` ("lossless" or
    "featurized", a NetConfig.obs or Partner.obs)."""
    one = env.lossless_obs if encoding == "lossless" else env.featurized_obs
    return jax.vmap(one)(states)


def _random_soup(key: jax.Array, count: int) -> jax.Array:
    """[count, 2] random soups as overcooked_ai draws them: 1-3 onions, then 0..(3 - onions) tomatoes."""
    k_onions, k_tomatoes = jax.random.split(key)
    onions = jax.random.randint(k_onions, (count,), 1, 4)
    tomatoes = jnp.floor(jax.random.uniform(k_tomatoes, (count,)) * (4 - onions)).astype(jnp.int32)
    return jnp.stack([onions, tomatoes], -1)


def _direction_vector(direction: jax.Array) -> jax.Array:
    """(dx, dy) of direction indices N, S, E, W (any other index gives (0, 0))."""
    return jnp.stack([(direction == EAST).astype(jnp.int32) - (direction == WEST),
                      (direction == SOUTH).astype(jnp.int32) - (direction == NORTH)], -1)


def _recipe_table_fn(table: np.ndarray):
    """A jittable f(onions, tomatoes) -> table[onions, tomatoes] for a recipe table, as cheap as the table
    allows: a constant, a linear function of the counts, or a constant plus a few exceptions."""
    recipes = L.RECIPES
    values = np.array([table[o, t] for o, t in recipes])
    if np.all(values == values[0]):
        constant = int(values[0])
        return lambda o, t: jnp.full(jnp.shape(o), constant, jnp.int32)
    a, b = int(table[1, 0]), int(table[0, 1])
    if all(table[o, t] == a * o + b * t for o, t in recipes):
        return lambda o, t: (a * o + b * t).astype(jnp.int32)
    common = int(np.bincount(values).argmax())
    exceptions = [(o, t, int(table[o, t]) - common) for o, t in recipes if table[o, t] != common]

    def lookup(o, t):
        out = jnp.full(jnp.shape(o), common, jnp.int32)
        for eo, et, delta in exceptions:
            out = out + delta * ((o == eo) & (t == et))
        return out
    return lookup
