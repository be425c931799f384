"""Pictures of states: a text grid for terminals and error messages, RGB frames, and episode GIFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from gamma_coop.overcooked import env as E
from gamma_coop.overcooked import layouts as L

_TERRAIN_TEXT = {L.FLOOR: " ", L.POT: "P", L.COUNTER: "X", L.ONION_DISPENSER: "O", L.TOMATO_DISPENSER: "T",
                 L.DISH_DISPENSER: "D", L.SERVING: "S"}
_OBJECT_TEXT = {E.ONION: "o", E.TOMATO: "t", E.DISH: "d", E.SOUP: "s"}
_ARROWS = "^v><"


def _host(state):
    return {k: np.asarray(v) for k, v in vars(state).items()}


def render_text(env: E.Overcooked, state) -> str:
    """One line per grid row, two characters per cell: terrain or player arrow, then what lies or is held there.
    Pots show their soup as onions/tomatoes and the tick below the grid."""
    s = _host(state)
    width = env.width
    rows = []
    for y in range(env.height):
        line = []
        for x in range(width):
            c = x * env.height + y
            first, second = _TERRAIN_TEXT[int(env.layout.terrain[y, x])], " "
            for p in range(2):
                if tuple(s["pos"][p]) == (x, y):
                    first = _ARROWS[int(s["dir"][p])]
                    second = _OBJECT_TEXT.get(int(s["held"][p]), str(p))
            if s["obj"][c]:
                second = _OBJECT_TEXT[int(s["obj"][c])]
            line.append(first + second)
        rows.append("".join(line))
    pots = []
    for c in np.nonzero(s["obj"] == E.SOUP)[0]:
        if env.layout.terrain.reshape(-1)[c] == L.POT:
            o, t = s["soup"][c]
            tick = int(s["tick"][c])
            pots.append(f"pot({c // env.height},{c % env.height}): {o} onion {t} tomato, "
                        + ("idle" if tick < 0 else f"tick {tick}/{env.layout.recipe_time[o, t]}"))
    rows.append(f"t={int(s['timestep'])}" + ("  " + "; ".join(pots) if pots else ""))
    return "\n".join(rows)


_COLORS = {L.FLOOR: (228, 220, 200), L.COUNTER: (150, 110, 70), L.POT: (60, 60, 60),
           L.ONION_DISPENSER: (220, 200, 120), L.TOMATO_DISPENSER: (220, 90, 80), L.DISH_DISPENSER: (200, 200, 210),
           L.SERVING: (120, 180, 120)}
_OBJECT_COLORS = {E.ONION: (240, 220, 90), E.TOMATO: (230, 60, 50), E.DISH: (250, 250, 250),
                  E.SOUP: (230, 150, 40)}
_PLAYER_COLORS = ((60, 110, 220), (40, 170, 90))


def render_rgb(env: E.Overcooked, state, tile: int = 32) -> np.ndarray:
    """uint8[H*tile, W*tile, 3] picture of one state."""
    s = _host(state)
    image = Image.new("RGB", (env.width * tile, env.height * tile))
    draw = ImageDraw.Draw(image)
    for y in range(env.height):
        for x in range(env.width):
            box = [x * tile, y * tile, (x + 1) * tile - 1, (y + 1) * tile - 1]
            terrain = int(env.layout.terrain[y, x])
            draw.rectangle(box, fill=_COLORS[terrain], outline=(90, 80, 70))
            if terrain in (L.ONION_DISPENSER, L.TOMATO_DISPENSER, L.DISH_DISPENSER):
                kind = {L.ONION_DISPENSER: E.ONION, L.TOMATO_DISPENSER: E.TOMATO, L.DISH_DISPENSER: E.DISH}[terrain]
                _draw_object(draw, kind, x, y, tile, small=True)
            c = x * env.height + y
            if s["obj"][c]:
                _draw_object(draw, int(s["obj"][c]), x, y, tile)
                if s["obj"][c] == E.SOUP and terrain == L.POT:
                    o, t = (int(v) for v in s["soup"][c])
                    tick = int(s["tick"][c])
                    label = f"{o}o{t}t" if tick < 0 else f"{tick}/{env.layout.recipe_time[o, t]}"
                    draw.text((box[0] + 2, box[1] + 1), label, fill=(255, 255, 255))
    for p in range(2):
        x, y = (int(v) for v in s["pos"][p])
        cx, cy = x * tile + tile // 2, y * tile + tile // 2
        r = tile // 3
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=_PLAYER_COLORS[p])
        dx, dy = L.DIRECTIONS[int(s["dir"][p])]
        draw.line([cx, cy, cx + dx * r * 1.4, cy + dy * r * 1.4], fill=(20, 20, 20), width=3)
        if s["held"][p]:
            _draw_object(draw, int(s["held"][p]), x, y, tile, small=True, offset=(dx, dy))
    draw.text((2, 2), f"t={int(s['timestep'])}", fill=(255, 255, 255))
    return np.asarray(image)


def _draw_object(draw, kind, x, y, tile, small=False, offset=(0, 0)):
    r = tile // (5 if small else 4)
    cx = x * tile + tile // 2 + offset[0] * tile // 4
    cy = y * tile + tile // 2 + offset[1] * tile // 4
    draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=_OBJECT_COLORS[kind], outline=(30, 30, 30))


def write_gif(env: E.Overcooked, states: list, path: str | Path, fps: int = 7, tile: int = 32) -> Path:
    """Write a GIF of a list of unbatched states (0.15 s a step at the default 7 frames a second)."""
    import imageio.v2 as imageio
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [render_rgb(env, s, tile) for s in states]
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    return path
