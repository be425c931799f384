"""`gamma bench cooperator`: Cooperator-training env steps/s (rollout with partner inference + PPO updates),
for the quick, cpu and paper networks, with no partner (self-play), a population (as many members as the preset's
FCP population trains with) and a VAE partner,
beside the env-only throughput of the same batch (random actions, lossless observations) in the same run, so
what the networks and the partner's inference cost is visible as a ratio.

`seeds` > 1 times what a Cooperator stage runs: that many seeds vmapped in one program and split over the
process's devices (`rl.loop.train_runs`),
so steps/s counts every seed's steps and `stage_s` projects a stage of `stage_steps` per seed (compile included;
the stage's evaluation comes after it, in the evaluation stage). The rollout alone (`Trainer.rollout`, the same
batch) is timed too, so the share of a call spent in the rollout versus GAE and the SGD epochs is visible.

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
    seeds: int                 # vmapped in one program, as a Cooperator stage trains them
    devices: int               # the seeds are split over (rl.loop.device_split)
    steps_per_s: float         # env steps of every seed together
    compile_s: float
    env_steps_per_s: float     # env alone, same batch (every seed's envs) and rollout length
    rollout_share: float       # of a call's time, the rollout's (partner inference included)
    stage_steps: int           # per seed, for the projection
    stage_s: float             # projected wall time of a stage: compile + seeds x stage_steps at steps_per_s

    @property
    def ratio(self) -> float:
        return self.steps_per_s / self.env_steps_per_s


def population_size(preset: str) -> int:
    """Training members of the preset's FCP population as `gamma run` builds it: every non-held-out seed at each
    of its checkpoints (init, mid, final). The count matters: each env gathers its partner's weights, and XLA
    turns a gather from one member into one shared matmul, which times a cheaper program than training runs."""
    from gamma_coop.populations.selfplay import CHECKPOINT_KINDS
    from gamma_coop.presets import run_sizes
    sizes = run_sizes(preset)
    return (sizes["fcp_seeds"] - sizes["heldout"]) * len(CHECKPOINT_KINDS)


def _partner(kind: str, preset: str, layout: str, net):
    """(Partner, params) with fresh weights: a population of the preset's size and self-play net, or the preset's
    VAE."""
    from gamma_coop.generative.partner import vae_partner
    from gamma_coop.presets import vae_config
    from gamma_coop.nets.policy import PolicyNet
    from gamma_coop.overcooked import example_obs
    from gamma_coop.nets.vae import init_vae
    from gamma_coop.partners import policy_partner
    from gamma_coop.presets import selfplay_config
    key = jax.random.PRNGKey(1)
    if kind == "population":
        member, size = selfplay_config(preset, layout).net, population_size(preset)
        members = [PolicyNet(member).init(k, jnp.zeros((1, member.hidden_size)),
                                          example_obs(layout, member.obs)[None], jnp.ones(1, bool))
                   for k in jax.random.split(key, size)]
        return policy_partner(member, size), jax.tree.map(lambda *p: jnp.stack(p), *members)
    vae_net = vae_config(preset, layout).net
    params = init_vae(vae_net, key, example_obs(layout, vae_net.obs))
    return vae_partner(vae_net, 1), {"decoder": params["decoder"], "mean": jnp.zeros((1, vae_net.latent)),
                                     "scale": jnp.eye(vae_net.latent)[None]}


def time_cooperator(preset: str, partner: str, layout: str = "cramped_room", num_envs: int | None = None,
                    calls: int = 2, seeds: int = 1, stage_steps: int | None = None) -> CooperatorRecord:
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.presets import cooperator_config
    from gamma_coop.rl.loop import device_split, init_runs, over_devices
    from gamma_coop.rl.ppo import SELF_PLAY, EnvKind, Scenario, make_trainer
    cfg = cooperator_config(preset, layout)
    stage_steps = stage_steps or cfg.total_steps
    cfg = dataclasses.replace(cfg, num_envs=num_envs or cfg.num_envs, updates_per_call=1)
    env = Overcooked(layout, horizon=cfg.horizon)
    if partner == "self-play":
        trainer, pparams = make_trainer(cfg, env, Scenario((SELF_PLAY,))), None
    else:
        p, pparams = _partner(partner, preset, layout, cfg.net)
        trainer = make_trainer(cfg, env, Scenario((EnvKind("cooperator", partner=True),)), p)
    runner = init_runs(trainer, jax.random.split(jax.random.PRNGKey(0), seeds), pparams)
    train, rollout = over_devices(trainer.train, seeds), over_devices(trainer.rollout, seeds)
    start = time.perf_counter()
    compiled = train.lower(runner, pparams, None).compile()
    compile_s = time.perf_counter() - start
    call_s = _time_calls(compiled, runner, pparams, calls)
    rollout_s = _time_calls(rollout.lower(runner, pparams, None).compile(), runner, pparams, calls)
    steps_per_s = seeds * cfg.steps_per_update / call_s
    env_sps, _ = time_jax_program(_gamma_program(layout, seeds * cfg.num_envs, cfg.num_steps, True, cfg.horizon),
                                  seeds * cfg.num_envs, cfg.num_steps, repeats=3)
    devices = device_split(seeds, jax.local_device_count())[0]
    return CooperatorRecord(preset, partner, cfg.num_envs, cfg.num_steps, seeds, devices, steps_per_s, compile_s,
                            env_sps, rollout_s / call_s, stage_steps, compile_s + seeds * stage_steps / steps_per_s)


def _time_calls(compiled, runner, pparams, calls: int) -> float:
    """Seconds per call of a compiled (runner, partner params, bonus params) -> (runner, ...) program, after one
    untimed call; each call starts from the runner the last one returned, as training does."""
    runner, _ = compiled(runner, pparams, None)
    jax.block_until_ready(runner)
    start = time.perf_counter()
    for _ in range(calls):
        runner, _ = compiled(runner, pparams, None)
    jax.block_until_ready(runner)
    return (time.perf_counter() - start) / calls
