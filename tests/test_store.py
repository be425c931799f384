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
