"""PPO and the partner interface: GAE by hand, scenarios, partner mixing, recurrent chunks, the MEP bonus."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.nets import NetConfig, PolicyNet
from gamma_coop.overcooked import INTERACT, STAY, Overcooked
from gamma_coop.partners import Agent, constant_partner, mix_partners, policy_partner, random_partner
from gamma_coop.partners.rollout import evaluate_pair, play
from gamma_coop.populations.selfplay import population_entropy_bonus, prioritised_probs
from gamma_coop.rl.loop import init_runs
from gamma_coop.rl.losses import explained_variance, gae
from gamma_coop.rl.ppo import SELF_PLAY, EnvKind, PPOConfig, Scenario, make_trainer, shaping_weight

TINY = PPOConfig(num_envs=4, num_steps=16, horizon=16, total_steps=64 * 2, epochs=1, minibatches=2,
                 updates_per_call=2, net=NetConfig(obs="featurized", hidden=(16,)))


def test_gae_matches_a_hand_computation():
    rng = np.random.default_rng(0)
    T, gamma, lam = 6, 0.9, 0.8
    v, r = rng.normal(size=(T, 1, 2)), rng.normal(size=(T, 1, 2))
    d = np.array([0, 0, 1, 0, 0, 0], np.float32)[:, None]
    last = rng.normal(size=(1, 2))
    adv, target = gae(jnp.asarray(v), jnp.asarray(r), jnp.asarray(d), jnp.asarray(last), gamma, lam)
    expect = np.zeros((T, 1, 2))
    running, next_v = np.zeros((1, 2)), last
    for t in reversed(range(T)):
        live = 1 - d[t][:, None]
        delta = r[t] + gamma * next_v * live - v[t]
        running = delta + gamma * lam * live * running
        expect[t], next_v = running, v[t]
    np.testing.assert_allclose(adv, expect, rtol=1e-5)
    np.testing.assert_allclose(target, expect + v, rtol=1e-5)


def test_scenario_splits_envs_by_fraction():
    s = Scenario((SELF_PLAY, EnvKind("xp", partner=True), EnvKind("mp", mixed=True)), (1, 1, 2))
    assert list(s.env_kinds(8)) == [0, 0, 1, 1, 2, 2, 2, 2]
    assert list(np.bincount(s.env_kinds(10))) == [3, 2, 5]  # floors, remainder to the first kind
    assert s.needs_partner and s.num_values == 1


def test_config_rejects_inconsistent_settings():
    with pytest.raises(ValueError, match="chunk_len"):
        dataclasses.replace(TINY, chunk_len=5)
    with pytest.raises(ValueError, match="minibatches"):
        dataclasses.replace(TINY, minibatches=3)
    with pytest.raises(ValueError, match="value_loss"):
        dataclasses.replace(TINY, value_loss="l1")


def test_the_cnn_torsos_convolution_is_flaxs_with_the_same_parameters():
    """Conv3x3 (a matmul over shifted copies, fast inside XLA:CPU's loops) against nn.Conv: the same parameter
    tree and initial values, and the same outputs on a non-square grid (a swapped or mis-padded shift differs)."""
    import flax.linen as nn
    from gamma_coop.nets.policy import Conv3x3
    init = nn.initializers.orthogonal(np.sqrt(2))
    x = jax.random.normal(jax.random.PRNGKey(1), (3, 7, 5, 6))
    ours, flax_conv = Conv3x3(4, init), nn.Conv(4, (3, 3), padding="SAME", kernel_init=init)
    params = ours.init(jax.random.PRNGKey(0), x)
    reference = flax_conv.init(jax.random.PRNGKey(0), x)
    assert jax.tree.structure(params) == jax.tree.structure(reference)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(reference)))
    params = jax.tree.map(lambda p: p + jax.random.normal(jax.random.PRNGKey(2), p.shape), params)  # a bias too
    np.testing.assert_allclose(ours.apply(params, x), flax_conv.apply(params, x), rtol=1e-5, atol=1e-5)
    # and the names nn.Conv had in the torso, so saved CNN policies load as they are
    net = PolicyNet(NetConfig(torso="cnn", hidden=(8,), channels=(4, 4)))
    saved = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 1)), jnp.zeros((1, 5, 4, 26)), jnp.zeros(1, bool))
    assert sorted(saved["params"]["actor"]) == ["Conv_0", "Conv_1", "Dense_0"]


@pytest.mark.parametrize("net", [TINY.net, NetConfig(torso="cnn", hidden=(16,), channels=(4, 4), gru=8, activation="relu")])
def test_training_updates_params_and_is_deterministic(net):
    cfg = dataclasses.replace(TINY, net=net, chunk_len=4 if net.gru else 1, value_norm=bool(net.gru),
                              value_loss="huber" if net.gru else "clipped")
    trainer = make_trainer(cfg, Overcooked("cramped_room"))
    train = jax.jit(trainer.train)
    runs = []
    for _ in range(2):
        runner = jax.jit(trainer.init)(jax.random.PRNGKey(3))
        after, metrics = train(runner)
        runs.append(after)
    before = jax.tree.leaves(runner.params)
    assert any(not np.array_equal(a, b) for a, b in zip(before, jax.tree.leaves(runs[0].params)))
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(runs[0]), jax.tree.leaves(runs[1])))
    assert np.all(np.isfinite(np.asarray(metrics["policy_loss"])))
    assert int(runs[0].update) == cfg.updates_per_call
    assert int(runs[0].env_steps) == cfg.updates_per_call * cfg.steps_per_update
    # one episode of 16 steps per env and update
    np.testing.assert_array_equal(np.asarray(metrics["episodes"])[:, 0], cfg.num_envs)
    clip = np.asarray(metrics["clip_fraction"])
    assert np.all((clip >= 0) & (clip <= 1)) and np.all(np.asarray(metrics["explained_variance"]) <= 1)


def test_explained_variance_against_numpy():
    rng = np.random.default_rng(0)
    targets = rng.normal(size=(6, 3, 2))
    mask = (rng.random((6, 3, 2)) < 0.7).astype(np.float32)
    values = targets + 0.5 * rng.normal(size=targets.shape)
    t, v = targets[mask > 0], values[mask > 0]
    assert float(explained_variance(values, targets, mask)) == pytest.approx(1 - np.var(t - v) / np.var(t), rel=1e-5)
    assert float(explained_variance(targets, targets, mask)) == pytest.approx(1.0)
    assert float(explained_variance(np.full_like(targets, t.mean()), targets, mask)) == pytest.approx(0.0, abs=1e-6)


def test_shaping_weight_anneals_to_zero():
    cfg = dataclasses.replace(TINY, shaping_horizon=128)
    trainer = make_trainer(cfg, Overcooked("cramped_room"))
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    _, metrics = jax.jit(trainer.train)(runner)
    np.testing.assert_allclose(np.asarray(metrics["shaping_weight"]), [0.5, 0.0])
    steps = jnp.array([0, 1, 2, 3, 4, 8])  # linear from 1 to 0 over the horizon, then 0, for any horizon
    np.testing.assert_allclose(shaping_weight(dataclasses.replace(TINY, shaping_horizon=4), steps),
                               [1, 0.75, 0.5, 0.25, 0, 0])
    np.testing.assert_allclose(shaping_weight(dataclasses.replace(TINY, shaping_horizon=1), steps), [1, 0, 0, 0, 0, 0])


def test_partners_drawn_per_episode_from_partner_probs():
    cfg = dataclasses.replace(TINY, num_envs=64, minibatches=4)
    partner = mix_partners([constant_partner(STAY), constant_partner(INTERACT), random_partner()])
    params = (jnp.zeros((1, 1)), jnp.zeros((1, 1)), jnp.zeros((1, 1)))
    trainer = make_trainer(cfg, Overcooked("cramped_room"), Scenario((EnvKind("coop", partner=True),)), partner)
    runner = init_runs(trainer, jax.random.PRNGKey(0)[None], params)
    runner = runner.replace(partner_probs=jnp.array([[0.0, 1.0, 0.0]]))
    _, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(0, None, None)))(runner, params, None)
    counts = np.asarray(metrics["partner_episodes"])[0]
    # the first update's episodes were drawn at init (uniform); every later episode is partner 1
    assert counts[0].sum() == 64 and counts[1][1] == 64


def test_one_batch_mixes_different_partners_per_env():
    env = Overcooked("cramped_room")
    mixed = mix_partners([constant_partner(STAY), constant_partner(INTERACT), constant_partner(0)])
    agent = Agent(mixed, (jnp.zeros((1, 1)),) * 3)
    ids = np.array([[0, 1], [1, 2], [2, 0], [0, 0]])
    _, _, (states, joint) = play(env, agent, agent, ids, jax.random.PRNGKey(0), record=True)
    expected = np.array([STAY, INTERACT, 0])[ids]  # [E, 2]
    np.testing.assert_array_equal(np.asarray(joint), np.broadcast_to(expected, (env.horizon, 4, 2)))


def test_idle_partners_score_nothing_and_pairs_report_both_seats():
    env = Overcooked("cramped_room", horizon=50)
    stay = Agent(constant_partner(STAY), jnp.zeros((1, 1)))
    rnd = Agent(random_partner(), jnp.zeros((1, 1)))
    result = evaluate_pair(env, stay, rnd, 4, jax.random.PRNGKey(0))
    assert result.mean == 0.0 and len(result.returns) == 8 and result.se == 0.0


def test_policy_partner_plays_its_argmax_when_greedy():
    net = NetConfig(obs="featurized", hidden=(8,))
    module = PolicyNet(net)
    params = module.init(jax.random.PRNGKey(0), jnp.zeros((1, 1)), jnp.zeros((1, 96)), jnp.ones(1, bool))
    partner = policy_partner(net, 1, greedy=True)
    obs = jax.random.normal(jax.random.PRNGKey(1), (96,))
    action, _ = partner.act(params, partner.init(params, None), obs, jax.random.PRNGKey(2))
    _, logits, _ = module.apply(params, jnp.zeros((1, 1)), obs[None], jnp.zeros(1, bool))
    assert int(action) == int(jnp.argmax(logits[0]))


def test_mep_bonus_is_minus_log_of_the_population_mean_policy():
    net = NetConfig(obs="featurized", hidden=(8,))
    module = PolicyNet(net)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    members = [module.init(k, jnp.zeros((1, 1)), jnp.zeros((1, 96)), jnp.ones(1, bool)) for k in keys]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *members)
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 96))
    actions = jnp.array([0, 1, 2, 3, 5])
    bonus = population_entropy_bonus(module, 0.01)(stacked, obs, actions)
    probs = np.mean([np.asarray(jax.nn.softmax(module.apply(p, jnp.zeros((5, 1)), obs, jnp.zeros(5, bool))[1]))
                     for p in members], 0)
    np.testing.assert_allclose(bonus, -0.01 * np.log(probs[np.arange(5), actions]), rtol=1e-4)
    with pytest.raises(ValueError, match="feed-forward"):
        population_entropy_bonus(PolicyNet(dataclasses.replace(net, gru=4)), 0.01)


def test_prioritised_sampling_favours_the_worst_partners():
    p = prioritised_probs([100.0, 10.0, 50.0])
    # ranks of 1/R: 100 -> 1, 50 -> 2, 10 -> 3; weights 1, 8, 27
    np.testing.assert_allclose(p, np.array([1, 27, 8]) / 36)
