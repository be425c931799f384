"""Overcooked in JAX, step for step the game of overcooked_ai 1.1.0 (`overcooked_mdp.py`).

The state is a pytree of fixed-shape arrays, so `reset`, `step` and both observation encodings jit and vmap.
Cells are indexed `y * W + x`. Objects that lie on the grid (on counters, or soups in pots) are stored per cell;
a held object is stored with its player. A soup is a pair (onions, tomatoes) and a cooking tick (-1 = idle).

One step, as in overcooked_ai: (1) INTERACTs, player 0 then player 1, the second seeing the first's result;
the pot states used for the dish-pickup shaping are taken once before both. (2) Movement with collisions.
(3) Environment effects: the timestep advances and cooking soups tick (the old dynamics also start any idle
3-ingredient soup first). The two dynamics differ only in how cooking starts:
  new: an empty-handed INTERACT on an idle pot with >= 1 ingredient starts it;
  old: empty-handed INTERACTs on pots do nothing; a pot starts by itself once it holds 3 ingredients.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from gamma_coop.overcooked import layouts as L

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


class Overcooked:
    """The game on one layout. All methods are pure functions of their arguments; jit and vmap them freely.

    random_start_pos / random_object_prob reproduce overcooked_ai's `get_random_start_state_fn`
    (HSP's and GAMMA's `random_start`): uniform start cells for both players, and with that probability
    random soups in empty pots and a random object (dish .2, onion .6, finished soup .2) in each hand.
    """

    def __init__(self, layout: L.Layout | str, dynamics: str | None = None, horizon: int = 400,
                 random_start_pos: bool = False, random_object_prob: float = 0.0):
        layout = L.load_layout(layout) if isinstance(layout, str) else layout
        if dynamics is None:
            dynamics = "old" if layout.name in L.PAPER_LAYOUTS else "new"
        if dynamics not in ("old", "new"):
            raise ValueError(f"dynamics must be 'old' or 'new', not {dynamics!r}")
        if dynamics == "old" and any(o + t != 3 for o, t in zip(*np.nonzero(layout.all_orders))):
            raise ValueError(f"layout {layout.name!r}: the old dynamics need every order to have 3 ingredients")
        self.layout, self.dynamics, self.horizon = layout, dynamics, int(horizon)
        self.random_start_pos, self.random_object_prob = bool(random_start_pos), float(random_object_prob)
        self.width, self.height = layout.width, layout.height
        self.num_cells = self.width * self.height

        terrain = layout.terrain.reshape(-1)
        self._terrain = jnp.asarray(terrain)
        self._is_floor = jnp.asarray(terrain == L.FLOOR)
        self._is_pot = jnp.asarray(terrain == L.POT)
        self._is_counter = jnp.asarray(terrain == L.COUNTER)
        self._recipe_time = jnp.asarray(layout.recipe_time.reshape(-1))
        self._recipe_value = jnp.asarray(layout.recipe_value)
        self._directions = jnp.asarray(L.DIRECTIONS)
        shaping = layout.shaping
        self._placement_reward = float(shaping["PLACEMENT_IN_POT_REW"])
        self._dish_reward = float(shaping["DISH_PICKUP_REWARD"])
        self._soup_reward = float(shaping["SOUP_PICKUP_REWARD"])

        floor_cells = np.array([y * self.width + x for x, y in layout.cells(L.FLOOR)])
        pairs = np.array([(a, b) for a in floor_cells for b in floor_cells if a != b])
        self._start_pairs = jnp.asarray(np.stack([pairs % self.width, pairs // self.width], -1))  # [P, 2, 2]

        # Static parts of the observations.
        static = np.zeros((self.height, self.width, 6), np.uint8)
        for channel, code in enumerate((L.POT, L.COUNTER, L.ONION_DISPENSER, L.TOMATO_DISPENSER,
                                        L.DISH_DISPENSER, L.SERVING)):
            static[..., channel] = layout.terrain == code
        self._static_channels = jnp.asarray(static.transpose(1, 0, 2))  # [W, H, 6]
        self.obs_dtype = jnp.uint8 if layout.recipe_time.max() <= 255 else jnp.int32
        tables = L.planner_tables(layout)
        self._closest = jnp.asarray(np.stack([tables[k] for k in ("onion", "tomato", "dish", "serving",
                                                                   "pot0", "pot1")], -1))  # [N, 4, 6]
        walls = np.zeros((self.num_cells, 4), np.float32)
        for y in range(1, self.height - 1):
            for x in range(1, self.width - 1):
                for d, (dx, dy) in enumerate(L.DIRECTIONS):
                    walls[y * self.width + x, d] = layout.terrain[y + dy, x + dx] != L.FLOOR
        self._walls = jnp.asarray(walls)

        if layout.start_state is not None:
            from gamma_coop.overcooked.oai_format import state_from_oai_dict
            self._layout_start = state_from_oai_dict(self, layout.start_state)
        else:
            self._layout_start = None

    def __repr__(self) -> str:
        return f"Overcooked({self.layout.name!r}, dynamics={self.dynamics!r}, horizon={self.horizon})"

    # ----------------------------------------------------------------------------------------- reset
    def initial_state(self, positions=None) -> State:
        """The layout's standard start: players on their start cells facing north, empty hands and pots."""
        if self._layout_start is not None and positions is None:
            return self._layout_start
        positions = jnp.asarray(self.layout.start_positions if positions is None else positions, jnp.int32)
        n = self.num_cells
        return State(pos=positions, dir=jnp.zeros(2, jnp.int32), held=jnp.zeros(2, jnp.int32),
                     held_soup=jnp.zeros((2, 2), jnp.int32), obj=jnp.zeros(n, jnp.int32),
                     soup=jnp.zeros((n, 2), jnp.int32), tick=jnp.full(n, -1, jnp.int32),
                     timestep=jnp.zeros((), jnp.int32), all_orders=jnp.asarray(self.layout.all_orders),
                     bonus_orders=jnp.asarray(self.layout.bonus_orders))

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
        kp = jax.random.split(k_pot, 4)
        fill = self._is_pot & (jax.random.uniform(kp[0], (n,)) < p)
        onions = jax.random.randint(kp[1], (n,), 1, 4)
        tomatoes = jnp.floor(jax.random.uniform(kp[2], (n,)) * (4 - onions)).astype(jnp.int32)
        cooking = jax.random.uniform(kp[3], (n,)) < p
        # Hands: with probability p, a dish (.2), an onion (.6) or a finished soup (.2).
        kh = jax.random.split(k_hand, 4)
        holds = jax.random.uniform(kh[0], (2,)) < p
        kind = jax.random.choice(kh[1], jnp.array([DISH, ONION, SOUP]), (2,), p=jnp.array([0.2, 0.6, 0.2]))
        h_onions = jax.random.randint(kh[2], (2,), 1, 4)
        h_tomatoes = jnp.floor(jax.random.uniform(kh[3], (2,)) * (4 - h_onions)).astype(jnp.int32)
        held = jnp.where(holds, kind, NOTHING)
        return state.replace(
            obj=jnp.where(fill, SOUP, NOTHING),
            soup=jnp.where(fill[:, None], jnp.stack([onions, tomatoes], -1), 0),
            tick=jnp.where(fill & cooking, 0, -1),
            held=held,
            held_soup=jnp.where((held == SOUP)[:, None], jnp.stack([h_onions, h_tomatoes], -1), 0))

    # ------------------------------------------------------------------------------------------ step
    def cook_time(self, soup: jax.Array) -> jax.Array:
        """Cook time of soups given as [..., 2] (onions, tomatoes)."""
        return self._recipe_time[soup[..., 0] * 4 + soup[..., 1]]

    def step(self, key: jax.Array, state: State, actions: jax.Array):
        """Advance one step. Returns (state, sparse team reward, info); `key` is unused (the game is
        deterministic) and kept so the signature matches stochastic environments."""
        del key
        actions = jnp.asarray(actions, jnp.int32)
        n = self.num_cells
        cells = jnp.arange(n)
        old = (state.obj == SOUP) & self._is_pot
        idle = state.tick < 0
        ready = ~idle & (state.tick >= self.cook_time(state.soup))
        n_ingredients = state.soup.sum(-1)
        # Pots that make a dish pickup useful: ready, cooking, or idle with 1..2 ingredients (from before the step).
        needing_dish = jnp.sum(old & (~idle | (n_ingredients < L.MAX_INGREDIENTS)))

        obj, soup, tick = state.obj, state.soup, state.tick
        held, held_soup = state.held, state.held_soup
        sparse = [jnp.float32(0)] * 2
        shaped = [jnp.float32(0)] * 2
        events = {name: [jnp.int32(0)] * 2 for name in EVENTS}

        for i in range(2):  # player 0 first, player 1 sees the result
            target_xy = state.pos[i] + self._directions[state.dir[i]]
            c = target_xy[1] * self.width + target_xy[0]
            at = cells == c
            terrain = self._terrain[c]
            interact = actions[i] == INTERACT
            h, o = held[i], obj[c]
            c_soup, c_tick = soup[c], tick[c]
            c_ready = (o == SOUP) & (c_tick >= 0) & (c_tick >= self.cook_time(c_soup))
            empty_hand = h == NOTHING

            on_counter = interact & (terrain == L.COUNTER)
            drop = on_counter & ~empty_hand & (o == NOTHING)
            pick = on_counter & empty_hand & (o != NOTHING)
            dispensed = jnp.select([terrain == L.ONION_DISPENSER, terrain == L.TOMATO_DISPENSER,
                                    terrain == L.DISH_DISPENSER], [ONION, TOMATO, DISH], NOTHING)
            take = interact & empty_hand & (dispensed != NOTHING)
            on_pot = interact & (terrain == L.POT)
            start = on_pot & empty_hand & (o == SOUP) & (c_tick < 0) & (self.dynamics == "new")
            serve_soup = on_pot & (h == DISH) & c_ready
            is_ingredient = (h == ONION) | (h == TOMATO)
            pot_full = (o == SOUP) & ((c_tick >= 0) | (c_soup.sum() >= L.MAX_INGREDIENTS))
            pour = on_pot & is_ingredient & ~pot_full
            deliver = interact & (terrain == L.SERVING) & (h == SOUP)

            dish_useful = (~jnp.any((obj == DISH) & self._is_counter)) & (jnp.sum(held == DISH) < needing_dish)
            reward = jnp.where(deliver, self._delivery_reward(state, held_soup[i]), 0.0)

            # Cell c after the interact.
            added = jnp.where(h == ONION, jnp.array([1, 0]), jnp.array([0, 1]))
            new_o = jnp.select([drop, pick | serve_soup, pour], [h, NOTHING, SOUP], o)
            new_soup = jnp.select([drop, pick | serve_soup, pour], [held_soup[i], jnp.zeros(2, jnp.int32),
                                                                    c_soup * (o == SOUP) + added], c_soup)
            new_tick = jnp.select([drop & (h == SOUP), drop | pick | serve_soup, start, pour],
                                  [self.cook_time(held_soup[i]), -1, 0, -1], c_tick)
            obj = jnp.where(at, new_o, obj)
            soup = jnp.where(at[:, None], new_soup, soup)
            tick = jnp.where(at, new_tick, tick)
            # The player's hand after the interact.
            new_h = jnp.select([drop | pour | deliver, pick, take, serve_soup], [NOTHING, o, dispensed, SOUP], h)
            new_hs = jnp.select([pick, serve_soup, new_h != SOUP], [c_soup, c_soup, jnp.zeros(2, jnp.int32)],
                                held_soup[i])
            held = held.at[i].set(new_h)
            held_soup = held_soup.at[i].set(new_hs)

            sparse[i] = reward
            shaped[i] = (self._placement_reward * pour + self._dish_reward * (take & (dispensed == DISH) & dish_useful)
                         + self._soup_reward * serve_soup)
            got = jnp.where(pick, o, jnp.where(take, dispensed, jnp.where(serve_soup, SOUP, NOTHING)))
            for name, hit in (("onion_pickup", got == ONION), ("tomato_pickup", got == TOMATO),
                              ("dish_pickup", got == DISH), ("soup_pickup", got == SOUP),
                              ("dispenser_pickup", take), ("counter_pickup", pick),
                              ("onion_drop", drop & (h == ONION)), ("tomato_drop", drop & (h == TOMATO)),
                              ("dish_drop", drop & (h == DISH)), ("soup_drop", drop & (h == SOUP)),
                              ("counter_drop", drop), ("potting_onion", pour & (h == ONION)),
                              ("potting_tomato", pour & (h == TOMATO)), ("cooking_start", start),
                              ("soup_delivery", deliver)):
                events[name][i] = hit.astype(jnp.int32)

        pos, direction = self._move(state.pos, state.dir, actions)

        # Environment effects.
        if self.dynamics == "old":
            tick = jnp.where((obj == SOUP) & (tick < 0) & (soup.sum(-1) == L.MAX_INGREDIENTS), 0, tick)
        cooking = (obj == SOUP) & (tick >= 0) & (tick < self.cook_time(soup))
        tick = tick + cooking
        timestep = state.timestep + 1

        new_state = state.replace(pos=pos, dir=direction, held=held, held_soup=held_soup, obj=obj, soup=soup,
                                  tick=tick, timestep=timestep)
        info = {"shaped_reward": jnp.stack(shaped), "sparse_reward": jnp.stack(sparse),
                "done": timestep >= self.horizon,
                "events": {name: jnp.stack(v) for name, v in events.items()}}
        return new_state, sparse[0] + sparse[1], info

    def _delivery_reward(self, state: State, soup: jax.Array) -> jax.Array:
        o, t = soup[0], soup[1]
        value = jnp.where(state.all_orders[o, t], self._recipe_value[o, t], 0)
        return jnp.where(state.bonus_orders[o, t], self.layout.order_bonus * value, value).astype(jnp.float32)

    def _move(self, pos, direction, actions):
        is_move = actions < STAY
        step = self._directions[jnp.where(is_move, actions, 0)] * is_move[:, None]
        target = pos + step
        free = self._is_floor[target[:, 1] * self.width + target[:, 0]]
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
        from gamma_coop.overcooked.oai_format import state_to_oai_dict
        return state_to_oai_dict(self, state)

    def from_oai_dict(self, d: dict) -> State:
        """A State from overcooked_ai's state dict (1.1.0 or the 2019 legacy format)."""
        from gamma_coop.overcooked.oai_format import state_from_oai_dict
        return state_from_oai_dict(self, d)

    # ---------------------------------------------------------------------------------- observations
    def lossless_obs(self, state: State) -> jax.Array:
        """[2, W, H, 26] per-player grids, equal to overcooked_ai's `lossless_state_encoding`."""
        n = self.num_cells
        cells = jnp.arange(n)
        on_grid = state.obj
        in_pot = self._is_pot & (on_grid == SOUP)
        idle = state.tick < 0
        cooking_or_ready = in_pot & ~idle
        loose_soup = (on_grid == SOUP) & ~self._is_pot  # soups on counters count as done
        player_at = cells[None, :] == (state.pos[:, 1] * self.width + state.pos[:, 0])[:, None]  # [2, N]
        held_soup = (player_at * (state.held == SOUP)[:, None])  # [2, N]
        held_soup_ingredients = jnp.einsum("pn,pk->nk", held_soup, state.held_soup)

        def held_count(kind):
            return jnp.sum(player_at & (state.held == kind)[:, None], 0)

        soup_ingredients = state.soup * (on_grid == SOUP)[:, None]
        cook_left = self.cook_time(state.soup) - state.tick
        layers = jnp.stack([
            soup_ingredients[:, 0] * (in_pot & idle),
            soup_ingredients[:, 1] * (in_pot & idle),
            soup_ingredients[:, 0] * (cooking_or_ready | loose_soup) + held_soup_ingredients[:, 0],
            soup_ingredients[:, 1] * (cooking_or_ready | loose_soup) + held_soup_ingredients[:, 1],
            cook_left * cooking_or_ready,
            (cooking_or_ready & (cook_left <= 0)) | loose_soup | (held_soup.sum(0) > 0),
            (on_grid == DISH) + held_count(DISH),
            (on_grid == ONION) + held_count(ONION),
            (on_grid == TOMATO) + held_count(TOMATO),
            jnp.broadcast_to(self.horizon - state.timestep < URGENCY_STEPS, (n,)),
        ], -1).astype(self.obs_dtype)
        shared = jnp.concatenate([self._static_channels.astype(self.obs_dtype),
                                  layers.reshape(self.height, self.width, -1).transpose(1, 0, 2)], -1)

        orient = player_at[:, :, None] & (jnp.arange(4)[None, None, :] == state.dir[:, None, None])  # [2, N, 4]
        per_player = jnp.concatenate([player_at[:, :, None], orient], -1).astype(self.obs_dtype)  # [2, N, 5]
        per_player = per_player.reshape(2, self.height, self.width, 5).transpose(0, 2, 1, 3)  # [2, W, H, 5]

        def view(me):
            own, other = per_player[me], per_player[1 - me]
            return jnp.concatenate([own[..., :1], other[..., :1], own[..., 1:], other[..., 1:], shared], -1)

        return jnp.stack([view(0), view(1)])

    def featurized_obs(self, state: State) -> jax.Array:
        """[2, 96] float32 per-player features, equal to overcooked_ai's `featurize_state` (NO_COUNTERS_PARAMS)."""
        in_pot = self._is_pot & (state.obj == SOUP)
        idle = state.tick < 0
        cook_time = self.cook_time(state.soup)
        ready = in_pot & ~idle & (state.tick >= cook_time)
        cooking = in_pot & ~idle & ~ready
        full = in_pot & (~idle | (state.soup.sum(-1) >= L.MAX_INGREDIENTS))
        cook_left = jnp.where(in_pot & ~idle, jnp.maximum(0, cook_time - state.tick), 0)
        pot_info = jnp.stack([jnp.ones_like(in_pot), ~in_pot, full, cooking, ready],
                             -1).astype(jnp.float32)  # [N, 5]
        pot_info = jnp.concatenate([pot_info, (state.soup * in_pot[:, None]).astype(jnp.float32),
                                    cook_left[:, None].astype(jnp.float32)], -1)  # [N, 8]

        def block(p):
            xy = state.pos[p]
            cell = xy[1] * self.width + xy[0]
            closest = self._closest[cell, state.dir[p]]  # [6] cells or -1
            found = closest >= 0
            target = jnp.stack([closest % self.width, closest // self.width], -1)
            deltas = jnp.where(found[:, None], target - xy[None, :], 0).astype(jnp.float32)  # [6, 2]
            h = state.held[p]
            holding = lambda kind: (h == kind).astype(jnp.float32)
            delta = lambda j, kind=None: deltas[j] * (1.0 if kind is None else 1.0 - holding(kind))
            zero2 = jnp.zeros(2, jnp.float32)
            soup_counts = state.held_soup[p].astype(jnp.float32) * holding(SOUP)

            def pot(j):
                info = pot_info[jnp.maximum(closest[4 + j], 0)]
                return jnp.where(found[4 + j], jnp.concatenate([info, deltas[4 + j]]), 0.0)

            return jnp.concatenate([
                jax.nn.one_hot(state.dir[p], 4),
                jnp.stack([holding(ONION), holding(SOUP), holding(DISH), holding(TOMATO)]),
                delta(0, ONION), delta(1, TOMATO), delta(2, DISH),
                zero2, soup_counts,  # soups lie only on counters, which the planner never targets
                delta(3), zero2,     # serving cell; the closest empty counter is never found either
                pot(0), pot(1), self._walls[cell]])

        blocks = [block(0), block(1)]
        rel = (state.pos[1] - state.pos[0]).astype(jnp.float32)
        own_pos = state.pos.astype(jnp.float32)
        return jnp.stack([jnp.concatenate([blocks[0], blocks[1], rel, own_pos[0]]),
                          jnp.concatenate([blocks[1], blocks[0], -rel, own_pos[1]])])
