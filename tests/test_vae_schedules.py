"""The VAE's two schedules (band: ours; official: linear beta 0.01 -> 1, the best validation likelihood under the
KL target with no lower bound) and the aggregate-posterior sampler N(mean, cov) of the encoder means over
training chunks, with the partner's draw z = mean + scale @ eps."""

import csv
import io
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from gamma_coop.data.sequences import Replayer, random_windows, to_sequences
from gamma_coop.generative import vae as vae_module
from gamma_coop.generative.partner import vae_agent
from gamma_coop.generative.vae import (MIN_VARIANCE, SERVED_KL_FLOOR, VAE, VAETrainConfig, aggregate_posterior,
                                       load_vae, sample_latent, select_epochs, train_vae)
from gamma_coop.nets.vae import VAEConfig, encode, init_vae
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import random_partner
from gamma_coop.partners import Agent
from gamma_coop.populations.dataset import collect
from gamma_coop.sources import PartnerSource, SourceError
from gamma_coop.training import ResumableRun

NET = VAEConfig(torso="mlp", obs="featurized", hidden=(8,), cond=4, gru=8, latent=3)
# Validation metrics scripted per epoch: under the target 32, official keeps epoch 2 (the best likelihood, KL 3,
# far under 0.7 x 32); band keeps epoch 3, the better of the two in [0.7 x 32, 32).
SCRIPTED_KL = [40.0, 25.0, 3.0, 30.0]
SCRIPTED_LL = [-2.0, -1.6, -1.0, -1.5]
AGGREGATE_CAP = 10  # fewer than the training windows, so the fixed random subset is drawn


@pytest.fixture(scope="module")
def sequences():
    env = Overcooked("cramped_room", horizon=100)
    trajectories = collect(env, Agent(random_partner(), jnp.zeros((1, 1))), ["r"], 8, jax.random.PRNGKey(0),
                           meta={"source": "test"})
    return to_sequences(trajectories, env)


@pytest.fixture(scope="module")
def official(sequences, tmp_path_factory):
    """A tiny VAE trained with the official schedule, its validation metrics scripted (SCRIPTED_*), what
    train_vae printed, and every epoch's parameters."""
    scripted = iter(zip(SCRIPTED_LL, SCRIPTED_KL))
    by_epoch, save = {}, ResumableRun.save

    def evaluate(*_):
        ll, kl = next(scripted)
        return {"ll": ll, "kl": kl, "accuracy": 0.5, "elbo": ll - kl}

    def spy(self, state, history, done):
        by_epoch[done - 1] = jax.tree.map(np.array, state["params"])
        return save(self, state, history, done)

    out, printed = tmp_path_factory.mktemp("official") / "vae", io.StringIO()
    cfg = VAETrainConfig(net=NET, epochs=len(SCRIPTED_KL), batch=8, chunk=50, kl_targets=(32, 1000), kl_target=32,
                         schedule="official", seed=4)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(vae_module, "evaluate", evaluate)
        mp.setattr(vae_module, "AGGREGATE_WINDOWS", AGGREGATE_CAP)
        mp.setattr(ResumableRun, "save", spy)
        vae = train_vae(sequences, cfg, out, source="test", console=Console(file=printed, width=200))
    return vae, printed.getvalue(), by_epoch


def test_official_beta_is_linear_from_001_to_1_whatever_the_kl():
    cfg = VAETrainConfig(epochs=6, schedule="official")
    assert cfg.beta_schedule == "linear" and cfg.to_dict()["schedule"] == "official"
    high_kl = (500.0,) * 6  # far above any band: the "kl" control would raise beta every epoch
    betas = []
    for epoch in range(6):
        betas.append(cfg.beta(epoch, high_kl[:epoch], tuple(betas)))
    assert betas[0] == pytest.approx(0.01) and betas[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(np.diff(betas), 0.99 / 5, rtol=1e-9)
    band = VAETrainConfig(epochs=6)
    steered = []
    for epoch in range(6):
        steered.append(band.beta(epoch, high_kl[:epoch], tuple(steered)))
    assert not np.allclose(steered, betas)  # the same history steers the band's beta elsewhere


def test_schedule_is_validated_recorded_and_old_configs_read_as_band():
    with pytest.raises(ValueError, match="schedule must be one of band, official"):
        VAETrainConfig(schedule="paper")
    cfg = VAETrainConfig(schedule="official", epochs=7)
    assert VAETrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    old = VAETrainConfig().to_dict()
    del old["schedule"]
    assert VAETrainConfig.from_dict(old).schedule == "band"


def test_official_selection_has_no_lower_band():
    official = VAETrainConfig(schedule="official").served_kl_floor
    assert official is None and VAETrainConfig().served_kl_floor == SERVED_KL_FLOOR
    assert select_epochs(SCRIPTED_LL, SCRIPTED_KL, (32,), band=official) == [2]  # KL 3 < 0.7 x 32: served anyway
    assert select_epochs(SCRIPTED_LL, SCRIPTED_KL, (32,)) == [3]
    assert select_epochs(SCRIPTED_LL, SCRIPTED_KL, (2,), band=None) == [None]  # no epoch under the target


def test_official_run_serves_the_rule_applied_to_its_metrics(official):
    vae, printed, by_epoch = official
    assert vae.manifest["schedule"] == "official" and vae.manifest["config"]["beta_schedule"] == "linear"
    rows = list(csv.DictReader((vae.path / "metrics.csv").open()))
    kl, ll = (np.array([float(r[k]) for r in rows]) for k in ("val_kl", "val_ll"))
    np.testing.assert_allclose([float(r["beta"]) for r in rows], np.linspace(0.01, 1.0, len(rows)))
    for row in vae.manifest["selection"]:
        under = np.flatnonzero(kl < row["kl_target"])
        assert row["epoch"] == under[np.argmax(ll[under])], row
    assert vae.manifest["served"]["epoch"] == 2
    for target in (32, 1000):  # the models kept are that epoch's
        kept = load_vae(vae.path, target).params
        assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(kept), jax.tree.leaves(by_epoch[2])))
    assert select_epochs(ll, kl, (32,)) != [2]  # the band's rule would serve another epoch
    assert "served model's validation KL" not in printed  # the band's warning: not the official rule's concern


def _training_windows(vae: VAE, seqs) -> np.ndarray:
    """The aggregate's chunks, drawn as documented: one epoch's random windows of the training trajectories from
    the stream [seed, 10**6], then a sorted random subset of the cap."""
    train_rows = np.setdiff1d(np.arange(len(seqs)), vae.manifest["data"]["val_rows"])
    rng = np.random.default_rng([vae.manifest["config"]["seed"], 10**6])
    windows = random_windows(rng, seqs, vae.manifest["config"]["chunk"], train_rows)
    assert len(windows) > AGGREGATE_CAP
    return windows[np.sort(rng.choice(len(windows), AGGREGATE_CAP, replace=False))]


def test_aggregate_is_the_moments_of_the_served_encoders_means(official, sequences):
    vae = official[0]
    stats = vae.manifest["aggregate"]
    windows = _training_windows(vae, sequences)
    replay = Replayer(sequences, NET.obs, vae.manifest["config"]["chunk"])
    means = np.asarray(encode(NET, vae.params["encoder"], *replay(windows))[0], np.float64)
    assert stats["windows"] == AGGREGATE_CAP
    np.testing.assert_allclose(stats["mean"], means.mean(0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(stats["cov"], np.cov(means, rowvar=False), rtol=1e-4, atol=1e-8)
    mean, scale = vae.sampler("aggregate")
    np.testing.assert_allclose(scale @ scale.T, np.asarray(stats["cov"]) + MIN_VARIANCE * np.eye(3), rtol=1e-4,
                               atol=1e-8)
    assert np.allclose(scale, np.tril(scale)) and mean.dtype == scale.dtype == np.float32
    with pytest.raises(ValueError, match="has: prior, aggregate"):
        vae.sampler("human")


def test_aggregate_partners_draw_z_with_its_mean_and_covariance():
    rng = np.random.default_rng(0)
    mixing = np.array([[1.0, 0.0, 0.0], [0.8, 0.3, 0.0], [-0.5, 0.4, 0.2]])
    stats = aggregate_posterior(rng.normal(size=(5000, 3)) @ mixing.T + [1.0, -2.0, 0.5])
    vae = VAE(None, "cramped_room", "old", 100, NET, init_vae(NET, jax.random.PRNGKey(0), jnp.zeros(96)),
              {"aggregate": stats})
    agent = vae_agent(vae, ("prior", "aggregate"))
    partner, params = agent.partner, agent.params
    keys = jax.random.split(jax.random.PRNGKey(1), 200_000)
    z = np.asarray(jax.jit(jax.vmap(lambda k: partner.init(partner.select(params, 1), k)[0]))(keys), np.float64)
    cov = np.asarray(stats["cov"])
    assert abs(cov[1, 0]) > 0.5 and abs(cov[2, 0]) > 0.3  # correlated: a diagonal draw would miss it
    np.testing.assert_allclose(z.mean(0), stats["mean"], atol=0.01)
    np.testing.assert_allclose(np.cov(z, rowvar=False), cov, atol=0.015)


def test_diagonal_samplers_draw_exactly_the_z_of_before():
    """Before scales were matrices a diagonal sampler drew z = mean + std * eps; mean + diag(std) @ eps must give
    the same bits, so no result made with prior, human or human_diag partners changes."""
    rng = np.random.default_rng(1)
    mean, std = rng.normal(size=3).astype(np.float32), rng.uniform(0.1, 3.0, 3).astype(np.float32)
    vae = VAE(None, "cramped_room", "old", 100, NET, init_vae(NET, jax.random.PRNGKey(0), jnp.zeros(96)),
              {"samplers": {"human_diag": {"mean": mean.tolist(), "std": std.tolist()}}})
    agent = vae_agent(vae, ("prior", "human_diag"))
    partner, params = agent.partner, agent.params
    keys = jax.random.split(jax.random.PRNGKey(2), 64)
    for index, (m, s) in enumerate([(np.zeros(3, np.float32), np.ones(3, np.float32)), (mean, std)]):
        before = jax.vmap(lambda k: m + s * jax.random.normal(k, (3,)))(keys)
        now = jax.jit(jax.vmap(lambda k: partner.init(partner.select(params, index), k)[0]))(keys)
        np.testing.assert_array_equal(np.asarray(now), np.asarray(before))
        assert np.asarray(partner.init(partner.select(params, index), keys[0])[0]).tobytes() == \
            np.asarray(before[0]).tobytes()
    # the marginal likelihood's draws: [samples, chunks, L]
    eps = jax.random.normal(jax.random.PRNGKey(3), (8, 5, 3))
    np.testing.assert_array_equal(np.asarray(jax.jit(sample_latent)(mean, np.diag(std), eps)),
                                  np.asarray(mean + std * eps))


def test_vae_source_with_the_aggregate_sampler_loads(official):
    vae = official[0]
    loaded = PartnerSource.parse(f"vae:{vae.path}:aggregate").load()
    assert loaded.identities == ("aggregate",) and loaded.description["sampler"] == "aggregate"
    np.testing.assert_array_equal(np.asarray(loaded.params["scale"][0]), vae.sampler("aggregate")[1])
    np.testing.assert_array_equal(np.asarray(loaded.params["mean"][0]), vae.sampler("aggregate")[0])


def test_a_vae_from_before_the_aggregate_sampler_says_so(official, tmp_path):
    vae = official[0]
    old = tmp_path / "old-vae"
    shutil.copytree(vae.path, old)
    manifest = json.loads((old / "manifest.json").read_text())
    del manifest["aggregate"], manifest["schedule"]
    (old / "manifest.json").write_text(json.dumps(manifest))
    model = load_vae(old)
    assert model.manifest["schedule"] == "band"
    model.sampler("prior")
    with pytest.raises(ValueError, match=rf"{old}: this VAE predates the 'aggregate' sampler"):
        model.sampler("aggregate")
    with pytest.raises(SourceError, match="predates the 'aggregate' sampler"):
        PartnerSource.parse(f"vae:{old}:aggregate").load()


def test_a_vae_whose_weights_are_not_finite_is_refused_at_load(official, tmp_path):
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.generative.vae import MODELS
    damaged = tmp_path / "nan-vae"
    shutil.copytree(official[0].path, damaged)
    with np.load(damaged / MODELS) as z:
        arrays = dict(z)
    arrays["leaf00000"] = np.full_like(arrays["leaf00000"], np.nan)  # one weight array of the served model
    np.savez(damaged / MODELS, **arrays)
    with pytest.raises(CheckpointError, match="NaN or infinite values"):
        load_vae(damaged)


def test_train_vae_cli_refuses_an_unknown_schedule(tmp_path):
    from gamma_coop.cli import app
    runner = CliRunner()
    r = runner.invoke(app, ["train", "vae", "--data", str(tmp_path / "d.npz"), "--schedule", "paper"])
    assert r.exit_code == 2 and "--schedule must be one of band, official, not 'paper'" in r.output
    r = runner.invoke(app, ["train", "vae", "--data", str(tmp_path / "d.npz"), "--schedule", "official",
                            "--beta-schedule", "kl"])
    assert r.exit_code == 2 and "does not go with --schedule official" in r.output
