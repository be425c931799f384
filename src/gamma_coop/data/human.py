"""The 2019 human-human trials of Carroll et al., shipped in the sdist of `overcooked-ai==1.1.0`.

`clean_{train,test}_trials.pickle` are pandas DataFrames with one row per transition; a trial is one
(layout_name, workerid_num) group. States are Python-literal strings in the legacy dict format and joint
actions strings like "[[0, -1], 'INTERACT']". The trials were played under the OLD dynamics.
"""

from __future__ import annotations

import ast
import json
import dataclasses
import functools
import importlib.util
from pathlib import Path

import numpy as np

from gamma_coop.overcooked import layouts as L
from gamma_coop.overcooked.state import INTERACT, STAY
from gamma_coop.overcooked.env import Overcooked
from gamma_coop.overcooked.oai_format import StateFormatError

SPLITS = ("train", "test")
_MOVES = {tuple(d): i for i, d in enumerate(L.DIRECTIONS.tolist())}


class HumanDataError(ValueError):
    """A malformed row of the human data; the message names the trial and the row."""


@dataclasses.dataclass
class HumanTrial:
    layout: str            # our layout name (random0 -> forced_coordination, ...)
    data_layout: str       # the name in the data
    worker: int
    split: str
    states: list[dict]     # recorded state before each step (legacy dicts)
    next_states: list[dict]
    actions: np.ndarray    # int8[T, 2]
    rewards: np.ndarray    # float32[T], sparse reward of each step (20 per soup)


def human_data_dir() -> Path:
    """The folder of the pickles inside the installed overcooked-ai package (found without importing it)."""
    spec = importlib.util.find_spec("overcooked_ai_py")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("the 2019 human data comes with overcooked-ai==1.1.0: "
                                "pip install 'gamma-coop[data]' (or: pip install overcooked-ai==1.1.0 pandas)")
    return Path(list(spec.submodule_search_locations)[0]) / "data" / "human_data"


def parse_literal(text: str):
    """A Python-literal dict of the data. The strings use only quotes, True/False/None, numbers and lists,
    so the JSON parser reads them ~20x faster than `ast.literal_eval`, which stays the fallback."""
    try:
        return json.loads(text.replace("'", '"').replace("True", "true").replace("False", "false")
                          .replace("None", "null"))
    except ValueError:
        return ast.literal_eval(text)


@functools.lru_cache(maxsize=None)
def parse_joint_action(text: str) -> tuple[int, int]:
    value = parse_literal(text)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"joint action {text!r} is not a pair")
    out = []
    for a in value:
        if isinstance(a, str) and a.upper() == "INTERACT":
            out.append(INTERACT)
        elif isinstance(a, (list, tuple)) and tuple(a) == (0, 0):
            out.append(STAY)
        elif isinstance(a, (list, tuple)) and tuple(a) in _MOVES:
            out.append(_MOVES[tuple(a)])
        else:
            raise ValueError(f"unknown action {a!r} in {text!r}")
    return out[0], out[1]


def load_human_trials(split: str, path: str | Path | None = None) -> list[HumanTrial]:
    """All trials of one split, rows in game order (parsed once per process; treat them as read-only)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, not {split!r}")
    path = Path(path) if path else human_data_dir() / f"clean_{split}_trials.pickle"
    return list(_load_human_trials(split, path.resolve(), path.stat().st_mtime_ns))


@functools.lru_cache(maxsize=4)
def _load_human_trials(split: str, path: Path, mtime_ns: int) -> tuple[HumanTrial, ...]:
    import pandas as pd

    frame = pd.read_pickle(path)
    missing = {"layout_name", "workerid_num", "state", "next_state", "joint_action", "reward"} - set(frame.columns)
    if missing:
        raise HumanDataError(f"{path}: missing columns {sorted(missing)}")
    order = ["cur_gameloop"] if "cur_gameloop" in frame.columns else []
    trials = []
    for (data_layout, worker), rows in frame.groupby(["layout_name", "workerid_num"], sort=True):
        rows = rows.sort_values(order, kind="stable") if order else rows
        states, next_states, actions, rewards = [], [], [], []
        for index, row in enumerate(rows.itertuples(index=False)):
            try:
                states.append(parse_literal(row.state))
                next_states.append(parse_literal(row.next_state))
                actions.append(parse_joint_action(row.joint_action))
                rewards.append(float(row.reward))
            except (ValueError, SyntaxError, TypeError, AttributeError) as err:
                raise HumanDataError(f"{path.name}: trial {data_layout}/worker {worker}, row {index}: "
                                     f"{err}") from None
        trials.append(HumanTrial(layout=L.ALIASES.get(data_layout, data_layout), data_layout=data_layout,
                                 worker=int(worker), split=split, states=states, next_states=next_states,
                                 actions=np.array(actions, np.int8).reshape(-1, 2),
                                 rewards=np.array(rewards, np.float32) * 4))  # the data pays 5 per soup
    return tuple(trials)


def trial_to_trajectory(trial: HumanTrial, env: Overcooked):
    from gamma_coop.data.store import Trajectory
    try:
        start = env.from_oai_dict(trial.states[0])
    except StateFormatError as err:
        raise HumanDataError(f"trial {trial.data_layout}/worker {trial.worker}, row 0: {err}") from None
    return Trajectory(layout=trial.layout, dynamics=env.dynamics, start=start, actions=trial.actions,
                      rewards=trial.rewards,
                      meta={"source": "human-2019", "split": trial.split, "data_layout": trial.data_layout,
                            "player_ids": [f"human-{trial.split}-{trial.worker}-p0",
                                           f"human-{trial.split}-{trial.worker}-p1"]})


def human_trajectories(split: str, layout: str | None = None) -> list:
    """The trials of one split (all layouts, or one: our name or the data's), as trajectories."""
    envs: dict[str, Overcooked] = {}
    out = []
    for trial in load_human_trials(split):
        if layout is None or layout in (trial.layout, trial.data_layout):
            env = envs.setdefault(trial.layout, Overcooked(trial.layout, dynamics="old"))
            out.append(trial_to_trajectory(trial, env))
    return out


def convert(out_dir: str | Path) -> list[Path]:
    """Write `human_train.npz` and `human_test.npz` (our trajectory store) into `out_dir`."""
    from gamma_coop.data.store import save_trajectories
    return [save_trajectories(Path(out_dir) / f"human_{split}.npz", human_trajectories(split)) for split in SPLITS]


# The fields a recorded 2019 state pins down (it has no timestep, and its orders never change).
COMPARED_FIELDS = ("pos", "dir", "held", "held_soup", "obj", "soup", "tick")


def verify(progress=None) -> tuple[int, int, int, int, list[str]]:
    """Replay every trial from its first recorded state under the old dynamics and compare every recorded
    next state and reward. Returns (matched transitions, total, matched trials, total, first mismatches)."""
    import jax
    import jax.numpy as jnp

    from gamma_coop.data.store import replay_states
    from gamma_coop.overcooked.state import State
    from gamma_coop.overcooked.oai_format import numpy_state_from_oai_dict
    matched = total = trials_matched = trials_total = 0
    problems: list[str] = []
    trials = [t for split in SPLITS for t in load_human_trials(split)]
    for layout in sorted({t.layout for t in trials}):
        env = Overcooked(layout, dynamics="old")
        group = [t for t in trials if t.layout == layout]
        # One padded, vmapped replay per layout: one compilation instead of one per trial length.
        steps = max(len(t.actions) for t in group)
        actions = np.full((len(group), steps, 2), STAY, np.int32)
        for i, t in enumerate(group):
            actions[i, : len(t.actions)] = t.actions
        starts = [numpy_state_from_oai_dict(env, t.states[0]) for t in group]
        start = State(**{k: jnp.asarray(np.stack([s[k] for s in starts])) for k in starts[0]})
        states, rewards, _ = jax.vmap(replay_states, in_axes=(None, 0, 0))(env, start, actions)
        states, rewards = jax.tree.map(np.asarray, states), np.asarray(rewards)
        for i, trial in enumerate(group):
            recorded = [numpy_state_from_oai_dict(env, d) for d in trial.next_states]
            n = len(recorded)
            same = rewards[i, :n] == trial.rewards
            for field in COMPARED_FIELDS:
                ours = getattr(states, field)[i, :n].reshape(n, -1)
                same &= (ours == np.stack([r[field] for r in recorded]).reshape(n, -1)).all(-1)
            for t in np.nonzero(~same)[0][: max(0, 5 - len(problems))]:
                problems.append(f"{trial.data_layout}/worker {trial.worker} step {t}: recorded "
                                f"{trial.next_states[t]}, reward {trial.rewards[t]} (ours {rewards[i, t]})")
            matched += int(same.sum())
            total += n
            trials_matched += bool(same.all())
            trials_total += 1
            if progress:
                progress(trials_total, len(trials))
    return matched, total, trials_matched, trials_total, problems
