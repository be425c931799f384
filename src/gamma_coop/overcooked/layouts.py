"""Layouts in overcooked_ai's `.layout` format, parsed into static numpy tables.

A layout file is a Python dict literal: a `grid` string (rows of `X P O T D S`, blanks for floor and the
digits 1, 2 for the players' starts) plus order and recipe settings. Everything the jitted step needs that
depends only on the layout (terrain codes, recipe values and cook times, motion-planner distance tables for
the featurized observation) is computed here once, in numpy.
"""

from __future__ import annotations

import ast
import math
import re
import dataclasses
import functools
import itertools
from collections import deque
from importlib import resources
from pathlib import Path

import numpy as np

# Terrain codes, in the order the lossless encoding lists the terrain channels (after FLOOR).
FLOOR, POT, COUNTER, ONION_DISPENSER, TOMATO_DISPENSER, DISH_DISPENSER, SERVING = range(7)
TERRAIN_CHARS = {" ": FLOOR, "P": POT, "X": COUNTER, "O": ONION_DISPENSER, "T": TOMATO_DISPENSER,
                 "D": DISH_DISPENSER, "S": SERVING}

# Directions in action-index order N, S, E, W; (dx, dy) with y growing downwards.
DIRECTIONS = np.array([(0, -1), (0, 1), (1, 0), (-1, 0)], dtype=np.int32)

MAX_INGREDIENTS = 3
# Every soup is a pair (onions, tomatoes) with 1..3 ingredients; recipe tables are indexed [onions, tomatoes].
RECIPES = [(o, t) for o in range(MAX_INGREDIENTS + 1) for t in range(MAX_INGREDIENTS + 1)
           if 1 <= o + t <= MAX_INGREDIENTS]

BASE_REW_SHAPING_PARAMS = {"PLACEMENT_IN_POT_REW": 3, "DISH_PICKUP_REWARD": 3, "SOUP_PICKUP_REWARD": 5,
                           "DISH_DISP_DISTANCE_REW": 0, "POT_DISTANCE_REW": 0, "SOUP_DISTANCE_REW": 0}

# Names used by the 2019 human data and by the paper, mapped to the layout files that hold them.
ALIASES = {"random0": "forced_coordination", "random3": "counter_circuit_o_1order",
           "counter_circuit_paper": "counter_circuit_o_1order"}

# The five classic layouts of Carroll et al. (2019) plus the paper's own; their grids default to the old dynamics.
PAPER_LAYOUTS = ("cramped_room", "asymmetric_advantages", "coordination_ring", "forced_coordination",
                 "counter_circuit_o_1order", "multi_strategy_counter")

_KNOWN_KEYS = {"grid", "start_bonus_orders", "start_all_orders", "rew_shaping_params", "recipe_values",
               "recipe_times", "onion_value", "tomato_value", "onion_time", "tomato_time", "cook_time",
               "delivery_reward", "start_state", "num_items_for_soup", "order_bonus", "max_num_ingredients",
               "dynamics"}


class LayoutError(ValueError):
    """A layout file that cannot be used; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    name: str
    source: str
    grid: tuple[str, ...]              # rows with the player digits replaced by floor
    terrain: np.ndarray                # int32[H, W] terrain codes
    start_positions: np.ndarray        # int32[players, 2] (x, y) of players 1, 2, ...
    all_orders: np.ndarray             # bool[4, 4] recipes that are orders
    bonus_orders: np.ndarray           # bool[4, 4] recipes worth order_bonus x their value
    recipe_value: np.ndarray           # int32[4, 4] base value of each recipe
    recipe_time: np.ndarray            # int32[4, 4] cook time of each recipe
    order_bonus: float
    shaping: dict
    start_state: dict | None           # an OvercookedState.to_dict() the layout starts from, if it sets one
    spec: dict                         # the file's dict, as read
    default_dynamics: str = "new"      # the file's "dynamics", else "old" on the grid of a paper layout

    @property
    def num_players(self) -> int:
        return len(self.start_positions)

    @property
    def width(self) -> int:
        return self.terrain.shape[1]

    @property
    def height(self) -> int:
        return self.terrain.shape[0]

    def cells(self, code: int) -> list[tuple[int, int]]:
        """(x, y) of every cell with this terrain code, in overcooked_ai's order (row by row)."""
        ys, xs = np.nonzero(self.terrain == code)
        return [(int(x), int(y)) for y, x in zip(ys, xs)]

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, {self.width}x{self.height})"


def layout_names() -> list[str]:
    """Every layout shipped with the package."""
    folder = resources.files("gamma_coop.overcooked") / "layouts"
    return sorted(p.name[: -len(".layout")] for p in folder.iterdir() if p.name.endswith(".layout"))


def load_layout(name_or_path: str | Path) -> Layout:
    """Load a shipped layout by name (aliases such as `random0` allowed) or any `.layout` file by path."""
    text_name = str(name_or_path)
    path = Path(text_name)
    if path.suffix == ".layout" or path.exists() or "/" in text_name:
        if not path.is_file():
            raise LayoutError(f"{text_name}: no such layout file")
        return parse_layout(path.read_text(), name=path.stem, source=str(path))
    name = ALIASES.get(text_name, text_name)
    resource = resources.files("gamma_coop.overcooked") / "layouts" / f"{name}.layout"
    if not resource.is_file():
        raise LayoutError(f"unknown layout {text_name!r}; known layouts: {', '.join(layout_names())} "
                          f"(aliases: {', '.join(ALIASES)}), or pass a path to a .layout file")
    return parse_layout(resource.read_text(), name=name, source=f"<package>/{name}.layout")


def parse_layout(text: str, name: str = "custom", source: str = "<string>") -> Layout:
    def fail(problem: str):
        raise LayoutError(f"{source}: {problem}")

    try:
        # order_bonus may be written float('inf') (tutorial_3); everything else is a plain literal
        spec = ast.literal_eval(re.sub(r"float\(\s*['\"]inf['\"]\s*\)", "1e999", text))
    except (SyntaxError, ValueError, TypeError, MemoryError, RecursionError) as err:
        fail(f"not a Python dict literal ({err.__class__.__name__}: {err})")
    if not isinstance(spec, dict):
        fail("the file must hold one dict literal")
    unknown = set(spec) - _KNOWN_KEYS
    if unknown:
        fail(f"unknown keys {sorted(unknown)}")
    if not isinstance(spec.get("grid"), str):
        fail("missing 'grid' string")
    if spec.get("num_items_for_soup", 3) != 3 or spec.get("max_num_ingredients", 3) != 3:
        fail("only soups of at most 3 ingredients are supported")

    rows = [row.strip() for row in spec["grid"].strip("\n").split("\n")]
    if not rows or any(len(row) != len(rows[0]) for row in rows):
        fail(f"grid rows have different lengths: {[len(r) for r in rows]}")
    terrain = np.zeros((len(rows), len(rows[0])), dtype=np.int32)
    starts: dict[int, tuple[int, int]] = {}
    for y, row in enumerate(rows):
        for x, char in enumerate(row):
            if char.isdigit():
                if int(char) in starts:
                    fail(f"player {char} appears twice in the grid")
                starts[int(char)] = (x, y)
                char = " "
            if char not in TERRAIN_CHARS:
                fail(f"unknown grid character {char!r} at (x={x}, y={y}); allowed: X P O T D S, space, 1, 2")
            terrain[y, x] = TERRAIN_CHARS[char]
    if not starts or sorted(starts) != list(range(1, len(starts) + 1)):
        fail(f"the grid must number its players 1, 2, ... (found {sorted(starts) or 'none'})")
    height, width = terrain.shape
    for y, x in zip(*np.nonzero(terrain == FLOOR)):
        if x in (0, width - 1) or y in (0, height - 1):
            fail(f"floor cell at the grid's edge (x={x}, y={y}); the grid must be walled in")

    def recipe_of(order, key):
        ingredients = order.get("ingredients") if isinstance(order, dict) else None
        if not isinstance(ingredients, (list, tuple)) or not 1 <= len(ingredients) <= MAX_INGREDIENTS \
                or any(i not in ("onion", "tomato") for i in ingredients):
            fail(f"{key}: {order!r} is not a recipe of 1-3 'onion'/'tomato' ingredients")
        return ingredients.count("onion"), ingredients.count("tomato")

    def recipe_list(key):
        value = spec.get(key) or []
        if not isinstance(value, (list, tuple)):
            fail(f"'{key}' must be a list of recipes")
        return [recipe_of(order, key) for order in value]

    orders = recipe_list("start_all_orders")
    bonus = recipe_list("start_bonus_orders")
    if len(set(orders)) != len(orders) or len(set(bonus)) != len(bonus):
        fail("orders must not repeat")
    all_orders = np.zeros((4, 4), bool)
    for o, t in orders or RECIPES:  # no orders listed means every recipe is an order
        all_orders[o, t] = True
    bonus_orders = np.zeros((4, 4), bool)
    for o, t in bonus:
        if not all_orders[o, t]:
            fail(f"bonus order {(o, t)} (onions, tomatoes) is not one of the orders")
        bonus_orders[o, t] = True

    value, time = _recipe_tables(spec, orders, fail)
    shaping = spec.get("rew_shaping_params") or BASE_REW_SHAPING_PARAMS
    if not isinstance(shaping, dict) or not all(_is_number(shaping.get(k), limit=REWARD_LIMIT) for k in
                                                ("PLACEMENT_IN_POT_REW", "DISH_PICKUP_REWARD", "SOUP_PICKUP_REWARD")):
        fail("'rew_shaping_params' must be None or a dict with PLACEMENT_IN_POT_REW, DISH_PICKUP_REWARD, "
             f"SOUP_PICKUP_REWARD, each a number of size at most {REWARD_LIMIT:g}")
    order_bonus = spec.get("order_bonus", 2)
    if not (_is_number(order_bonus, limit=REWARD_LIMIT) or order_bonus == float("inf")):
        fail(f"'order_bonus' must be a number (or float('inf')), not {order_bonus!r}")
    start_state = spec.get("start_state")
    if start_state is not None and not isinstance(start_state, dict):
        fail("'start_state' must be a state dict")
    dynamics = spec.get("dynamics", "old" if tuple(rows) in _paper_grids() else "new")
    if dynamics not in ("old", "new"):
        fail(f"'dynamics' must be 'old' or 'new', not {dynamics!r}")
    return Layout(name=name, source=source, grid=tuple("".join(" " if c.isdigit() else c for c in r) for r in rows),
                  terrain=terrain, start_positions=np.array([starts[k] for k in sorted(starts)], dtype=np.int32),
                  all_orders=all_orders, bonus_orders=bonus_orders, recipe_value=value, recipe_time=time,
                  order_bonus=order_bonus, shaping=dict(shaping), start_state=start_state,
                  spec=spec, default_dynamics=dynamics)


@functools.lru_cache(maxsize=1)
def _paper_grids() -> frozenset[tuple[str, ...]]:
    """The grids of the paper's six layouts: they play the old dynamics under any name, as copies of their file
    (the 2019 data and the paper used the old dynamics; a file's "dynamics" key overrides this)."""
    folder = resources.files("gamma_coop.overcooked") / "layouts"
    return frozenset(tuple(row.strip() for row in ast.literal_eval((folder / f"{name}.layout").read_text())["grid"]
                           .strip("\n").split("\n")) for name in PAPER_LAYOUTS)


REWARD_LIMIT = 1e6          # rewards and shaping in a layout file: beyond this, a typo (and int32 overflows)
COOK_TIME_LIMIT = 100_000   # ticks


def _is_number(x, limit: float, integer: bool = False) -> bool:
    """A finite int (or float, unless `integer`) of size at most `limit`; bools are not numbers here."""
    kinds = int if integer else (int, float)
    return isinstance(x, kinds) and not isinstance(x, bool) and math.isfinite(x) and abs(x) <= limit


def _recipe_tables(spec: dict, orders: list, fail) -> tuple[np.ndarray, np.ndarray]:
    """Value and cook time of every recipe, by overcooked_ai's precedence rules (Recipe.value / Recipe.time)."""
    for a, b in (("onion_time", "tomato_time"), ("onion_value", "tomato_value")):
        if (a in spec) != (b in spec):
            fail(f"'{a}' and '{b}' must be given together")
    for a, b in (("tomato_value", "delivery_reward"), ("tomato_value", "recipe_values"),
                 ("recipe_values", "delivery_reward"), ("tomato_time", "cook_time"),
                 ("tomato_time", "recipe_times"), ("recipe_times", "cook_time")):
        if a in spec and b in spec:
            fail(f"'{a}' and '{b}' cannot both be given")
    for key in ("delivery_reward", "onion_value", "tomato_value", "cook_time", "onion_time", "tomato_time"):
        if key in spec and (isinstance(spec[key], bool) or not isinstance(spec[key], (int, float))):
            fail(f"'{key}' must be a number, got {spec[key]!r}")  # before any arithmetic with it; sizes below
    mappings = {}
    for key in ("recipe_values", "recipe_times"):
        if key in spec:
            if not orders or not isinstance(spec[key], (list, tuple)) or len(spec[key]) != len(orders):
                fail(f"'{key}' needs one entry per order in 'start_all_orders'")
            mappings[key] = dict(zip(orders, spec[key]))

    value = np.zeros((4, 4), np.int32)
    time = np.zeros((4, 4), np.int32)
    for o, t in RECIPES:
        if spec.get("delivery_reward"):
            v = spec["delivery_reward"]
        elif (o, t) in mappings.get("recipe_values", {}):
            v = mappings["recipe_values"][(o, t)]
        elif spec.get("onion_value") and spec.get("tomato_value"):
            v = spec["onion_value"] * o + spec["tomato_value"] * t
        else:
            v = 20
        if spec.get("cook_time"):
            c = spec["cook_time"]
        elif (o, t) in mappings.get("recipe_times", {}):
            c = mappings["recipe_times"][(o, t)]
        elif spec.get("onion_time") and spec.get("tomato_time"):
            c = spec["onion_time"] * o + spec["tomato_time"] * t
        else:
            c = 20
        if not _is_number(v, limit=REWARD_LIMIT) or not _is_number(c, limit=COOK_TIME_LIMIT, integer=True) or c < 0:
            fail(f"recipe {(o, t)}: value {v!r} / cook time {c!r} are not valid numbers (a value of size at most "
                 f"{REWARD_LIMIT:g}, a cook time of 0..{COOK_TIME_LIMIT} ticks)")
        value[o, t], time[o, t] = v, c
    return value, time


# --- Motion-planner tables for the featurized observation -------------------------------------------------

def planner_tables(layout: Layout) -> dict[str, np.ndarray]:
    """For every (floor cell, orientation): the feature location overcooked_ai's motion planner picks.

    `featurize_state` asks `min_cost_to_feature` (with NO_COUNTERS_PARAMS) for the closest onion/tomato/dish
    dispenser, serving cell and pots. The cost is a shortest path over (position, orientation) states, ties go
    to the first feature in row-major order, and counters are never valid goals, so every answer depends only
    on the layout and on the player's position and orientation: it is a table lookup in the jitted code.
    Returns int32[H, W, 4, 2] tables, indexed [y, x, orientation], of the chosen cell's (x, y), or -1.
    """
    height, width = layout.terrain.shape
    n = height * width
    floor = layout.terrain == FLOOR
    dist = _orientation_state_distances(floor)  # [n*4, n*4]

    def goal_states(cell):
        gx, gy = cell
        states = []
        for d, (dx, dy) in enumerate(DIRECTIONS):
            ax, ay = gx + dx, gy + dy
            if 0 <= ax < width and 0 <= ay < height and floor[ay, ax]:
                facing = [1, 0, 3, 2][d]  # the adjacent player faces back towards the feature
                states.append((ay * width + ax) * 4 + facing)
        return states

    def cost_to(cells):
        """[n*4, len(cells)] cost to reach any goal of each cell (inf when none or unreachable)."""
        cost = np.full((n * 4, len(cells)), np.inf)
        for j, cell in enumerate(cells):
            goals = goal_states(cell)
            if goals:
                cost[:, j] = dist[:, goals].min(axis=1)
        return cost

    def closest(cells, exclude=None):
        out = np.full((n * 4,), -1, np.int32)
        if not cells:
            return out
        cost = cost_to(cells)
        if exclude is not None:
            index = {c[1] * width + c[0]: j for j, c in enumerate(cells)}
            for s in range(n * 4):
                if exclude[s] >= 0:
                    cost[s, index[exclude[s]]] = np.inf
        best = cost.argmin(axis=1)  # first minimum = overcooked_ai's tie-break
        ok = np.isfinite(cost[np.arange(n * 4), best])
        flat = np.array([c[1] * width + c[0] for c in cells])
        out[ok] = flat[best[ok]]
        return out

    def as_xy(cell_table):
        xy = np.stack([cell_table % width, cell_table // width], -1)
        return np.where(cell_table[:, None] >= 0, xy, -1).reshape(height, width, 4, 2).astype(np.int32)

    tables = {name: as_xy(closest(layout.cells(code)))
              for name, code in (("onion", ONION_DISPENSER), ("tomato", TOMATO_DISPENSER),
                                 ("dish", DISH_DISPENSER), ("serving", SERVING))}
    pots = layout.cells(POT)
    first = closest(pots)
    tables["pot0"] = as_xy(first)
    tables["pot1"] = as_xy(closest(pots, exclude=first))
    return tables


def _orientation_state_distances(floor: np.ndarray) -> np.ndarray:
    """All-pairs BFS distances over (cell, orientation) states: a move action turns and, onto floor, moves."""
    height, width = floor.shape
    n = height * width
    succ = [[] for _ in range(n * 4)]
    for y, x in itertools.product(range(height), range(width)):
        if not floor[y, x]:
            continue
        for o in range(4):
            for d, (dx, dy) in enumerate(DIRECTIONS):
                nx, ny = x + dx, y + dy
                cell = ny * width + nx if floor[ny, nx] else y * width + x
                succ[(y * width + x) * 4 + o].append(cell * 4 + d)
    dist = np.full((n * 4, n * 4), np.inf)
    for start in range(n * 4):
        if not succ[start]:
            continue
        dist[start, start] = 0
        queue = deque([start])
        while queue:
            s = queue.popleft()
            for t in succ[s]:
                if dist[start, t] == np.inf:
                    dist[start, t] = dist[start, s] + 1
                    queue.append(t)
    return dist


def check_layout(name: str) -> str:
    """A known layout's name (aliases resolved). Study layouts are names, never paths."""
    name = ALIASES.get(name, name)
    if name not in layout_names():
        raise ValueError(f"unknown layout {name!r}; study layouts are names of shipped layouts "
                         f"(see `gamma layouts`)")
    return name
