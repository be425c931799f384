"""Cooperator training: the shared PPO against a partner source, a partner and a seat drawn per episode and env.

Its partner source (`gamma_coop.sources`) names who the Cooperator trains with:
  * `population:DIR` -- the training members of a population (FCP, MEP, CoMeDi) or a BC model, uniform over
    members, or MEP's prioritised sampling (`prioritised`): p_k ∝ rank(1 / R_k)^3, R_k the Cooperator's return
    with member k over its last calls;
  * `vae:DIR[:SAMPLER]` -- the VAE decoder with z drawn per episode from a sampler (`prior` = N(0, I) for
    X+GAMMA, `human` = N(z_bar, I) for GAMMA-HA).
PPO-BC's warm-up (`warmup_steps`): an episode is self-play with a probability that falls linearly from 1 to 0
over the warm-up, so the Cooperator first learns the game, then its BC partner (Carroll et al. 2019).
The shaped reward is annealed to 0 over the PPO config's `shaping_horizon`. `context_vae` makes the
z-conditioned Cooperator (see `zcond`): its policy also reads that VAE's online estimate of the partner's z.

The artifact is a population directory (method "cooperator", one member per seed) so every evaluation tool,
the study app and `gamma eval` take it as is; train/ keeps the checkpoint, metrics.csv and the snapshots the
learning curves are measured on.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console

from gamma_coop.generative.vae import load_vae
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners.population import Member, Population, load_population, save_population
from gamma_coop.partners.zcond import online_encoder
from gamma_coop.populations.selfplay import prioritised_probs
from gamma_coop.rl.loop import RunResult, train_runs
from gamma_coop.rl.ppo import EnvKind, PPOConfig, Scenario, make_trainer
from gamma_coop.sources import PartnerSource

PRIORITY_WINDOW = 5  # calls whose per-partner returns set MEP's prioritised sampling


@dataclasses.dataclass(frozen=True)
class CooperatorJob:
    method: str                  # the name results are reported under, e.g. "FCP+GAMMA"
    layout: str
    source: PartnerSource        # who it trains with: population:DIR, zoo:LAYOUT/METHOD or vae:DIR:SAMPLER
    ppo: PPOConfig
    seeds: int = 1               # independent Cooperators, trained together (vmapped)
    seed: int = 0
    warmup_steps: int = 0        # PPO-BC's self-play warm-up, annealed to the partners
    prioritised: bool = False    # MEP's prioritised partner sampling (else uniform)
    temperature: float = 1.0     # VAE partners' action temperature
    snapshots: int = 8           # evaluation points of the learning curve (the initial params included)
    context_vae: Optional[str] = None  # z-conditioned: the VAE whose encoder infers the partner's z

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "source": str(self.source), "ppo": self.ppo.to_dict()}


def self_play_prob(env_steps: int, warmup_steps: int) -> float:
    return float(np.clip(1.0 - env_steps / warmup_steps, 0.0, 1.0)) if warmup_steps else 0.0


def partner_schedule(job: CooperatorJob):
    """before_call hook: the warm-up's self-play share, and MEP's prioritised partner distribution."""
    steps_per_call = job.ppo.steps_per_update * job.ppo.updates_per_call

    def before_call(runner, call, history):
        runs = runner.update.shape[0]
        runner = runner.replace(self_play_prob=jnp.full(runs, self_play_prob(call * steps_per_call,
                                                                             job.warmup_steps)))
        if job.prioritised and history:
            recent = history[-PRIORITY_WINDOW:]
            probs = []
            for r in range(runs):
                episodes = np.sum([c[r]["partner_episodes"] for c in recent], 0)
                sums = np.sum([np.asarray(c[r]["partner_returns"]) * c[r]["partner_episodes"] for c in recent], 0)
                # partners not met yet count as the worst, so they are drawn first
                returns = np.where(episodes > 0, sums / np.maximum(episodes, 1), 0.0)
                probs.append(prioritised_probs(returns))
            runner = runner.replace(partner_probs=jnp.asarray(np.stack(probs), jnp.float32))
        return runner, None, None
    return before_call


def train_cooperator(job: CooperatorJob, out: Path, resume: bool = False,
                     console: Optional[Console] = None) -> tuple[Population, RunResult]:
    out = Path(out)
    if job.source.kind not in ("population", "zoo", "vae"):
        raise ValueError(f"{job.source}: a Cooperator trains with population:DIR, zoo:LAYOUT/METHOD or "
                         f"vae:DIR[:SAMPLER]")
    partners = job.source.load(default="train", temperature=job.temperature)
    partners.check_layout(job.layout)
    partner, partner_params = partners.partner, partners.params
    info = {"source": str(job.source), "dynamics": partners.dynamics, **partners.description}
    env = Overcooked(job.layout, partners.dynamics, horizon=job.ppo.horizon)
    context, context_params, extra = None, None, {}
    if job.context_vae:
        vae = load_vae(Path(job.context_vae))
        context, context_params = online_encoder(vae.net), vae.params["encoder"]
        extra = {"context": {"vae": str(Path(job.context_vae).resolve()), "size": context.size}}
    trainer = make_trainer(job.ppo, env, Scenario((EnvKind("cooperator", partner=True),)), partner, context=context,
                           context_params=context_params)
    schedule = partner_schedule(job)

    def before_call(runner, call, history):
        runner, _, _ = schedule(runner, call, history)
        return runner, partner_params, None

    keys = jax.random.split(jax.random.PRNGKey(job.seed), job.seeds)
    every = max(1, job.ppo.num_calls // max(job.snapshots - 1, 1))
    result = train_runs(trainer, keys, out / "train", job.to_dict(), resume=resume, label=f"{job.method} {job.layout}",
                        partner_params=partner_params, before_call=before_call, snapshot_every=every,
                        console=console)
    last = result.history[-1]
    members = [Member(f"seed{s}", s, "final", int(last[s]["env_steps"]), float(last[s]["return"]))
               for s in range(job.seeds)]
    save_population(out, method="cooperator", layout=job.layout, dynamics=env.dynamics, horizon=env.horizon,
                    net=trainer.cfg.net, members=members, params=result.runner.params, config=job.to_dict(),
                    extra={"cooperator": {"name": job.method, **info}, **extra})
    return load_population(out), result
