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
from gamma_coop.partners.rollout import Agent
from gamma_coop.populations.comedi import best_partner
from gamma_coop.populations.dataset import collect
from gamma_coop.populations.selfplay import checkpoint_choices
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
        monkeypatch.setattr(vae_module, "select_epochs", lambda ll, kl, targets: list(forced))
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


def test_comedi_picks_the_convention_best_over_both_seats():
    episodes = 4
    as_seat0 = np.repeat([50.0, 10.0, 30.0], episodes)  # seat 0 alone would pick convention 0
    as_seat1 = np.repeat([0.0, 20.0, 40.0], episodes)   # seat 1 alone convention 2; together: 2 (70 > 50 > 30)
    assert best_partner(as_seat0, as_seat1, 3) == 2
    assert best_partner(as_seat0, np.zeros(12), 3) == 0
