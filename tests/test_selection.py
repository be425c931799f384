"""Model selection: the VAE served for each KL target is exactly the epoch the selection chose; FCP's init /
mid / final members are the snapshots nearest 0, 1/2 and 1 x each run's best return; CoMeDi's pi_best is the
convention best over both seats."""

import jax
import numpy as np
import pytest

from gamma_coop.data.sequences import to_sequences
from gamma_coop.generative import vae as vae_module
from gamma_coop.generative.vae import VAETrainConfig, load_vae, train_vae
from gamma_coop.nets.vae import VAEConfig
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import random_partner
from gamma_coop.partners import Agent
from gamma_coop.populations.comedi import best_partner
from gamma_coop.populations.dataset import collect
from gamma_coop.partners.population import Member
from gamma_coop.populations.selfplay import checkpoint_choices, same_snapshot
from gamma_coop.training import ResumableRun


@pytest.fixture(scope="module")
def sequences():
    env = Overcooked("cramped_room", horizon=100)
    trajectories = collect(env, Agent(random_partner(), jax.numpy.zeros((1, 1))), ["r"], 8, jax.random.PRNGKey(0),
                           meta={"source": "test"})
    return to_sequences(trajectories, env)


def _params_by_epoch(monkeypatch):
    """Every epoch's parameters, as the training loop checkpoints them."""
    seen = {}
    save = ResumableRun.save

    def spy(self, state, history, done):
        seen[done - 1] = jax.tree.map(np.array, state["params"])
        return save(self, state, history, done)
    monkeypatch.setattr(ResumableRun, "save", spy)
    return seen


def _equal(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("forced", [None, (0, 1)], ids=["its own choice", "earlier epochs"])
def test_the_served_model_is_the_epoch_the_selection_chose(sequences, tmp_path, monkeypatch, forced):
    if forced is not None:  # a selection that picks neither the last epoch nor one epoch for every target
        monkeypatch.setattr(vae_module, "select_epochs", lambda ll, kl, targets, band: list(forced))
    seen = _params_by_epoch(monkeypatch)
    cfg = VAETrainConfig(net=VAEConfig(torso="mlp", obs="featurized", hidden=(8,), cond=4, gru=8, latent=2),
                         epochs=3, batch=8, chunk=50, kl_targets=(100, 1000), kl_target=1000)
    vae = train_vae(sequences, cfg, tmp_path / "vae", source="test")
    assert len(seen) == 3 and not _equal(seen[0], seen[2])
    for row in vae.manifest["selection"]:
        assert _equal(load_vae(tmp_path / "vae", row["kl_target"]).params, seen[row["epoch"]]), row
    if forced is not None:
        assert [row["epoch"] for row in vae.manifest["selection"]] == [0, 1]


def test_fcp_members_are_the_snapshots_nearest_their_goals():
    returns = np.array([[0.0, 5.0, 2.0],     # snapshot 0
                        [40.0, 8.0, 2.0],
                        [90.0, 60.0, 2.0],
                        [200.0, 100.0, 2.0],
                        [180.0, 120.0, 2.0]])  # run 1's best is its last snapshot; run 2 never learns
    choices = checkpoint_choices(returns, heldout=1, kinds=("init", "mid", "final"))
    assert choices == [(0, 0, "init"), (2, 0, "mid"), (3, 0, "final"),
                       (0, 1, "init"), (2, 1, "mid"), (4, 1, "final"),
                       (0, 2, "final")]  # the held-out run: its final only (the first of equal returns)


def test_members_chosen_at_one_snapshot_are_named_with_their_run():
    members = [Member("s0-init", 0, "init", 0, 0.0), Member("s0-mid", 0, "mid", 0, 0.0),
               Member("s0-final", 0, "final", 640, 9.0), Member("s1-init", 1, "init", 0, 0.0),
               Member("s1-mid", 1, "mid", 320, 4.0), Member("s1-final", 1, "final", 640, 9.0)]
    assert same_snapshot(members) == {(0, 0): ["init", "mid"]}


def test_comedi_picks_the_convention_best_over_both_seats():
    episodes = 4
    as_seat0 = np.repeat([50.0, 10.0, 30.0], episodes)  # seat 0 alone would pick convention 0
    as_seat1 = np.repeat([0.0, 20.0, 40.0], episodes)   # seat 1 alone convention 2; together: 2 (70 > 50 > 30)
    assert best_partner(as_seat0, as_seat1, 3) == 2
    assert best_partner(as_seat0, np.zeros(12), 3) == 0


def _controlled(cfg: VAETrainConfig, plant, epochs: int) -> tuple[list[float], list[float]]:
    """beta and KL per epoch when the validation KL responds to beta as plant(beta)."""
    betas, kls = [], []
    for epoch in range(epochs):
        betas.append(cfg.beta(epoch, tuple(kls), tuple(betas)))
        kls.append(plant(betas[-1]))
    return betas, kls


def test_the_kl_schedule_steers_validation_kl_into_its_band_and_back():
    cfg = VAETrainConfig(epochs=40, kl_target=32, warmup_epochs=3)
    betas, kls = _controlled(cfg, lambda b: 60 / (1 + 30 * b), 20)  # KL 46 at beta 0.01: above the target
    assert betas[:3] == [0.01] * 3 and max(betas) > 0.02               # warm-up, then beta rises
    assert betas[3] == pytest.approx(0.01 * cfg.beta_step)              # ... from the first epoch after it
    assert all(0.75 * 32 <= kl <= 0.95 * 32 for kl in kls[-8:])         # ... and is held where KL sits in the band
    assert len(set(betas[-8:])) == 1
    # a latent that cannot carry the target: beta falls below its start to beta_min and stays there
    betas, kls = _controlled(cfg, lambda b: 10 / (1 + b), 20)
    assert betas[-1] == cfg.beta_min < cfg.beta_start
    # ... while one that can at a beta under the start gets there: KL 20 at 0.01, 26 at 0.004 (in the band)
    betas, kls = _controlled(cfg, lambda b: 30 / (1 + 50 * b), 20)
    assert all(0.75 * 32 <= kl <= 0.95 * 32 for kl in kls[-8:]) and betas[-1] < cfg.beta_start
    # a KL exactly at either edge of the band is in it: beta holds
    for edge in cfg.beta_control_band:
        assert set(_controlled(cfg, lambda b: edge * cfg.kl_target, 10)[0]) == {cfg.beta_start}
    # beta never leaves [beta_min, beta_end], even for a KL that no beta brings down
    betas, _ = _controlled(cfg, lambda b: 100.0, 30)
    assert betas[-1] == cfg.beta_end and min(betas) == cfg.beta_start
    # the linear schedule ignores the KL
    linear = VAETrainConfig(epochs=4, beta_schedule="linear", beta_start=0.5, beta_end=2.0)
    assert [linear.beta(e, (99.0,) * e, (1.0,) * e) for e in range(4)] == pytest.approx([0.5, 1.0, 1.5, 2.0])
    assert VAETrainConfig(epochs=1, beta_schedule="linear", beta_start=0.5, beta_end=2.0).beta(0) == 2.0


def test_training_on_a_toy_serves_a_model_at_its_kl_target(sequences, tmp_path):
    """Random actions are all the latent can encode: at beta 0.01 the KL rises far above a target of 3, and the
    schedule must bring the served model's KL into 0.7 - 1.0 x the target."""
    cfg = VAETrainConfig(net=VAEConfig(torso="mlp", obs="featurized", hidden=(16,), cond=8, gru=16, latent=4),
                         epochs=20, batch=8, chunk=50, lr=1e-3, kl_targets=(3, 150), kl_target=3, warmup_epochs=2)
    vae = train_vae(sequences, cfg, tmp_path / "vae", source="test")
    history = [row for row in vae.manifest["selection"] if row["kl_target"] == 3][0]
    assert 0.7 * 3 <= vae.manifest["served"]["kl"] <= 3, vae.manifest["served"]
    assert history["epoch"] >= cfg.warmup_epochs
