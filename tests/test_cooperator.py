"""Cooperators: partner sources, PPO-BC's self-play warm-up, MEP's prioritised sampling, the z-conditioned
Cooperator's online inference and the rollout's `hear` hook."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.cooperator.train import CooperatorJob, partner_schedule, self_play_prob
from gamma_coop.generative.vae import VAE
from gamma_coop.nets import NetConfig
from gamma_coop.nets.policy import with_context
from gamma_coop.nets.vae import VAEConfig, encode, init_vae
from gamma_coop.overcooked import INTERACT, STAY, Overcooked
from gamma_coop.partners import Partner, constant_partner, mix_partners
from gamma_coop.partners import Agent
from gamma_coop.partners.rollout import play
from gamma_coop.partners.zcond import online_encoder, zcond_partner
from gamma_coop.populations.selfplay import prioritised_probs
from gamma_coop.rl.loop import init_runs
from gamma_coop.rl.ppo import EnvKind, PPOConfig, Scenario, make_trainer
from gamma_coop.sources import PartnerSource

TINY = PPOConfig(num_envs=8, num_steps=16, horizon=16, total_steps=8 * 16 * 2, epochs=1, minibatches=2,
                 updates_per_call=2, net=NetConfig(obs="featurized", hidden=(16,)))


def test_warmup_share_falls_linearly_to_zero():
    assert [self_play_prob(s, 100) for s in (0, 25, 100, 500)] == [1.0, 0.75, 0.0, 0.0]
    assert self_play_prob(0, 0) == 0.0


def _partner_episodes(self_play: float):
    partner = mix_partners([constant_partner(STAY), constant_partner(INTERACT)])
    params = (jnp.zeros((1, 1)), jnp.zeros((1, 1)))
    trainer = make_trainer(TINY, Overcooked("cramped_room"), Scenario((EnvKind("coop", partner=True),)), partner)
    runner = init_runs(trainer, jax.random.PRNGKey(0)[None], params)
    runner = runner.replace(self_play_prob=jnp.full(1, self_play))
    _, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(0, None, None)))(runner, params, None)
    return np.asarray(metrics["partner_episodes"])[0].sum(-1), np.asarray(metrics["episodes"])[0].sum(-1)


def test_self_play_episodes_replace_partner_episodes():
    partner_eps, eps = _partner_episodes(1.0)
    # the first update's episodes were drawn at init (no self-play); every later one is self-play
    assert partner_eps[0] == eps[0] == TINY.num_envs and partner_eps[1] == 0 and eps[1] == TINY.num_envs
    partner_eps, eps = _partner_episodes(0.0)
    np.testing.assert_array_equal(partner_eps, eps)


def test_prioritised_schedule_draws_the_worst_partners_most():
    job = CooperatorJob("MEP", "cramped_room", PartnerSource.parse("population:x"), TINY, seeds=2, prioritised=True)
    schedule = partner_schedule(job)
    partner = mix_partners([constant_partner(STAY)] * 3)
    trainer = make_trainer(TINY, Overcooked("cramped_room"), Scenario((EnvKind("coop", partner=True),)), partner)
    params = (jnp.zeros((1, 1)),) * 3
    runner = init_runs(trainer, jax.random.split(jax.random.PRNGKey(0), 2), params)
    call = {"partner_returns": [10.0, 50.0, 0.0], "partner_episodes": [4, 4, 0]}
    other = {"partner_returns": [60.0, 10.0, 30.0], "partner_episodes": [2, 2, 2]}
    runner, _, _ = schedule(runner, 1, [[call, other]])
    probs = np.asarray(runner.partner_probs)
    np.testing.assert_allclose(probs[0], prioritised_probs([10.0, 50.0, 0.0]))  # partner 2 unmet: drawn most
    np.testing.assert_allclose(probs[1], prioritised_probs([60.0, 10.0, 30.0]))
    assert probs[0].argmax() == 2 and probs[1].argmax() == 1


def _tiny_vae():
    net = VAEConfig(torso="mlp", obs="featurized", hidden=(8,), cond=8, gru=8, latent=3)
    params = init_vae(net, jax.random.PRNGKey(0), jnp.zeros(96))
    return VAE(None, "cramped_room", "old", 400, net, params, {})


def test_online_inference_equals_the_encoder_on_the_history():
    """Feeding the partner's steps one by one gives, after each step, q's mean over the history so far."""
    vae = _tiny_vae()
    context = online_encoder(vae.net)
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.normal(size=(1, 7, 96)), jnp.float32)
    actions = jnp.asarray(rng.integers(0, 6, (1, 7)), jnp.int32)
    state = context.init()
    np.testing.assert_array_equal(context.features(state), np.zeros(3))  # nothing seen: the prior's mean
    for t in range(7):
        state = context.update(vae.params["encoder"], state, obs[0, t], actions[0, t])
        mean, _ = encode(vae.net, vae.params["encoder"], obs[:, :t + 1], actions[:, :t + 1], jnp.ones((1, t + 1), bool))
        np.testing.assert_allclose(context.features(state), mean[0], rtol=1e-5, atol=1e-6)


def test_context_joins_flat_and_grid_observations():
    z = jnp.arange(3.0)[None]
    assert with_context(jnp.zeros((1, 96)), z).shape == (1, 99)
    grid = with_context(jnp.zeros((1, 5, 4, 26), jnp.uint8), z)
    assert grid.shape == (1, 5, 4, 29)
    np.testing.assert_array_equal(grid[0, 2, 1, 26:], [0.0, 1.0, 2.0])


def test_rollout_lets_a_partner_hear_the_other_players_last_action():
    """A mimic that plays what it last heard: STAY first, then the other player's previous action."""
    mimic = Partner("mimic", 1, lambda params, key: jnp.asarray(STAY, jnp.int32),
                    lambda params, heard, obs, key: (heard, heard), "featurized",
                    hear_obs="featurized", hear=lambda params, state, other_obs, other_action: other_action)
    env = Overcooked("cramped_room", horizon=6)
    _, _, (_, joint) = play(env, Agent(mimic, jnp.zeros((1, 1))), Agent(constant_partner(INTERACT), jnp.zeros((1, 1))),
                            np.zeros((2, 2), int), jax.random.PRNGKey(0), record=True)
    np.testing.assert_array_equal(np.asarray(joint)[:, 0, 0], [STAY] + [INTERACT] * 5)
    with pytest.raises(ValueError, match="watch"):
        mix_partners([mimic, mimic])
    with pytest.raises(ValueError, match="watches"):
        make_trainer(dataclasses.replace(TINY), env, Scenario((EnvKind("coop", partner=True),)), mimic)


def test_zconditioned_trainer_runs_and_feeds_the_encoder_the_partners_steps():
    vae = _tiny_vae()
    context = online_encoder(vae.net)
    partner = constant_partner(INTERACT)
    trainer = make_trainer(TINY, Overcooked("cramped_room"), Scenario((EnvKind("coop", partner=True),)), partner,
                           context=context, context_params=vae.params["encoder"])
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0), jnp.zeros((1, 1)))
    runner, _ = jax.jit(trainer.train)(runner, jnp.zeros((1, 1)), None)
    # slot A watches slot B (the partner); after a rollout its estimate is q's mean over the partner's steps
    z = np.asarray(runner.context[1])[:, 0]
    assert z.shape == (TINY.num_envs, 3) and np.all(np.isfinite(z)) and np.any(z != 0)


def test_zconditioned_cooperator_plays_as_a_partner_with_its_encoder_params_as_an_argument():
    """One Partner per network shape (so loading another Cooperator reuses the compiled rollout), and the
    encoder's params are read at play time: other params, other inferred z, other actions."""
    vae = _tiny_vae()
    env = Overcooked("cramped_room", horizon=40)
    trainer = make_trainer(TINY, env, Scenario((EnvKind("coop", partner=True),)), constant_partner(INTERACT),
                           context=online_encoder(vae.net), context_params=vae.params["encoder"])
    policy = jax.jit(trainer.init)(jax.random.PRNGKey(0), jnp.zeros((1, 1))).params
    policy["params"]["Dense_0"]["kernel"] = policy["params"]["Dense_0"]["kernel"] * 1000  # PPO's init: logits ~ 0
    policy = jax.tree.map(lambda p: p[None], policy)
    partner = zcond_partner(trainer.net.cfg, 1, online_encoder(vae.net))
    assert partner is zcond_partner(trainer.net.cfg, 1, online_encoder(_tiny_vae().net))
    # an encoder whose estimate is far from the first one's, so the policy's inputs differ clearly
    other_encoder = jax.tree.map(lambda x: x, vae.params["encoder"])
    other_encoder["params"]["mean"]["bias"] = other_encoder["params"]["mean"]["bias"] + 50.0

    def actions(encoder_params):
        cooperator = Agent(partner, {"policy": policy, "context": encoder_params})
        _, _, (_, joint) = play(env, cooperator, Agent(constant_partner(INTERACT), jnp.zeros((1, 1))),
                                np.zeros((4, 2), int), jax.random.PRNGKey(2), record=True)
        return np.asarray(joint)[:, :, 0]

    np.testing.assert_array_equal(actions(vae.params["encoder"]), actions(vae.params["encoder"]))
    assert not np.array_equal(actions(vae.params["encoder"]), actions(other_encoder))


def test_a_zoo_agent_trains_a_cooperator(tmp_path):
    """A zoo entry is a population, so a Cooperator trains with it as with any population:DIR."""
    from gamma_coop.cooperator.train import train_cooperator
    job = CooperatorJob("PPO-BC", "cramped_room", PartnerSource.parse("zoo:cramped_room/bc_test"), TINY, seeds=1)
    pop, result = train_cooperator(job, tmp_path / "coop")
    assert pop.manifest["cooperator"]["source"] == "zoo:cramped_room/bc_test"
    assert sum(sum(row[0]["partner_episodes"]) for row in result.history) > 0  # it played with the zoo agent
