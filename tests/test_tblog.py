"""Training writes TensorBoard event files beside metrics.csv (with the `tensorboard` package installed), read
back with TensorBoard's own event reader: `check_tiny_run_scalars` finds every scalar the docs name at the steps
metrics.csv and the evaluation record give (test_pipeline's tiny `gamma run` calls it, so no second pipeline runs
here); without the package the same training runs and writes none."""

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from gamma_coop import tblog

PPO = ["episode/return_sparse", "episode/return_shaped", "ppo/policy_loss", "ppo/value_loss", "ppo/entropy",
       "ppo/approx_kl", "ppo/clip_fraction", "ppo/explained_variance", "ppo/shaping_weight"]
VAE = ["vae/train_loss", "vae/train_ll", "vae/train_kl", "vae/val_ll", "vae/val_kl", "vae/val_elbo",
       "vae/val_accuracy", "vae/beta", "vae/served_epoch"]


def read_events(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of the event files directly in `folder`, read by TensorBoard's loader."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.util import tensor_util
    scalars = defaultdict(list)
    files = sorted(folder.glob("events.out.tfevents.*"))
    assert files, f"no event file in {folder}"
    for file in files:
        for event in EventFileLoader(str(file)).Load():
            for value in event.summary.value:
                scalars[value.tag].append((event.step, float(tensor_util.make_ndarray(value.tensor))))
    return scalars


def csv_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def check_tiny_run_scalars(tmp_path: Path, vae_epochs: int) -> None:
    """The event files of test_pipeline's tiny run (FCP and FCP+GAMMA with 2 seeds, bc_test) hold every named
    scalar at the steps its metrics.csv files and its evaluation record give."""
    for stage in ("populations/fcp", "cooperators/fcp", "cooperators/fcp-gamma"):
        rows = csv_rows(tmp_path / stage / "train" / "metrics.csv")
        for seed in ("0", "1"):
            events = read_events(tmp_path / stage / "train" / f"run{seed}")
            mine = [r for r in rows if r["run"] == seed]
            for tag in PPO:
                assert [s for s, _ in events[tag]] == [int(r["env_steps"]) for r in mine], (stage, tag)
            assert [v for _, v in events["episode/return_sparse"]] == pytest.approx([float(r["return"]) for r in mine])
            assert [v for _, v in events["ppo/approx_kl"]] == pytest.approx([float(r["approx_kl"]) for r in mine])
    evaluation = json.loads((tmp_path / "cooperators" / "fcp-gamma" / "evaluation.json").read_text())["curve"]
    events = read_events(tmp_path / "cooperators" / "fcp-gamma" / "train" / "run1")
    for partner in ("heldout", "bc_test"):
        assert [s for s, _ in events[f"evaluation/{partner}"]] == evaluation["env_steps"], partner
        assert [v for _, v in events[f"evaluation/{partner}"]] == pytest.approx([p[1] for p in evaluation[partner]])
    vae_rows = csv_rows(tmp_path / "vae" / "fcp" / "metrics.csv")
    events = read_events(tmp_path / "vae" / "fcp")
    for tag in VAE:
        assert [s for s, _ in events[tag]] == list(range(vae_epochs)), tag
    assert [v for _, v in events["vae/val_kl"]] == pytest.approx([float(r["val_kl"]) for r in vae_rows])
    assert [v for _, v in events["vae/beta"]] == pytest.approx([float(r["beta"]) for r in vae_rows])
    events = read_events(tmp_path / "bc" / "bc_test")
    assert {"bc/train_loss", "bc/val_loss", "bc/val_accuracy"} <= set(events)


def test_without_tensorboard_training_runs_and_writes_no_event_file(tmp_path, monkeypatch):
    from gamma_coop.nets import NetConfig
    from gamma_coop.populations.selfplay import PopulationJob, train_population
    from gamma_coop.rl.ppo import PPOConfig
    ppo = PPOConfig(num_envs=4, num_steps=16, horizon=16, total_steps=64 * 2 * 3, epochs=1, minibatches=2,
                    updates_per_call=2, net=NetConfig(obs="featurized", hidden=(16,)))
    job = PopulationJob("fcp", "cramped_room", runs=2, heldout=0, checkpoints=("final",), ppo=ppo, snapshots=2)
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # as if the extra were not installed
    assert not tblog.available()
    train_population(job, tmp_path / "without")
    assert (tmp_path / "without" / "train" / "metrics.csv").exists()
    assert not list((tmp_path / "without").rglob("events.out.tfevents.*"))
    monkeypatch.undo()
    train_population(job, tmp_path / "with")
    rows = csv_rows(tmp_path / "with" / "train" / "metrics.csv")
    assert csv_rows(tmp_path / "without" / "train" / "metrics.csv") == rows  # the same training either way
    events = read_events(tmp_path / "with" / "train" / "run1")
    assert [s for s, _ in events["episode/return_sparse"]] == [int(r["env_steps"]) for r in rows if r["run"] == "1"]


def test_a_resumed_run_writes_only_what_it_trains_and_may_add_a_column(tmp_path):
    from gamma_coop.training import ResumableRun
    state = {"w": np.zeros(3, np.float32)}

    def new_run():
        return ResumableRun(tmp_path, {"what": "toy"}, resume=True, what="toy run", counter="epoch", tag="toy")
    run = new_run()
    _, history, start = run.restore(state)
    for epoch in range(2):
        history.append({"epoch": epoch, "loss": 1.0 / (epoch + 1)})
        run.save(state, history, epoch + 1)
    run.close()                                  # the process ends here; another one resumes
    run = new_run()
    _, history, start = run.restore(state)
    assert start == 2
    history.append({"epoch": 2, "loss": 0.25, "served_epoch": 2})  # a newer version adds a column
    run.save(state, history, 3)
    run.close()
    assert len(list(tmp_path.glob("events.out.tfevents.*"))) == 2
    events = read_events(tmp_path)
    assert events["toy/loss"] == [(0, 1.0), (1, 0.5), (2, 0.25)] and events["toy/served_epoch"] == [(2, 2.0)]
    assert (tmp_path / "metrics.csv").read_text().splitlines() == ["epoch,loss,served_epoch", "0,1.0,", "1,0.5,",
                                                                   "2,0.25,2"]
