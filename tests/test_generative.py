"""Datasets, replay of windows, behaviour cloning, the VAE (ELBO, KL-target selection, partners, fine-tuning)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.artifacts import CheckpointError
from gamma_coop.data import load_trajectories, replay_states, save_trajectories
from gamma_coop.data.sequences import Replayer, covering_windows, random_windows, to_sequences
from gamma_coop.generative.adapt import encode_windows, finetune, marginal_log_likelihood
from gamma_coop.generative.partner import vae_agent
from gamma_coop.generative.vae import VAETrainConfig, elbo_terms, gaussian_kl, load_vae, select_epochs, train_vae
from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.nets.vae import Decoder, Encoder, VAEConfig, init_vae
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import policy_partner, random_partner
from gamma_coop.partners import Agent
from gamma_coop.partners.bc import BCConfig, bc_samples, split_sequences, train_bc
from gamma_coop.partners.rollout import play
from gamma_coop.populations.dataset import collect, pair_schedule

TINY = VAEConfig(torso="mlp", obs="featurized", hidden=(16,), cond=8, gru=16, latent=3)


@pytest.fixture(scope="module")
def env():
    return Overcooked("cramped_room", horizon=150)


@pytest.fixture(scope="module")
def dataset(env):
    """12 episodes of two random-policy 'members' (untrained nets), as stored trajectories."""
    net = NetConfig(obs="featurized", hidden=(8,))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    params = jax.tree.map(lambda *x: jnp.stack(x), *[
        PolicyNet(net).init(k, jnp.zeros((1, 1)), jnp.zeros((1, 96)), jnp.ones(1, bool)) for k in keys])
    agent = Agent(policy_partner(net, 2), params)
    return collect(env, agent, ["m0", "m1"], 12, jax.random.PRNGKey(1), meta={"source": "test", "split": "train"},
                   batch=5)


def test_pair_schedule_covers_every_ordered_pair_evenly():
    ids = pair_schedule(3, 20, np.random.default_rng(0))
    counts = np.zeros((3, 3), int)
    np.add.at(counts, (ids[:, 0], ids[:, 1]), 1)
    assert counts.sum() == 20 and counts.min() >= 2 and counts.max() <= 3


def test_collected_trajectories_replay_to_their_rewards_and_survive_the_store(env, dataset, tmp_path):
    assert len(dataset) == 12 and {tuple(t.meta["members"]) for t in dataset} <= {
        ("m0", "m0"), ("m0", "m1"), ("m1", "m0"), ("m1", "m1")}
    path = save_trajectories(tmp_path / "d.npz", dataset)
    loaded = load_trajectories(path)
    for t, u in zip(dataset, loaded):
        _, rewards, _ = replay_states(env, u.start, u.actions)
        np.testing.assert_array_equal(np.asarray(rewards), t.rewards)
        np.testing.assert_array_equal(u.actions, t.actions)


def test_windows_replay_exactly_the_recorded_observations(env, dataset):
    seqs = to_sequences(dataset, env)
    chunk = 40  # 150 steps: 3 full windows + one moved back with a skip
    windows = covering_windows(seqs, chunk)
    obs, actions, mask = Replayer(seqs, "featurized", chunk).materialize(windows)
    assert mask.sum() == 2 * seqs.lengths.sum()
    for r in (0, 7):
        states, _, _ = replay_states(env, dataset[r].start, dataset[r].actions)
        before = jax.tree.map(lambda s0, s: jnp.concatenate([s0[None], s[:-1]]), dataset[r].start, states)
        expected = np.asarray(jax.vmap(env.featurized_obs)(before))
        for p in (0, 1):
            sel = (windows[:, 0] == r) & (windows[:, 1] == p)
            np.testing.assert_array_equal(obs[sel][mask[sel]], expected[:, p])
            np.testing.assert_array_equal(actions[sel][mask[sel]], dataset[r].actions[:, p])
    rand = random_windows(np.random.default_rng(0), seqs, chunk)
    assert rand[:, 2].max() <= 150 - chunk and (rand[:, 3] == 0).all() and len(rand) == len(windows)


@pytest.mark.parametrize("encoding", ["featurized", "lossless"])
def test_cached_observations_give_the_replayed_windows(env, dataset, encoding):
    """Training gathers windows from observations computed once; they must be the replayed ones, on covering
    windows (skips, the moved last window) and on random ones."""
    seqs = to_sequences(dataset, env)
    cached, replayed = Replayer(seqs, encoding, 40, cached=True), Replayer(seqs, encoding, 40)
    assert cached.cached and not replayed.cached
    assert not Replayer(seqs, encoding, 40, cached=True, cache_bytes=1000).cached  # too big: replay instead
    for windows in (covering_windows(seqs, 40), random_windows(np.random.default_rng(3), seqs, 40)):
        (o1, a1, m1), (o2, a2, m2) = cached.materialize(windows), replayed.materialize(windows)
        np.testing.assert_array_equal(m1, m2)
        assert o1.dtype == o2.dtype and m1.sum() > 0.9 * m1.size
        np.testing.assert_array_equal(o1[m1], o2[m2])
        np.testing.assert_array_equal(a1[m1], a2[m2])


def _stepwise_logits(cfg, params, obs, actions, z):
    """Encoder and decoder run one step at a time by hand (no scan, no masking)."""
    B, T = actions.shape
    h = jnp.zeros((B, cfg.gru))
    for t in range(T):
        h, mean, log_std = Encoder(cfg).apply(params["encoder"], h, obs[:, t], actions[:, t])
    h = jnp.zeros((B, cfg.gru))
    logits = []
    for t in range(T):
        h, lg = Decoder(cfg).apply(params["decoder"], h, obs[:, t], z(mean, log_std))
        logits.append(lg)
    return np.asarray(mean), np.asarray(log_std), np.asarray(jnp.stack(logits, 1))


def test_elbo_matches_a_hand_computation():
    obs = jax.random.normal(jax.random.PRNGKey(0), (2, 5, 96))
    actions = jnp.array([[0, 1, 2, 3, 4], [5, 5, 4, 0, 1]])
    mask = jnp.ones((2, 5), bool)
    params = init_vae(TINY, jax.random.PRNGKey(1), obs[0, 0])
    key = jax.random.PRNGKey(2)
    recon, kl = elbo_terms(TINY, params, obs, actions, mask, key)
    eps = np.asarray(jax.random.normal(key, (2, TINY.latent)))
    mean, log_std, logits = _stepwise_logits(TINY, params, obs, actions, lambda m, s: m + jnp.exp(s) * eps)
    logp = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    hand_recon = np.take_along_axis(logp, np.asarray(actions)[..., None], -1)[..., 0].sum(1)
    var = np.exp(2 * log_std)
    hand_kl = 0.5 * (mean ** 2 + var - 1 - np.log(var)).sum(1)
    np.testing.assert_allclose(np.asarray(recon), hand_recon, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(kl), hand_kl, rtol=1e-5)
    # known values, and a Monte-Carlo check of the closed form
    assert float(gaussian_kl(jnp.array([1.0, 0.0]), jnp.zeros(2))) == pytest.approx(0.5)
    m, s = jnp.array([0.3, -1.0]), jnp.array([-0.5, 0.2])
    z = m + jnp.exp(s) * jax.random.normal(jax.random.PRNGKey(3), (200_000, 2))
    log_q = jax.scipy.stats.norm.logpdf(z, m, jnp.exp(s)).sum(-1)
    log_p = jax.scipy.stats.norm.logpdf(z).sum(-1)
    assert float(jnp.mean(log_q - log_p)) == pytest.approx(float(gaussian_kl(m, s)), abs=0.02)


def test_masked_steps_do_not_change_the_posterior():
    obs = jax.random.normal(jax.random.PRNGKey(0), (1, 6, 96))
    actions = jnp.array([[0, 1, 2, 3, 4, 5]])
    params = init_vae(TINY, jax.random.PRNGKey(1), obs[0, 0])
    from gamma_coop.nets.vae import encode
    short = encode(TINY, params["encoder"], obs[:, :4], actions[:, :4], jnp.ones((1, 4), bool))[0]
    padded = encode(TINY, params["encoder"], obs, actions, jnp.array([[1, 1, 1, 1, 0, 0]], bool))[0]
    np.testing.assert_allclose(np.asarray(short), np.asarray(padded), atol=1e-6)


def test_windows_are_encoded_in_padded_batches_with_the_same_means(dataset):
    from gamma_coop.generative.vae import VAE
    from gamma_coop.nets.vae import encode
    seqs = to_sequences(dataset)
    params = init_vae(TINY, jax.random.PRNGKey(1), jnp.zeros(96))
    vae = VAE(None, "cramped_room", "old", 150, TINY, params, {})
    replay = Replayer(seqs, "featurized", 20)
    windows = random_windows(np.random.default_rng(0), seqs, 20)[:7]
    means = encode_windows(vae, replay, windows, batch=4)  # batches of 4 and 3 + 1 repeat
    assert means.shape == (7, TINY.latent)
    np.testing.assert_allclose(means, np.asarray(encode(TINY, params["encoder"], *replay(windows))[0]), atol=1e-5)
    assert encode_windows(vae, replay, windows[:0]).shape == (0, TINY.latent)


def test_kl_target_selection_by_hand():
    val_ll = [-1.5, -1.2, -1.0, -1.1, -0.9]
    val_kl = [50.0, 40.0, 30.0, 20.0, 35.0]
    assert select_epochs(val_ll, val_kl, (10, 22, 32, 46, 100)) == [None, 3, 2, 4, 4]
    # an epoch far under a target with a better likelihood is served only where no epoch lies in 0.7 - 1 x it
    val_ll, val_kl = val_ll + [-0.8], val_kl + [5.0]
    assert select_epochs(val_ll, val_kl, (10, 22, 32, 46, 100)) == [5, 3, 2, 4, 5]
    # the band is [band x t, t): a KL of exactly band x t is in it, a KL of exactly t is not (nor is it under t)
    val_ll, val_kl = [-0.1, -1.0, -0.2], [20.0, 10.0, 3.0]
    assert select_epochs(val_ll, val_kl, (20,), band=0.5) == [1]
    assert select_epochs(val_ll, val_kl, (20,), band=0.9) == [2]


def test_vae_trains_selects_resumes_and_serves_a_partner(env, dataset, tmp_path):
    seqs = to_sequences(dataset, env)
    cfg = VAETrainConfig(net=TINY, epochs=3, batch=8, chunk=50, kl_targets=(5, 1000), kl_target=1000, seed=0)
    vae = train_vae(seqs, cfg, tmp_path / "vae", source="test")
    assert vae.manifest["served"]["kl_target"] == 1000 and vae.manifest["served"]["epoch"] is not None
    rows = (tmp_path / "vae" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 4 and "val_accuracy" in rows[0] and "val_kl" in rows[0]
    with pytest.raises(CheckpointError, match="already holds a VAE"):
        train_vae(seqs, cfg, tmp_path / "vae", source="test")
    # a resumed finished run changes nothing; the same seed gives the same model
    again = train_vae(seqs, cfg, tmp_path / "vae", source="test", resume=True)
    other = train_vae(seqs, cfg, tmp_path / "vae2", source="test")
    for a, b in zip(jax.tree.leaves(vae.params), jax.tree.leaves(other.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), vae.params, again.params))
    (tmp_path / "vae" / "models.npz").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_vae(tmp_path / "vae")

    # the partner: a z per env and episode, deterministic given the key, GRU state per env
    agent = vae_agent(other)
    partner, params = agent.partner, agent.params
    ids = np.zeros((6, 2), int)
    r1, e1, _ = play(env, agent, Agent(random_partner(), jnp.zeros(1)), ids, jax.random.PRNGKey(5))
    r2, e2, _ = play(env, agent, Agent(random_partner(), jnp.zeros(1)), ids, jax.random.PRNGKey(5))
    np.testing.assert_array_equal(e1, e2)
    state = jax.vmap(partner.init, in_axes=(None, 0))(partner.select(params, 0), jax.random.split(jax.random.PRNGKey(0), 4))
    assert np.unique(np.asarray(state[0]), axis=0).shape[0] == 4 and not np.asarray(state[1]).any()
    fixed = dict(params, scale=jnp.zeros_like(params["scale"]), mean=jnp.full_like(params["mean"], 0.5))
    z, _ = partner.init(partner.select(fixed, 0), jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.asarray(z), 0.5)


def test_decoder_finetuning_keeps_the_encoder_and_adds_human_samplers(env, dataset, tmp_path):
    seqs = to_sequences(dataset, env)
    cfg = VAETrainConfig(net=TINY, epochs=2, batch=8, chunk=50, kl_targets=(1000,), kl_target=1000)
    base = train_vae(seqs.subset(range(6)), cfg, tmp_path / "base", source="test")
    tuned = finetune(base, seqs.subset(range(6, 12)), "dft", tmp_path / "dft", source="other", epochs=2)
    same = jax.tree.map(lambda a, b: bool(jnp.all(a == b)), base.params, tuned.params)
    assert all(jax.tree.leaves(same["encoder"])) and not all(jax.tree.leaves(same["decoder"]))
    samplers = json.loads((tmp_path / "dft" / "manifest.json").read_text())["samplers"]
    assert set(samplers) == {"human", "human_diag"} and samplers["human"]["std"] == [1.0] * TINY.latent
    mean, scale = tuned.sampler("human")
    assert mean.shape == (TINY.latent,)
    with pytest.raises(ValueError, match="no sampler"):
        base.sampler("human")
    # with a zero-width sampler every z is the mean, so K samples give the single-z likelihood
    held = seqs.subset(range(6, 12))
    one = marginal_log_likelihood(tuned, held, (mean, np.zeros_like(scale)), samples=1, key=jax.random.PRNGKey(0))
    many = marginal_log_likelihood(tuned, held, (mean, np.zeros_like(scale)), samples=4, key=jax.random.PRNGKey(1))
    assert one == pytest.approx(many, rel=1e-5) and one < 0


def test_behaviour_cloning_learns_a_deterministic_rule(env):
    """Agents who always play INTERACT in seat 0 and a random action in seat 1: BC of seat 0 gets ~100%."""
    from gamma_coop.data.store import Trajectory
    rng = np.random.default_rng(0)
    trajectories = []
    for e in range(8):
        actions = np.stack([np.full(150, 5), rng.integers(0, 6, 150)], 1).astype(np.int8)
        trajectories.append(Trajectory("cramped_room", env.dynamics, env.reset(jax.random.PRNGKey(e)), actions,
                                       np.zeros(150, np.float32)))
    seqs = to_sequences(trajectories, env)
    obs, actions, seq = bc_samples(seqs, "featurized")
    keep = seq % 2 == 0  # seat 0 only
    cfg = BCConfig(max_epochs=15, patience=3)
    result = train_bc(obs[keep], actions[keep], split_sequences(seq[keep], 0.25, np.random.default_rng(0)), cfg)
    assert result.val_accuracy > 0.99 and result.history[-1]["epoch"] + 1 == len(result.history)


def test_unstuck_rule_rules_out_the_actions_that_did_not_move():
    """A policy that always walks north into a wall: after 3 unmoved steps it must do something else."""
    net = NetConfig(obs="featurized", hidden=(4,), activation="relu")
    params = PolicyNet(net).init(jax.random.PRNGKey(0), jnp.zeros((1, 1)), jnp.zeros((1, 96)), jnp.ones(1, bool))

    def north(path, x):  # the actor head (the top-level Dense_0): logits = (20, 0, 0, 0, 0, 0) everywhere
        name = jax.tree_util.keystr(path)
        if not name.startswith("['params']['Dense_0']"):
            return x
        return jnp.zeros_like(x).at[0].set(20.0) if name.endswith("['bias']") else jnp.zeros_like(x)

    params = jax.tree_util.tree_map_with_path(north, params)
    obs = jnp.zeros(96).at[0].set(1.0).at[94:].set(jnp.array([2.0, 1.0]))  # facing north at (2, 1), never moving
    for unstuck, expect in ((3, [0, 0, 0, "not 0"]), (0, [0, 0, 0, 0])):
        partner = policy_partner(net, 1, unstuck_steps=unstuck)
        state = partner.init(params, jax.random.PRNGKey(0))
        for t, want in enumerate(expect):
            action, state = partner.act(params, state, obs, jax.random.PRNGKey(t))
            assert (int(action) != 0) if want == "not 0" else (int(action) == want)


def test_bc_and_vae_configs_validate():
    with pytest.raises(ValueError, match="kl_target"):
        VAETrainConfig(kl_targets=(7, 10), kl_target=32)
    with pytest.raises(ValueError, match="train must be"):
        VAETrainConfig(train="encoder")
    assert VAETrainConfig(epochs=5, beta_schedule="linear", beta_start=0.0).beta(4) == 1.0
    with pytest.raises(ValueError, match="beta_schedule"):
        VAETrainConfig(beta_schedule="cosine")
    with pytest.raises(ValueError, match="beta_control_band"):
        VAETrainConfig(beta_control_band=(0.9, 0.8))


def test_study_games_teach_only_their_human_seats(env, dataset):
    """A study export marks the human's seat; BC / VAE windows skip the agent's seat."""
    marked = [dataclasses.replace(t, meta={**t.meta, "human_seats": [1]}) for t in dataset[:2]] + dataset[2:4]
    windows = covering_windows(to_sequences(marked, env), 50)
    seats = {r: set(windows[windows[:, 0] == r, 1]) for r in range(4)}
    assert seats == {0: {1}, 1: {1}, 2: {0, 1}, 3: {0, 1}}
