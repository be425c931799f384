"""The reward the learner is trained on, read from the rollout the update uses: sparse + w(t) x shaped with the
annealed weight w(t) = max(0, 1 - env steps / shaping_horizon); CoMeDi's cross-play envs on the negated sparse
reward alone (loss weight 0.25, critic head 1), its mixed play on its own head."""

import jax
import numpy as np

from gamma_coop.nets import NetConfig
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import random_partner
from gamma_coop.populations.comedi import ComediJob
from gamma_coop.rl.ppo import PPOConfig, Scenario, make_trainer
from gamma_coop.sources import PartnerSource

CFG = PPOConfig(num_envs=24, num_steps=100, horizon=100, total_steps=4800, epochs=1, minibatches=2,
                updates_per_call=1, shaping_horizon=4800, net=NetConfig(obs="featurized", hidden=(8,)))


def _rollouts(scenario: Scenario, partner=None, calls: int = 2, partner_params=None):
    """The Transitions of `calls` consecutive rollouts, each followed by the update train makes."""
    trainer = make_trainer(CFG, Overcooked("cramped_room"), scenario, partner)
    if partner is not None and partner_params is None:
        partner_params = jax.numpy.zeros((1, 1))
    runner = trainer.init(jax.random.PRNGKey(0), partner_params)
    rollout, train = jax.jit(trainer.rollout), jax.jit(trainer.train)
    out = []
    for _ in range(calls):
        out.append(jax.tree.map(np.asarray, rollout(runner, partner_params)[1]))
        runner, _ = train(runner, partner_params)  # the same rollout (same key), then the update
    return trainer, out


def _weights(call: int) -> np.ndarray:
    """w at each rollout step of update `call`: env steps counted before the step, E per step."""
    steps = (call * CFG.num_steps + np.arange(CFG.num_steps)) * CFG.num_envs
    return np.clip(1.0 - steps / CFG.shaping_horizon, 0.0, 1.0)


def test_self_play_trains_on_sparse_plus_annealed_shaped_reward():
    _, calls = _rollouts(Scenario())
    for call, traj in enumerate(calls):
        w = _weights(call)[:, None, None]
        np.testing.assert_allclose(traj.reward, traj.sparse[..., None] + w * traj.shaped, rtol=1e-5, atol=1e-6)
        assert w.min() < w.max() < 1.0 or call == 0
    shaped = np.concatenate([t.shaped for t in calls])
    assert (shaped > 0).sum() > 10  # the check saw shaped rewards at several weights


def test_comedi_kinds_train_on_their_own_rewards_weights_and_heads():
    job = ComediJob("cramped_room", CFG)
    trainer, calls = _rollouts(job.scenario(), random_partner())
    kinds = job.scenario().env_kinds(CFG.num_envs)
    assert [k.loss_weight for k in job.scenario().kinds] == [1.0, 0.25, 1.0]
    assert [k.value_head for k in job.scenario().kinds] == [0, 1, 2] and trainer.net.cfg.num_values == 3
    for call, traj in enumerate(calls):
        w = _weights(call)[:, None, None]
        expected = np.where((kinds == 1)[None, :, None], -traj.sparse[..., None],
                            traj.sparse[..., None] + w * traj.shaped)
        np.testing.assert_allclose(traj.reward, expected, rtol=1e-5, atol=1e-6)
    assert any((t.shaped[:, kinds == 1] > 0).any() for t in calls)  # cross-play saw shaping it must ignore
    assert [k.reward_sign for k in job.scenario().kinds] == [1.0, -1.0, 1.0]


def test_comedi_cross_play_is_trained_to_lower_the_return_it_earns_with_pi_best():
    """With a competent pi_best (a zoo agent) soups are delivered in the cross-play envs too, so the sign of what
    they train on is seen on real rewards (random partners deliver none in a short rollout, which would let a
    flipped sign pass), and their loss weight is the job's 0.25."""
    job = ComediJob("cramped_room", CFG)
    best = PartnerSource.parse("zoo:cramped_room/GAMMA-HA-DFT").load()
    trainer, calls = _rollouts(job.scenario(), best.partner, partner_params=best.params)
    cross = job.scenario().env_kinds(CFG.num_envs) == 1
    sparse = np.concatenate([t.sparse[:, cross] for t in calls])
    rewards = np.concatenate([t.reward[:, cross] for t in calls])
    assert (sparse > 0).sum() >= 2  # soups were delivered in cross-play
    np.testing.assert_allclose(rewards, -sparse[..., None] * np.ones(2), atol=1e-6)
    assert job.scenario().kinds[1].loss_weight == job.xp_weight == 0.25
