import json
from pathlib import Path

import jax
import numpy as np
import pytest

from gamma_coop.data import Trajectory, TrajectoryFileError, load_trajectories, replay_states, save_trajectories
from gamma_coop.overcooked import Overcooked


def _trajectories(n=3, steps=50):
    out = []
    for layout in ("cramped_room", "asymmetric_advantages"):
        env = Overcooked(layout, random_start_pos=True, random_object_prob=0.3)
        for i in range(n):
            start = env.reset(jax.random.PRNGKey(i))
            actions = np.random.default_rng(i).integers(0, 6, (steps + i, 2)).astype(np.int8)
            _, rewards, _ = replay_states(env, start, actions)
            out.append(Trajectory(layout, env.dynamics, start, actions, np.asarray(rewards),
                                  meta={"source": "test", "player_ids": [f"a{i}", f"b{i}"], "split": "train"}))
    return out


def test_round_trip_and_replay(tmp_path):
    trajectories = _trajectories()
    path = save_trajectories(tmp_path / "t.npz", trajectories)
    loaded = load_trajectories(path)
    assert len(loaded) == len(trajectories)
    for a, b in zip(trajectories, loaded):
        assert (a.layout, a.dynamics, a.meta) == (b.layout, b.dynamics, b.meta)
        np.testing.assert_array_equal(a.actions, b.actions)
        for leaf_a, leaf_b in zip(jax.tree.leaves(a.start), jax.tree.leaves(b.start)):
            np.testing.assert_array_equal(leaf_a, leaf_b)
        env = Overcooked(b.layout, b.dynamics)
        _, rewards, _ = replay_states(env, b.start, b.actions)
        np.testing.assert_array_equal(np.asarray(rewards), a.rewards)


def test_truncated_and_corrupt_files_fail_clearly(tmp_path):
    path = save_trajectories(tmp_path / "t.npz", _trajectories(1))
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(TrajectoryFileError, match="cut.npz: not a readable trajectory file"):
        load_trajectories(tmp_path / "cut.npz")
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF
    (tmp_path / "flip.npz").write_bytes(bytes(flipped))
    with pytest.raises(TrajectoryFileError, match="flip.npz"):
        load_trajectories(tmp_path / "flip.npz")
    (tmp_path / "other.npz").write_bytes(b"hello")
    with pytest.raises(TrajectoryFileError, match="other.npz"):
        load_trajectories(tmp_path / "other.npz")
    with pytest.raises(TrajectoryFileError, match="no such trajectory file"):
        load_trajectories(tmp_path / "missing.npz")


def test_schema_version_is_checked(tmp_path):
    path = save_trajectories(tmp_path / "t.npz", _trajectories(1), extra={"schema_version": 99})
    with pytest.raises(TrajectoryFileError, match="schema version 99"):
        load_trajectories(path)


def test_save_is_atomic(tmp_path, monkeypatch):
    path = save_trajectories(tmp_path / "t.npz", _trajectories(1))
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        save_trajectories(path, _trajectories(2))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.npz"]  # no temporary file left behind


def test_an_atomic_write_that_fails_leaves_no_temporary_file(tmp_path, monkeypatch):
    import os

    from gamma_coop.artifacts import atomic_write_bytes
    atomic_write_bytes(tmp_path / "a.json", b"old")

    def full(fd):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space"):
        atomic_write_bytes(tmp_path / "a.json", b"new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"] and (tmp_path / "a.json").read_bytes() == b"old"


def _altered(tmp_path, name: str, change) -> Path:
    """A valid file whose arrays (a dict, header decoded as JSON under "header") `change` alters in place."""
    path = save_trajectories(tmp_path / "ok.npz", _trajectories(1, steps=5))
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files}
    arrays["header"] = json.loads(arrays["header"].tobytes().decode())
    change(arrays)
    arrays["header"] = np.frombuffer(json.dumps(arrays["header"]).encode(), np.uint8)
    out = tmp_path / name
    np.savez(out, **arrays)
    return out


def _set(key, value):
    def change(arrays):
        arrays[key] = value(arrays[key]) if callable(value) else value
    return change


def _meta(field, value):
    def change(arrays):
        arrays["header"]["trajectories"][0][field] = value
    return change


ALTERED = {  # what the store said would fail on load, and now does, each with its message
    "negative_length": (_set("lengths", lambda a: np.where(np.arange(len(a)) == 0, -5, a + 5)), "negative"),
    "player_off_grid": (_set("start0.pos", lambda a: np.full_like(a, 40)), "outside the"),
    "player_in_a_wall": (_set("start0.pos", lambda a: np.zeros_like(a)), "not on a floor cell"),
    "float_actions": (_set("actions", lambda a: a.astype(np.float32) + 0.5), "'actions'"),
    "unknown_layout": (_meta("layout", "no_such_kitchen"), "no_such_kitchen"),
    "unknown_dynamics": (_meta("dynamics", "sideways"), "sideways"),
    "header_a_list": (_set("header", [1, 2, 3]), "header is a list"),
    "no_count": (lambda a: a["header"].pop("count"), "count"),
    "no_trajectories": (lambda a: a["header"].pop("trajectories"), "count"),
    "no_actions": (lambda a: a.pop("actions"), "'actions'"),
    "soup_of_five": (_set("start0.soup", lambda a: np.full_like(a, 5)), "ingredients"),
    "nan_rewards": (_set("rewards", lambda a: np.full_like(a, np.nan)), "not finite"),
}


@pytest.mark.parametrize("name", ALTERED)
def test_an_altered_file_is_refused_with_what_is_wrong(tmp_path, name):
    change, message = ALTERED[name]
    path = _altered(tmp_path, f"{name}.npz", change)
    with pytest.raises(TrajectoryFileError, match=message):
        load_trajectories(path)


def test_a_single_array_renamed_npz_is_refused(tmp_path):
    np.save(tmp_path / "arr.npy", np.zeros(3))
    (tmp_path / "arr.npy").rename(tmp_path / "arr.npz")
    with pytest.raises(TrajectoryFileError, match=r"\.npy"):
        load_trajectories(tmp_path / "arr.npz")


def test_start_positions_that_do_not_fit_the_layout_are_refused():
    env = Overcooked("cramped_room")
    for positions, message in (([[1, 1], [1, 1]], "one cell"), ([[0, 0], [1, 2]], "floor"),
                               ([[9, 9], [1, 2]], "outside"), ([[1.5, 1], [1, 2]], "integer")):
        with pytest.raises(ValueError, match=message):
            env.initial_state(positions)
    assert env.state_problems(env.initial_state([[1, 1], [3, 2]])) == []
