"""Novelty measures: k-NN recall / precision, the importance-weighted likelihood, the population mixture."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from factories import tiny_population
from gamma_coop.data.sequences import Replayer
from gamma_coop.evaluation.coverage import (ChunkSet, claim_text, event_rates, gaussian_log_density,
                                            iw_log_marginal, knn_radii, mean_nn_distance, population_baselines,
                                            population_log_likelihoods, precision, recall, standardise,
                                            vae_log_likelihood, verdict)
from gamma_coop.evaluation.report import write_report
from gamma_coop.generative.vae import VAE, log_likelihoods
from gamma_coop.nets.policy import PolicyNet
from gamma_coop.nets.vae import VAEConfig, init_vae
from gamma_coop.overcooked import EVENTS, Overcooked
from gamma_coop.partners.population import load_population
from gamma_coop.populations.dataset import played_trajectories
from test_stats_report import make_results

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
    agent = pop.agent("all")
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


@pytest.fixture(scope="module")
def distinct(played):
    """The population's members made distinct (untrained ones are all nearly uniform): each member's policy head
    scaled by its own factor; and, by hand, sum_t log pi_m(a_t | s_t) of every chunk under every member, [3, 8]."""
    pop, chunks = played
    params = pop.select("all")
    head = params["params"]["Dense_0"]
    head["kernel"] = head["kernel"] * jnp.array([1.0, 30.0, 100.0])[:, None, None]
    obs, actions, mask = Replayer(chunks.seqs, pop.net.obs, 100)(chunks.windows)
    per_member = []
    for m in range(3):
        p = jax.tree.map(lambda x: x[m], params)
        _, logits, _ = PolicyNet(pop.net).apply(p, jnp.zeros((800, 1)), obs.reshape(800, -1), jnp.zeros(800, bool))
        logp = np.asarray(jax.nn.log_softmax(logits)).reshape(8, 100, 6)
        per_member.append(np.take_along_axis(logp, np.asarray(actions)[..., None], -1)[..., 0].sum(1))
    return params, np.array(per_member, np.float64)


def mixture_by_hand(per_member, members) -> float:
    """Per-step log (1/|members|) sum_m prod_t pi_m(a_t | s_t) over the 8 chunks of 100 steps."""
    kept = per_member[list(members)]
    top = kept.max(0)
    return (top + np.log(np.exp(kept - top).mean(0))).sum() / 800


def test_mixture_likelihood_is_log_mean_of_member_chunk_likelihoods(played, distinct):
    (pop, chunks), (params, per_member) = played, distinct
    mixtures, single = population_log_likelihoods(pop.net, params, chunks,
                                                  {"all": np.ones(3, bool), "b, c": np.array([False, True, True])})
    assert mixtures["all"] == pytest.approx(mixture_by_hand(per_member, (0, 1, 2)), rel=1e-5)
    assert mixtures["b, c"] == pytest.approx(mixture_by_hand(per_member, (1, 2)), rel=1e-5)
    np.testing.assert_allclose(single, per_member.sum(1) / 800, rtol=1e-5)  # each member alone


def with_checkpoints(pop, checkpoints):
    return [dataclasses.replace(m, checkpoint=c) for m, c in zip(pop.members, checkpoints)]


def test_the_mixture_without_init_leaves_the_init_members_out(played, distinct):
    (pop, chunks), (params, per_member) = played, distinct
    baselines, _ = population_baselines(pop.net, params, with_checkpoints(pop, ("final", "init", "mid")), chunks)
    assert baselines["G_pop"] == pytest.approx(mixture_by_hand(per_member, (0, 1, 2)), rel=1e-5)  # b kept
    assert baselines["pop_without_init"] == pytest.approx(mixture_by_hand(per_member, (0, 2)), rel=1e-5)
    # dropping the init member b changes the full mixture, not the one without init, which it now equals
    without_b = jax.tree.map(lambda x: x[np.array([0, 2])], params)
    dropped, _ = population_baselines(pop.net, without_b, with_checkpoints(pop, ("final", "mid")), chunks)
    assert dropped["G_pop"] != pytest.approx(baselines["G_pop"], rel=1e-5)
    assert dropped["G_pop"] == pytest.approx(baselines["pop_without_init"], rel=1e-5)
    # no init members (or only init members): no distinct mixture without init
    assert dropped["pop_without_init"] is None
    only_init, _ = population_baselines(pop.net, params, with_checkpoints(pop, ("init",) * 3), chunks)
    assert only_init["pop_without_init"] is None and only_init["G_pop"] == pytest.approx(baselines["G_pop"])


def test_the_best_member_is_the_one_whose_policy_explains_the_chunks_best(played, distinct):
    (pop, chunks), (params, per_member) = played, distinct
    per_step = per_member.sum(1) / 800
    assert np.diff(np.sort(per_step)).min() > 1e-3  # distinct members, so picking another one shows
    for shift in range(3):  # the best member in every position
        order = np.roll(np.arange(3), shift)
        shuffled = jax.tree.map(lambda x: x[order], params)
        baselines, best = population_baselines(pop.net, shuffled, [pop.members[i] for i in order], chunks)
        assert best == pop.members[int(np.argmax(per_step))].id
        assert baselines["best_member"] == pytest.approx(per_step.max(), rel=1e-5)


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


def coverage_row(vae: float = -1.1, without_init: float | None = -1.2, best_member: float = -1.0) -> dict:
    return {"events": {"G_vae": {"recall": 0.6, "precision": 0.85, "nn_distance": 1.5},
                       "G_pop": {"recall": 0.5, "precision": 1.0, "nn_distance": 2.0}},
            "latent": {g: {"recall": 0.7, "precision": 0.9, "nn_distance": 0.2} for g in ("G_vae", "G_pop")},
            "log_likelihood": {"G_vae": vae, "G_pop": -1.3, "pop_without_init": without_init,
                               "best_member": best_member},
            "best_member": "seed3-final"}


def test_the_verdict_needs_every_part():
    row = coverage_row()
    assert verdict(row, {"G_vae": 95.0, "G_pop": 100.0})["holds"]
    assert not verdict(row, {"G_vae": 80.0, "G_pop": 100.0})["holds"]         # not competent
    row["events"]["G_vae"]["precision"] = 0.7
    assert not verdict(row, {"G_vae": 95.0, "G_pop": 100.0})["precision"]    # noise would not count


def test_the_stricter_baselines_have_verdicts_of_their_own_outside_the_claim():
    returns = {"G_vae": 95.0, "G_pop": 100.0}
    beats_all = verdict(coverage_row(vae=-0.9), returns)
    assert beats_all["likelihood_vs_pop_without_init"] and beats_all["likelihood_vs_best_member"]
    between = verdict(coverage_row(vae=-1.1, without_init=-1.2, best_member=-1.0), returns)
    assert between["likelihood"] and between["likelihood_vs_pop_without_init"]
    assert not between["likelihood_vs_best_member"] and between["holds"]  # the claim is G_pop's, as before
    below = verdict(coverage_row(vae=-1.25, without_init=-1.2), returns)
    assert below["likelihood"] and not below["likelihood_vs_pop_without_init"]
    assert verdict(coverage_row(without_init=None), returns)["likelihood_vs_pop_without_init"] is None


def coverage_result(init_members: int, without_init: float | None, vae: float = -1.1) -> dict:
    row = coverage_row(vae=vae, without_init=without_init)
    result = {"k": 5, "iw_samples": 32, "chunk": 100, "episodes": 20, "chunks": {"H_heldout": 40},
              "return": {"G_vae": 95.0, "G_pop": 100.0}, "train_members": 6, "init_members": init_members,
              "references": {"H_heldout": row}}
    return {**result, "verdict": {"H_heldout": verdict(row, result["return"])}}


def test_the_report_shows_the_stricter_baselines_beside_the_full_mixture(tmp_path):
    doc = make_results()
    curve = [{"epoch": e, "val_kl": 10.0 * e, "beta": 0.1} for e in (1, 2)]
    vae = {"kl_target": 32.0, "served": {"epoch": 2, "kl": 20.0, "ll": -1.1}, "trajectories": 100, "epochs": 2,
           "max_val_kl": 20.0, "wall_s": 5.0, "curve": curve}
    doc["vaes"] = {"fcp": vae, "mep": vae, "old": vae}
    old = coverage_result(0, None)  # measured before the stricter baselines existed
    old["references"]["H_heldout"]["log_likelihood"] = {"G_vae": -1.1, "G_pop": -1.3}
    old["verdict"]["H_heldout"] = {k: v for k, v in old["verdict"]["H_heldout"].items()
                                   if not k.startswith("likelihood_vs")}
    doc["coverage"] = {"fcp": coverage_result(2, -1.2), "mep": coverage_result(0, None, vae=-1.25), "old": old}
    write_report(doc, tmp_path)
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    fcp, mep, old_md = (md.split(f"### VAE {name}")[1].split("###")[0] for name in ("fcp", "mep", "old"))
    assert "| H_heldout (40) | G_pop | 0.500 | 1.000 | 2.00 | 0.700 | 0.900 | -1.300 | 100.0 |  |" in fcp
    assert "| H_heldout (40) | mixture without init |  |  |  |  |  | -1.200 |  | **VAE higher: yes** |" in fcp
    assert "| H_heldout (40) | best member seed3-final |  |  |  |  |  | -1.000 |  | VAE higher: no |" in fcp
    # no init members: the mixture without init is the full one, said so, with no verdict of its own
    assert ("| H_heldout (40) | mixture without init |  |  |  |  |  | same as full (no init members) |  |  |"
            in mep)
    assert "mixture without init" not in old_md and "| H_heldout (40) | G_pop |" in old_md
    assert claim_text(doc["coverage"]["fcp"]["verdict"]["H_heldout"]) == (
        "holds (log-lik above mixture without init: yes, best member: no)")
    assert claim_text(doc["coverage"]["mep"]["verdict"]["H_heldout"]) == "holds (log-lik above best member: no)"
    assert claim_text(old["verdict"]["H_heldout"]) == "holds"
