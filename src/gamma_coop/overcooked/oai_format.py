"""Conversion between our `State` and overcooked_ai's `OvercookedState.to_dict()` format (plain Python).

The 2019 human data uses an older dict format (objects keyed by "x,y", soups as ['onion', n, t]); it is read by
`state_from_oai_dict` too, so one function accepts every state a user is likely to have.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from gamma_coop.overcooked import layouts as L, state as E

if TYPE_CHECKING:  # the game itself imports this module
    from gamma_coop.overcooked.env import Overcooked

_DIRECTION_INDEX = {tuple(d): i for i, d in enumerate(L.DIRECTIONS.tolist())}
_OBJECT_CODE = {"onion": E.ONION, "tomato": E.TOMATO, "dish": E.DISH, "soup": E.SOUP}


class StateFormatError(ValueError):
    """A state dict that does not describe a valid state of this layout."""


def _soup_from_dict(d: dict, cook_time: np.ndarray) -> tuple[int, int, int]:
    """(onions, tomatoes, tick) of a soup dict, new or legacy format."""
    if "state" in d:  # legacy: [ingredient, count, time]; time 0 = idle, counting from 1 once cooking
        ingredient, count, time = d["state"]
        onions, tomatoes = (count, 0) if ingredient == "onion" else (0, count)
        if time == 0:
            return onions, tomatoes, -1
        # overcooked_ai reads a legacy soup with time >= 20 as finished (tick = cook time)
        return onions, tomatoes, int(cook_time[onions, tomatoes]) if time >= 20 else int(time)
    names = [i["name"] for i in d.get("_ingredients", [])]
    onions, tomatoes = names.count("onion"), names.count("tomato")
    tick = int(d.get("cooking_tick", d.get("_cooking_tick", -1)))
    # a tick past the cook time: overcooked-ai accepts such a dict (play never makes one); read it as finished,
    # as the legacy dicts are, so the soup is ready and its observation says 0 ticks left
    return onions, tomatoes, min(tick, int(cook_time[onions, tomatoes]))


def state_from_oai_dict(env: "Overcooked", d: dict) -> E.State:
    """Build a State from an overcooked_ai state dict (1.1.0 `to_dict()` or the 2019 legacy format)."""
    return E.State(**{k: jnp.asarray(v) for k, v in numpy_state_from_oai_dict(env, d).items()})


def numpy_state_from_oai_dict(env: "Overcooked", d: dict) -> dict[str, np.ndarray]:
    """The fields of `state_from_oai_dict` as numpy arrays (cheap to build in bulk)."""
    layout = env.layout
    n = env.num_cells
    try:
        players = d["players"]
        if len(players) != 2:
            raise StateFormatError(f"expected 2 players, got {len(players)}")
        pos = np.array([tuple(p["position"]) for p in players], np.int32)
        direction = np.array([_DIRECTION_INDEX[tuple(p["orientation"])] for p in players], np.int32)
        held = np.zeros(2, np.int32)
        held_soup = np.zeros((2, 2), np.int32)
        for i, p in enumerate(players):
            h = p.get("held_object")
            if h:
                held[i] = _OBJECT_CODE[h["name"]]
                if h["name"] == "soup":
                    held_soup[i] = _soup_from_dict(h, layout.recipe_time)[:2]
        obj = np.zeros(n, np.int32)
        soup = np.zeros((n, 2), np.int32)
        tick = np.full(n, -1, np.int32)
        objects = d.get("objects", [])
        objects = objects.values() if isinstance(objects, dict) else objects
        for o in objects:
            x, y = o["position"]
            if not (0 <= x < env.width and 0 <= y < env.height) or layout.terrain[y, x] == L.FLOOR:
                raise StateFormatError(f"object {o['name']} at {(x, y)} is not on a counter or pot")
            c = x * env.height + y
            obj[c] = _OBJECT_CODE[o["name"]]
            if o["name"] == "soup":
                onions, tomatoes, tick[c] = _soup_from_dict(o, layout.recipe_time)
                soup[c] = onions, tomatoes
                if layout.terrain[y, x] != L.POT:
                    tick[c] = layout.recipe_time[onions, tomatoes]
        for i in range(2):
            x, y = pos[i]
            if not (0 <= x < env.width and 0 <= y < env.height) or layout.terrain[y, x] != L.FLOOR:
                raise StateFormatError(f"player {i} at {(int(x), int(y))} is not on a floor cell")
        if (pos[0] == pos[1]).all():
            raise StateFormatError("both players on the same cell")

        def orders(key, default):
            listed = d.get(key)
            if listed is None or (key == "all_orders" and not listed):  # overcooked_ai: [] = every recipe
                return default if listed is None else np.asarray(
                    [[1 <= o + t <= L.MAX_INGREDIENTS for t in range(4)] for o in range(4)])
            table = np.zeros((4, 4), bool)
            for order in listed:
                ingredients = list(order["ingredients"])
                table[ingredients.count("onion"), ingredients.count("tomato")] = True
            return table

        all_orders = orders("all_orders", layout.all_orders)
        bonus_orders = orders("bonus_orders", layout.bonus_orders)
    except StateFormatError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise StateFormatError(f"malformed state dict ({err.__class__.__name__}: {err})") from None
    return dict(pos=pos, dir=direction, held=held, held_soup=held_soup, obj=obj, soup=soup, tick=tick,
                timestep=np.asarray(int(d.get("timestep", 0)), np.int32), all_orders=all_orders,
                bonus_orders=bonus_orders)


def _soup_dict(position, onions: int, tomatoes: int, tick: int, cook_time: int) -> dict:
    ingredients = [{"name": "onion", "position": position}] * onions + \
                  [{"name": "tomato", "position": position}] * tomatoes
    idle = tick < 0
    ready = not idle and tick >= cook_time
    return {"name": "soup", "position": position, "_ingredients": [dict(i) for i in ingredients],
            "cooking_tick": tick, "is_cooking": not idle and not ready, "is_ready": ready, "is_idle": idle,
            "cook_time": -1 if idle else cook_time, "_cooking_tick": tick}


def _orders_list(table) -> list[dict]:
    table = np.asarray(table)
    listed = [(o, t) for o, t in L.RECIPES if table[o, t]]
    # overcooked_ai sorts recipes by their integer encoding (mixed recipes after pure ones)
    def key(r):
        o, t = r
        code = o + 4 * t
        return (16 * code if o and t else 0) + code
    return [{"ingredients": tuple(sorted(["onion"] * o + ["tomato"] * t))} for o, t in sorted(listed, key=key)]


def state_to_oai_dict(env: "Overcooked", state: E.State) -> dict:
    """The overcooked_ai 1.1.0 `OvercookedState.to_dict()` of a single (unbatched) state."""
    s = {k: np.asarray(v) for k, v in vars(state).items()}
    recipe_time = env.layout.recipe_time
    players = []
    for i in range(2):
        position = tuple(int(v) for v in s["pos"][i])
        h = int(s["held"][i])
        held = None
        if h == E.SOUP:
            o, t = (int(v) for v in s["held_soup"][i])
            held = _soup_dict(position, o, t, int(recipe_time[o, t]), int(recipe_time[o, t]))
        elif h != E.NOTHING:
            held = {"name": E.OBJECT_NAMES[h], "position": position}
        players.append({"position": position, "orientation": tuple(int(v) for v in L.DIRECTIONS[s["dir"][i]]),
                        "held_object": held})
    objects = []
    for c in np.nonzero(s["obj"])[0]:
        position = (int(c // env.height), int(c % env.height))
        code = int(s["obj"][c])
        if code == E.SOUP:
            o, t = (int(v) for v in s["soup"][c])
            objects.append(_soup_dict(position, o, t, int(s["tick"][c]), int(recipe_time[o, t])))
        else:
            objects.append({"name": E.OBJECT_NAMES[code], "position": position})
    return {"players": players, "objects": objects, "bonus_orders": _orders_list(s["bonus_orders"]),
            "all_orders": _orders_list(s["all_orders"]), "timestep": int(s["timestep"])}
