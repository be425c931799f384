"""Populations, artifacts, checkpoints and resume."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.artifacts import CheckpointError, load_checkpoint, save_checkpoint
from gamma_coop.evaluation.diversity import crossplay_gap, tomato_share
from gamma_coop.nets import NetConfig
from gamma_coop.overcooked import EVENTS, Overcooked
from gamma_coop.partners.population import load_population
from gamma_coop.partners.rollout import crossplay
from gamma_coop.populations.comedi import ComediJob, train_comedi
from gamma_coop.populations.selfplay import PopulationJob, train_population
from gamma_coop.rl.ppo import PPOConfig
from gamma_coop.training import ResumableRun

TINY = PPOConfig(num_envs=4, num_steps=16, horizon=16, total_steps=64 * 2 * 3, epochs=1, minibatches=2,
                 updates_per_call=2, net=NetConfig(obs="featurized", hidden=(16,)))


def _leaves_equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_checkpoint_round_trip_and_clear_errors(tmp_path):
    tree = {"w": jnp.arange(6.0).reshape(2, 3), "k": jax.random.PRNGKey(1), "n": jnp.int32(7)}
    path = tmp_path / "c.npz"
    save_checkpoint(path, tree, {"fingerprint": "abc", "call": 3})
    back, meta = load_checkpoint(path, tree, {"fingerprint": "abc"})
    assert _leaves_equal(back, tree) and meta["call"] == 3
    with pytest.raises(CheckpointError, match="fingerprint"):
        load_checkpoint(path, tree, {"fingerprint": "other"})
    with pytest.raises(CheckpointError, match="expected float32"):
        load_checkpoint(path, {**tree, "w": jnp.zeros((3, 2))})
    with pytest.raises(CheckpointError, match="different structure"):
        load_checkpoint(path, {"w": tree["w"]})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(path, tree)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.npz", tree)
    assert not list(tmp_path.glob(".*tmp*"))  # atomic writes leave no temp files


def test_a_run_is_refused_before_its_work_where_it_cannot_be_saved_or_resumed(tmp_path, monkeypatch):
    state = {"w": jnp.zeros((256, 1024))}  # 1 MiB
    (tmp_path / "file").write_text("")
    with pytest.raises(CheckpointError, match="cannot write to .*file/run: .*file is a file, not a folder"):
        ResumableRun(tmp_path / "file" / "run", {}, resume=False, what="run", counter="call").restore(state)
    import gamma_coop.artifacts as artifacts
    real = artifacts.shutil.disk_usage
    monkeypatch.setattr(artifacts.shutil, "disk_usage", lambda p: real(p)._replace(free=3 * 2**19))
    with pytest.raises(CheckpointError, match="1.5 MiB free; this run's checkpoints need about 2.0 MiB"):
        ResumableRun(tmp_path / "full", {}, resume=False, what="run", counter="call").restore(state)
    monkeypatch.undo()
    config = {"ppo": {"lr": 0.001, "total_steps": 10}, "seed": 0}
    run = ResumableRun(tmp_path / "run", config, resume=True, what="training run", counter="call")
    run.restore(state)
    run.save(state, [], 1)
    changed = {"ppo": {"lr": 0.001, "total_steps": 20}, "seed": 0, "tag": "x"}
    with pytest.raises(CheckpointError, match=r"ppo\.total_steps: 10 -> 20; tag: None -> 'x'"):
        ResumableRun(tmp_path / "run", changed, resume=True, what="training run", counter="call").restore(state)
    assert not list(tmp_path.rglob(".write-test*"))


def test_fcp_population_artifact(tmp_path, capsys):
    job = PopulationJob("fcp", "cramped_room", runs=3, heldout=1, checkpoints=("init", "mid", "final"),
                        ppo=TINY, snapshots=3)
    pop, result = train_population(job, tmp_path / "fcp")
    # 384 steps learn nothing: every return is 0, so init, mid and final are the first snapshot, and it says so
    said = " ".join(capsys.readouterr().err.split())
    assert "warning: run 0's init / mid / final members are one snapshot (env step 0)" in said
    assert [m.id for m in pop.members] == ["s0-init", "s0-mid", "s0-final", "s1-init", "s1-mid", "s1-final",
                                           "s2-final"]
    assert [m.heldout for m in pop.members] == [False] * 6 + [True]
    manifest = json.loads((tmp_path / "fcp" / "manifest.json").read_text())
    for key in ("method", "layout", "dynamics", "members", "config", "code_version", "net"):
        assert key in manifest
    assert manifest["method"] == "fcp" and manifest["dynamics"] == "old"
    train = pop.agent("train")
    assert train.partner.num_identities == 6 and train.identities == tuple(m.id for m in pop.members[:6])
    env = Overcooked("cramped_room", horizon=16)
    mean, se, events = crossplay(env, pop.agent(), 7, 2, jax.random.PRNGKey(0))
    assert mean.shape == (7, 7) and events.shape == (7, 7, 2, len(EVENTS))
    # a second run into the same directory without --resume is refused, nothing overwritten
    before = (tmp_path / "fcp" / "train" / "checkpoint.npz").read_bytes()
    with pytest.raises(CheckpointError, match="--resume"):
        train_population(job, tmp_path / "fcp")
    assert (tmp_path / "fcp" / "train" / "checkpoint.npz").read_bytes() == before
    # resuming a finished run changes nothing
    again, _ = train_population(job, tmp_path / "fcp", resume=True)
    assert _leaves_equal(again.params, pop.params)
    # a different configuration cannot resume this run
    with pytest.raises(CheckpointError, match=r"made with other options \(seed: 0 -> 1: checkpoint"):
        train_population(dataclasses.replace(job, seed=1), tmp_path / "fcp", resume=True)


def test_mep_and_comedi_run_end_to_end(tmp_path):
    mep, _ = train_population(PopulationJob("mep", "cramped_room", runs=2, entropy_alpha=0.01, ppo=TINY,
                                            snapshots=2), tmp_path / "mep")
    assert len(mep.members) == 2 and mep.method == "mep"
    comedi = train_comedi(ComediJob("cramped_room", conventions=2, ppo=TINY, choose_every=1), tmp_path / "comedi")
    assert [m.id for m in comedi.members] == ["c0", "c1"] and comedi.net.num_values == 3
    # a finished convention is reused on resume, not retrained
    stamp = (tmp_path / "comedi" / "convention00" / "final.npz").stat().st_mtime_ns
    train_comedi(ComediJob("cramped_room", conventions=2, ppo=TINY, choose_every=1), tmp_path / "comedi",
                 resume=True)
    assert (tmp_path / "comedi" / "convention00" / "final.npz").stat().st_mtime_ns == stamp


def test_load_population_errors(tmp_path):
    with pytest.raises(CheckpointError, match="not a population"):
        load_population(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="malformed manifest"):
        load_population(tmp_path)


def test_diversity_measures():
    same = np.full((3, 3), 100.0)
    assert crossplay_gap(same) == 0.0
    apart = np.eye(3) * 100.0
    assert crossplay_gap(apart) == 1.0
    events = np.zeros((2, 2, 2, len(EVENTS)))
    events[0, 0, :, EVENTS.index("potting_onion")] = 5
    events[1, 1, 0, EVENTS.index("potting_tomato")] = 3
    events[1, 1, 1, EVENTS.index("potting_onion")] = 1
    np.testing.assert_allclose(tomato_share(events), [0.0, 0.75])


RESUME_SCRIPT = """
import sys
from pathlib import Path
from gamma_coop.nets import NetConfig
from gamma_coop.populations.selfplay import PopulationJob, train_population
from gamma_coop.rl.ppo import PPOConfig
cfg = PPOConfig(num_envs=8, num_steps=64, horizon=64, total_steps=8 * 64 * 2 * 30, epochs=2, minibatches=2,
                updates_per_call=2, net=NetConfig(obs="featurized", hidden=(32, 32)))
job = PopulationJob("fcp", "cramped_room", runs=2, heldout=0, checkpoints=("init", "mid", "final"), ppo=cfg,
                    snapshots=5)
train_population(job, Path(sys.argv[1]), resume=sys.argv[2] == "resume")
"""


@pytest.mark.slow
def test_sigkill_and_resume_is_bit_identical(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(RESUME_SCRIPT)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    subprocess.run([sys.executable, str(script), str(tmp_path / "straight"), "fresh"], check=True, env=env)

    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, str(script), str(killed), "fresh"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = killed / "train" / "metrics.csv"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if metrics.exists() and len(metrics.read_text().splitlines()) > 1 + 2 * 5:  # header + 5 calls x 2 runs
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    meta = json.loads(bytes(np.load(killed / "train" / "checkpoint.npz")["__header__"]).decode())["meta"]
    assert 5 <= meta["call"] < 30
    assert not (killed / "manifest.json").exists()

    subprocess.run([sys.executable, str(script), str(killed), "resume"], check=True, env=env)
    for name in ("train/checkpoint.npz", "params.npz"):
        a, b = np.load(tmp_path / "straight" / name), np.load(killed / name)
        assert sorted(a.files) == sorted(b.files)
        for f in a.files:
            if f != "__header__":
                np.testing.assert_array_equal(a[f], b[f], err_msg=f"{name}:{f}")
    assert (json.loads((tmp_path / "straight" / "manifest.json").read_text())["members"]
            == json.loads((killed / "manifest.json").read_text())["members"])


def test_an_artifact_of_another_kind_is_named_as_such(tmp_path):
    from factories import tiny_population

    from gamma_coop.artifacts import CheckpointError, write_manifest
    from gamma_coop.generative.vae import load_vae
    from gamma_coop.partners.population import load_population
    pop = tiny_population(tmp_path / "pop")
    with pytest.raises(CheckpointError, match="holds a population, not a VAE"):
        load_vae(pop)
    vae_dir = tmp_path / "vae"
    vae_dir.mkdir()
    write_manifest(vae_dir, {"format": "gamma-vae-v2", "layout": "cramped_room", "net": {"latent": 16}})
    with pytest.raises(CheckpointError, match="holds a VAE, not a population"):
        load_population(vae_dir)
    write_manifest(vae_dir, {"format": "gamma-vae-v1"})  # its own kind, too old: the message says so
    with pytest.raises(CheckpointError, match="malformed manifest.*train it again"):
        load_vae(vae_dir)
