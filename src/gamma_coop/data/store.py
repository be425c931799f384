"""The trajectory store: start state + joint actions + rewards + metadata, many trajectories per file.

A trajectory is deterministic given its start state and joint actions, so states and observations are not
stored: `replay_states` regenerates them with one jitted `lax.scan`. A 400-step episode costs 800 bytes of
actions plus its start state. Files are `.npz` archives (zip, CRC-checked) written atomically; a header records
the schema version, and every array is checked on load so a truncated or altered file fails with one message.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import zipfile
import zlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.artifacts import atomic_write_bytes
from gamma_coop.overcooked.env import Overcooked
from gamma_coop.overcooked.state import State

SCHEMA_VERSION = 1
_STATE_FIELDS = [f.name for f in dataclasses.fields(State)]


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read; the message names the file and the problem."""


@dataclasses.dataclass
class Trajectory:
    layout: str
    dynamics: str
    start: State                 # unbatched start state
    actions: np.ndarray          # int8[T, 2]
    rewards: np.ndarray          # float32[T] sparse team reward of each step
    meta: dict = dataclasses.field(default_factory=dict)  # source, player_ids, split, anything JSON
    # bool[T, 2]: steps a player was not there (a study participant's browser gone), whose action is the server's
    # STAY and not the player's choice; None: every step was played. Learning leaves these steps out.
    absent: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.actions)

    def absent_mask(self) -> np.ndarray:
        return np.zeros((len(self), 2), bool) if self.absent is None else np.asarray(self.absent, bool)


def save_trajectories(path: str | Path, trajectories: list[Trajectory], extra: dict | None = None) -> Path:
    """Write trajectories to `path` (an .npz archive), atomically: a crash never leaves a half-written file."""
    path = Path(path)
    if not trajectories:
        raise ValueError("no trajectories to save")
    arrays: dict[str, np.ndarray] = {}
    groups: dict[tuple, list[int]] = {}
    for index, t in enumerate(trajectories):
        shapes = tuple(np.shape(getattr(t.start, f)) for f in _STATE_FIELDS)
        groups.setdefault((t.layout, shapes), []).append(index)
    group_of = np.zeros(len(trajectories), np.int32)
    row_of = np.zeros(len(trajectories), np.int32)
    for g, (key, members) in enumerate(groups.items()):
        for row, index in enumerate(members):
            group_of[index], row_of[index] = g, row
        for f in _STATE_FIELDS:
            arrays[f"start{g}.{f}"] = np.stack([np.asarray(getattr(trajectories[i].start, f)) for i in members])
    lengths = np.array([len(t) for t in trajectories], np.int64)
    arrays["actions"] = np.concatenate([np.asarray(t.actions, np.int8).reshape(-1, 2) for t in trajectories])
    arrays["rewards"] = np.concatenate([np.asarray(t.rewards, np.float32).reshape(-1) for t in trajectories])
    if any(t.absent is not None for t in trajectories):  # optional: files of fully played games do not carry it
        arrays["absent"] = np.concatenate([t.absent_mask().reshape(-1, 2) for t in trajectories])
    arrays["lengths"], arrays["group"], arrays["row"] = lengths, group_of, row_of
    header = {"schema_version": SCHEMA_VERSION, "count": len(trajectories), "groups": len(groups),
              "trajectories": [{"layout": t.layout, "dynamics": t.dynamics, **t.meta} for t in trajectories],
              **(extra or {})}
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_trajectories(path: str | Path) -> list[Trajectory]:
    """Every trajectory of a file written by `save_trajectories`. A file that is not one, truncated, or altered
    (sizes, actions, lengths, layouts, dynamics or start states that no game makes) is refused with one
    TrajectoryFileError naming the file and the problem."""
    path = Path(path)

    def fail(problem):
        raise TrajectoryFileError(f"{path}: {problem}")

    if not path.is_file():
        fail("no such trajectory file")
    unreadable = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError)
    try:
        archive = np.load(path, allow_pickle=False)
    except unreadable as err:
        fail(f"not a readable trajectory file, truncated or corrupt ({err.__class__.__name__}: {err})")
    if not isinstance(archive, np.lib.npyio.NpzFile):  # a .npy (one array) under another name
        fail("a single array (.npy), not a trajectory archive (.npz)")
    try:
        with archive:
            data = {k: archive[k] for k in archive.files}
    except unreadable as err:
        fail(f"not a readable trajectory file, truncated or corrupt ({err.__class__.__name__}: {err})")
    if "header" not in data:
        fail("no header: not a trajectory file")
    strays = [k for k, v in data.items() if not isinstance(v, np.ndarray)]
    if strays:
        fail(f"members that are not arrays: {strays[:3]}")
    try:
        header = json.loads(data["header"].tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        fail(f"corrupt header ({err})")
    if not isinstance(header, dict):
        fail(f"the header is a {type(header).__name__}, not an object")
    if header.get("schema_version") != SCHEMA_VERSION:
        fail(f"schema version {header.get('schema_version')} (this code reads version {SCHEMA_VERSION})")
    count, metas = header.get("count"), header.get("trajectories")
    if not isinstance(count, int) or isinstance(count, bool) or count < 1 or not isinstance(metas, list) \
            or len(metas) != count or not all(isinstance(m, dict) for m in metas):
        fail("the header's count and trajectory list are missing or do not match")
    arrays = {}
    for name, kind, ndim in (("actions", "i", 2), ("rewards", "f", 1), ("lengths", "i", 1), ("group", "i", 1),
                             ("row", "i", 1)):
        a = data.get(name)
        if a is None or a.dtype.kind not in (kind, "u" if kind == "i" else kind) or a.ndim != ndim:
            fail(f"array {name!r} missing or of the wrong kind (truncated or altered file)")
        arrays[name] = a
    lengths = arrays["lengths"]
    if len(lengths) != count or len(arrays["group"]) != count or len(arrays["row"]) != count or lengths.min() < 0:
        fail("lengths, groups or rows do not match the header, or a length is negative")
    if arrays["actions"].shape != (int(lengths.sum()), 2) or arrays["rewards"].shape != (int(lengths.sum()),):
        fail("array sizes do not match the header (truncated or altered file)")
    if np.any(arrays["actions"] < 0) or np.any(arrays["actions"] >= 6):
        fail("actions outside 0..5")
    if not np.all(np.isfinite(arrays["rewards"])):
        fail("rewards that are not finite")
    absent = data.get("absent")
    if absent is not None and (absent.dtype != bool or absent.shape != arrays["actions"].shape):
        fail("array 'absent' is not one bool pair per step (truncated or altered file)")
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    games: dict[tuple, Overcooked] = {}
    out = []
    for i, meta in enumerate(metas):
        layout, dynamics = meta.get("layout"), meta.get("dynamics")
        if not isinstance(layout, str) or dynamics not in ("old", "new"):
            fail(f"trajectory {i}: layout {layout!r} / dynamics {dynamics!r} are not a layout name and old | new")
        if (layout, dynamics) not in games:
            try:
                games[layout, dynamics] = Overcooked(layout, dynamics)
            except ValueError as err:  # LayoutError included: an unknown layout, or one these dynamics cannot play
                fail(f"trajectory {i}: {err}")
        g, r = int(arrays["group"][i]), int(arrays["row"][i])
        try:
            start = State(**{f: data[f"start{g}.{f}"][r] for f in _STATE_FIELDS})
        except (KeyError, IndexError) as err:
            fail(f"trajectory {i}: missing start-state array {err}")
        problems = games[layout, dynamics].state_problems(start)
        if problems:
            fail(f"trajectory {i}: its start state does not fit {layout}: {'; '.join(problems)}")
        meta = dict(meta)
        del meta["layout"], meta["dynamics"]
        out.append(Trajectory(layout=layout, dynamics=dynamics, start=start,
                              actions=arrays["actions"][offsets[i]:offsets[i + 1]],
                              rewards=arrays["rewards"][offsets[i]:offsets[i + 1]], meta=meta,
                              absent=None if absent is None else absent[offsets[i]:offsets[i + 1]]))
    return out


@functools.partial(jax.jit, static_argnums=0)
def replay_states(env: Overcooked, start: State, actions) -> tuple[State, jax.Array, dict]:
    """Replay joint actions [T, 2] from `start`: the T next states (stacked), rewards and infos."""
    def body(state, joint_action):
        state, reward, info = env.step(None, state, joint_action)
        return state, (state, reward, info)
    return jax.lax.scan(body, start, jnp.asarray(actions, jnp.int32))[1]


def replay_frames(env: Overcooked, start: State | None, actions, steps: int = 400,
                  seed: int = 0) -> tuple[list[State], float]:
    """Every state of an episode (the start included, as host arrays, for rendering) and its return: joint
    actions [T, 2] replayed from `start`, or, when start is None, `steps` steps of two uniformly random players
    from a reset with `seed`."""
    if start is None:
        start = env.reset(jax.random.PRNGKey(seed))
        actions = np.random.default_rng(seed).integers(0, 6, size=(steps, 2))
    states, rewards, _ = replay_states(env, start, actions)
    host = jax.tree.map(np.asarray, states)
    frames = [start] + [jax.tree.map(lambda a, i=i: a[i], host) for i in range(len(actions))]
    return frames, float(np.asarray(rewards).sum())
