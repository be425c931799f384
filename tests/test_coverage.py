"""Novelty measures: k-NN recall / precision, the importance-weighted likelihood, the population mixture."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from factories import tiny_population
from gamma_coop.data.sequences import Replayer
from gamma_coop.evaluation.coverage import (ChunkSet, event_rates, gaussian_log_density, iw_log_marginal,
                                            knn_radii, mean_nn_distance, mixture_log_likelihood, precision, recall,
                                            standardise, vae_log_likelihood, verdict)
from gamma_coop.generative.vae import VAE, log_likelihoods
from gamma_coop.nets.policy import PolicyNet
from gamma_coop.nets.vae import VAEConfig, init_vae
from gamma_coop.overcooked import EVENTS, Overcooked
from gamma_coop.partners.population import load_population
from gamma_coop.partners.rollout import Agent
from gamma_coop.populations.dataset import played_trajectories

TINY = VAEConfig(torso="mlp", obs="featurized", hidden=(16,), cond=8, gru=16, latent=3)


def clusters(rng, centres, n):
    return np.concatenate([rng.normal(c, 0.3, (n, 2)) for c in centres])


def test_recall_is_one_for_the_same_set_and_falls_with_the_share_of_h_that_g_covers():
    rng = np.random.default_rng(0)
    h = clusters(rng, [(0, 0), (10, 0), (0, 10), (10, 10)], 50)
    assert recall(h, h) == 1.0 and precision(h, h) == 1.0
    half = clusters(rng, [(0, 0), (10, 0)], 100)   # covers two of H's four clusters
    assert recall(h, half) == pytest.approx(0.5, abs=0.05)
    assert precision(half, h) > 0.95                  # what it covers is real
    noise = rng.normal(50, 0.3, (200, 2))             # far from everything real
    assert recall(h, noise) == 0.0 and precision(noise, h) == 0.0
    assert mean_nn_distance(h, h) == 0.0 and mean_nn_distance(h, half) > 3


def test_knn_radius_is_the_distance_to_the_kth_other_point():
    points = np.array([[0.0], [1.0], [3.0], [6.0]])
    np.testing.assert_allclose(knn_radii(points, 1), [1, 1, 2, 3])
    np.testing.assert_allclose(knn_radii(points, 2), [3, 2, 3, 5])
    with pytest.raises(ValueError, match="need more than k"):
        knn_radii(points, 4)


def test_standardise_uses_the_union_of_the_sets():
    out = standardise({"a": np.array([[0.0, 1.0], [2.0, 1.0]]), "b": np.array([[4.0, 1.0], [6.0, 1.0]])})
    union = np.concatenate([out["a"], out["b"]])
    np.testing.assert_allclose(union[:, 0].mean(), 0, atol=1e-12)
    np.testing.assert_allclose(union[:, 0].std(), 1)
    np.testing.assert_array_equal(union[:, 1], 0)  # a constant column stays at zero


def test_importance_weighted_likelihood_equals_exact_enumeration_on_a_discrete_latent():
    """A latent on a grid of 7 values: drawing every grid value once from a uniform proposal makes the
    importance-weighted estimate the exact marginal sum_i p(z_i) p(a | z_i)."""
    rng = np.random.default_rng(0)
    prior = rng.dirichlet(np.ones(7))
    lik = rng.uniform(0.01, 1, (7, 3)) ** 20     # p(a | z_i) for 3 chunks: tiny, as chunk likelihoods are
    exact = np.log((prior[:, None] * lik).sum(0))
    est = iw_log_marginal(jnp.log(lik), jnp.log(prior)[:, None] * jnp.ones((1, 3)),
                          jnp.full((7, 3), np.log(1 / 7)))
    np.testing.assert_allclose(np.asarray(est), exact, rtol=1e-5)
    # and with a non-uniform proposal, each grid value drawn in proportion to q: sum_i q_i w_i is exact too
    q = rng.dirichlet(np.ones(7))
    weights = jnp.log(lik) + jnp.log(prior)[:, None] - jnp.log(q)[:, None]
    np.testing.assert_allclose(np.asarray(jax.nn.logsumexp(weights + jnp.log(q)[:, None], 0)), exact, rtol=1e-5)


def test_gaussian_log_density_matches_scipy():
    from scipy.stats import norm
    z, m, s = np.array([0.3, -1.2]), np.array([0.1, 0.5]), np.array([-0.4, 0.2])
    assert float(gaussian_log_density(z, m, s)) == pytest.approx(norm.logpdf(z, m, np.exp(s)).sum(), rel=1e-6)


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    """Eight 150-step episodes of a tiny population's members (seat 1 modelled)."""
    pop = load_population(tiny_population(tmp_path_factory.mktemp("pop")))
    env = Overcooked("cramped_room", horizon=150)
    agent = Agent(*pop.partner("all"))
    ids = np.stack([np.arange(8) % 3, (np.arange(8) + 1) % 3], 1)
    trajectories = played_trajectories(env, agent, agent, ids, jax.random.PRNGKey(0), lambda row: {})
    return pop, ChunkSet.of("test", trajectories, lambda r, t: (1,), chunk=100)


def test_chunks_are_full_and_events_are_the_modelled_players(played):
    from gamma_coop.data import replay_states
    pop, chunks = played
    assert len(chunks.windows) == 8 and (chunks.windows[:, 2] == 0).all()  # 150 steps: one full chunk each
    rates = event_rates(chunks)
    for i in (0, 5):
        _, _, info = replay_states(chunks.seqs.env, jax.tree.map(lambda x: x[i], chunks.seqs.starts),
                                   chunks.seqs.actions[i, :150])
        expected = np.array([np.asarray(info["events"][e])[:100, 1].sum() for e in EVENTS])
        np.testing.assert_array_equal(rates[i], expected)


def test_mixture_likelihood_is_log_mean_of_member_chunk_likelihoods(played):
    pop, chunks = played
    params = pop.select("all")
    obs, actions, mask = Replayer(chunks.seqs, pop.net.obs, 100)(chunks.windows)
    per_member = []
    for m in range(3):
        p = jax.tree.map(lambda x: x[m], params)
        _, logits, _ = PolicyNet(pop.net).apply(p, jnp.zeros((800, 1)), obs.reshape(800, -1), jnp.zeros(800, bool))
        logp = np.asarray(jax.nn.log_softmax(logits)).reshape(8, 100, 6)
        per_member.append(np.take_along_axis(logp, np.asarray(actions)[..., None], -1)[..., 0].sum(1))
    per_member = np.array(per_member, np.float64)
    top = per_member.max(0)
    expected = (top + np.log(np.exp(per_member - top).mean(0))).sum() / 800
    assert mixture_log_likelihood(pop.net, params, chunks) == pytest.approx(expected, rel=1e-5)


def test_vae_likelihood_is_exact_when_q_is_the_prior_and_the_decoder_ignores_z(played):
    """Weights p(z) / q(z) are 1 when q = N(0, I), so every sample gives the same, exact log p(a)."""
    _, chunks = played
    params = init_vae(TINY, jax.random.PRNGKey(0), jnp.zeros(96))
    enc = jax.tree.map(lambda x: x, params["encoder"])
    enc["params"]["mean"] = jax.tree.map(jnp.zeros_like, enc["params"]["mean"])  # q(z | chunk) = N(0, I)
    dec = jax.tree.map(lambda x: x, params["decoder"])
    dec["params"]["body"]["cond_in"]["kernel"] = jnp.zeros_like(dec["params"]["body"]["cond_in"]["kernel"])
    vae = VAE(None, "cramped_room", "old", 150, TINY, {"encoder": enc, "decoder": dec}, {})
    obs, actions, mask = Replayer(chunks.seqs, "featurized", 100)(chunks.windows)
    exact = float(log_likelihoods(TINY, dec, obs, actions, mask, jnp.ones((8, 3))).sum() / mask.sum())
    assert vae_log_likelihood(vae, chunks, jax.random.PRNGKey(1), samples=4) == pytest.approx(exact, rel=1e-5)


def test_the_verdict_needs_every_part():
    row = {"events": {"G_vae": {"recall": 0.6, "precision": 0.85}, "G_pop": {"recall": 0.5, "precision": 1.0}},
           "log_likelihood": {"G_vae": -1.1, "G_pop": -1.3}}
    assert verdict(row, {"G_vae": 95.0, "G_pop": 100.0})["holds"]
    assert not verdict(row, {"G_vae": 80.0, "G_pop": 100.0})["holds"]         # not competent
    row["events"]["G_vae"]["precision"] = 0.7
    assert not verdict(row, {"G_vae": 95.0, "G_pop": 100.0})["precision"]    # noise would not count
