"""`gamma bench cooperator`: Cooperator-training env steps/s (rollout with partner inference + PPO updates),
for the quick and the paper networks, with no partner (self-play), a population member and a VAE partner,
beside the env-only throughput of the same batch (random actions, lossless observations) in the same run, so
what the networks and the partner's inference cost is visible as a ratio.

Partners and Cooperators have freshly initialised weights: speed does not depend on what they learned.
Each measurement compiles once (reported alone), runs one untimed call, then times `calls` calls.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp

from gamma_coop.benchmarks.env_speed import _gamma_program, time_jax_program

PARTNERS = ("self-play", "population", "vae")


@dataclasses.dataclass
class CooperatorRecord:
    net: str
    partner: str
    num_envs: int
    num_steps: int
    steps_per_s: float
    compile_s: float
    env_steps_per_s: float     # env alone, same batch and rollout length

    @property
    def ratio(self) -> float:
        return self.steps_per_s / self.env_steps_per_s


def _partner(kind: str, preset: str, layout: str, net):
    """(Partner, params) with fresh weights: a population member of the preset's self-play net, or the preset's VAE."""
    from gamma_coop.generative.partner import vae_partner
    from gamma_coop.presets import vae_config
    from gamma_coop.nets.policy import PolicyNet
    from gamma_coop.overcooked import example_obs
    from gamma_coop.nets.vae import init_vae
    from gamma_coop.partners import policy_partner
    from gamma_coop.presets import selfplay_config
    key = jax.random.PRNGKey(1)
    if kind == "population":
        member = selfplay_config(preset, layout).net
        params = PolicyNet(member).init(key, jnp.zeros((1, member.hidden_size)),
                                        example_obs(layout, member.obs)[None], jnp.ones(1, bool))
        return policy_partner(member, 1), jax.tree.map(lambda p: p[None], params)
    vae_net = vae_config(preset, layout).net
    params = init_vae(vae_net, key, example_obs(layout, vae_net.obs))
    return vae_partner(vae_net, 1), {"decoder": params["decoder"], "mean": jnp.zeros((1, vae_net.latent)),
                                     "scale": jnp.eye(vae_net.latent)[None]}


def time_cooperator(preset: str, partner: str, layout: str = "cramped_room", num_envs: int | None = None,
                    calls: int = 2) -> CooperatorRecord:
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.presets import cooperator_config
    from gamma_coop.rl.ppo import SELF_PLAY, EnvKind, Scenario, make_trainer
    cfg = cooperator_config(preset, layout)
    cfg = dataclasses.replace(cfg, num_envs=num_envs or cfg.num_envs, updates_per_call=1)
    env = Overcooked(layout, horizon=cfg.horizon)
    if partner == "self-play":
        trainer, pparams = make_trainer(cfg, env, Scenario((SELF_PLAY,))), None
    else:
        p, pparams = _partner(partner, preset, layout, cfg.net)
        trainer = make_trainer(cfg, env, Scenario((EnvKind("cooperator", partner=True),)), p)
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0), pparams)
    train = jax.jit(trainer.train)
    start = time.perf_counter()
    compiled = train.lower(runner, pparams, None).compile()
    compile_s = time.perf_counter() - start
    runner, _ = compiled(runner, pparams, None)
    jax.block_until_ready(runner)
    start = time.perf_counter()
    for _ in range(calls):
        runner, _ = compiled(runner, pparams, None)
    jax.block_until_ready(runner)
    steps_per_s = calls * cfg.steps_per_update / (time.perf_counter() - start)
    env_sps, _ = time_jax_program(_gamma_program(layout, cfg.num_envs, cfg.num_steps, True, cfg.horizon),
                                  cfg.num_envs, cfg.num_steps, repeats=3)
    return CooperatorRecord(preset, partner, cfg.num_envs, cfg.num_steps, steps_per_s, compile_s, env_sps)
