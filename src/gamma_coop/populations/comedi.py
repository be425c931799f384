"""CoMeDi (Sarkar et al. 2023): conventions trained one after another.

Convention k (k >= 1) trains on three kinds of envs at once, each with its own critic head:
  * self-play: maximise its own return;
  * cross-play with pi_best, the earlier convention it currently scores highest with: minimise that return
    (weight 0.25; sparse reward only, so shaping never rewards sabotage);
  * mixed play with pi_best: each seat's action comes per step from the new policy or pi_best with probability
    1/2 until a switch time drawn per episode, then both seats follow the new policy; only post-switch
    transitions train (weight 1.0), which keeps the new convention able to finish what a mix started.
pi_best is re-chosen every `choose_every` calls by a cross-play evaluation against every earlier convention.
Convention 0 is plain self-play. Every convention is its own run (own checkpoint, resumable).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console

from gamma_coop.artifacts import load_checkpoint, save_checkpoint
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import policy_partner
from gamma_coop.partners import Agent
from gamma_coop.partners.population import Member, Population, load_population, save_population
from gamma_coop.partners.rollout import play, selfplay_returns
from gamma_coop.rl.loop import train_runs
from gamma_coop.rl.ppo import SELF_PLAY, EnvKind, PPOConfig, Scenario, make_trainer

CROSS_PLAY = EnvKind("crossplay", partner=True, reward_sign=-1.0, shaped=False, value_head=1)
MIXED_PLAY = EnvKind("mixedplay", mixed=True, value_head=2)
EVAL_EPISODES = 8


@dataclasses.dataclass(frozen=True)
class ComediJob:
    layout: str
    ppo: PPOConfig                      # per convention (`gamma_coop.presets.comedi_config`)
    seed: int = 0
    conventions: int = 4
    heldout: int = 0                    # the last conventions, kept out of training pools as evaluation partners
    xp_weight: float = 0.25
    mp_weight: float = 1.0
    choose_every: int = 5               # calls between re-choosing pi_best

    def scenario(self) -> Scenario:
        return Scenario((SELF_PLAY, dataclasses.replace(CROSS_PLAY, loss_weight=self.xp_weight),
                         dataclasses.replace(MIXED_PLAY, loss_weight=self.mp_weight)), (1.0, 1.0, 1.0))

    def to_dict(self) -> dict:
        return {"method": "comedi", **dataclasses.asdict(self), "ppo": self.ppo.to_dict()}


def train_comedi(job: ComediJob, out: Path, resume: bool = False,
                 console: Optional[Console] = None) -> Population:
    out = Path(out)
    cfg = job.ppo
    env = Overcooked(job.layout, horizon=cfg.horizon)
    finals, members = [], []
    for k in range(job.conventions):
        run_dir = out / f"convention{k:02d}"
        final_file = run_dir / "final.npz"
        key = jax.random.fold_in(jax.random.PRNGKey(job.seed), k)
        if k == 0:
            trainer = make_trainer(dataclasses.replace(cfg, net=dataclasses.replace(cfg.net, num_values=3)), env)
        else:
            earlier = jax.tree.map(lambda *xs: jnp.stack(xs), *finals)
            partner = policy_partner(trainer.cfg.net, k, name="earlier-conventions")
            trainer = make_trainer(cfg, env, job.scenario(), partner)
        if final_file.exists() and resume:
            template = jax.tree.map(lambda x: x[0], _template(trainer, key))
            params, meta = load_checkpoint(final_file, template)
        else:
            before_call = None
            partner_params = None
            if k > 0:
                partner_params = earlier
                before_call = _choose_best(env, trainer, partner, earlier, job, k)
            result = train_runs(trainer, key[None], run_dir, {**job.to_dict(), "convention": k}, resume=resume,
                                label=f"comedi {job.layout} convention {k + 1}/{job.conventions}",
                                partner_params=partner_params, before_call=before_call, console=console)
            params = jax.tree.map(lambda x: x[0], result.runner.params)
            meta = {"best_partner": int(np.argmax(np.asarray(result.runner.partner_probs[0])))
                    if k > 0 else -1, "env_steps": int(result.runner.env_steps[0])}
            save_checkpoint(final_file, params, meta)
        finals.append(params)
        sp = selfplay_returns(env, Agent(policy_partner(trainer.cfg.net, 1), jax.tree.map(lambda x: x[None], params)),
                              1, EVAL_EPISODES, jax.random.PRNGKey(job.seed + 104729 + k))[0]
        members.append(Member(f"c{k}", k, "final", int(meta["env_steps"]), float(sp),
                              heldout=k >= job.conventions - job.heldout))
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *finals)
    save_population(out, method="comedi", layout=job.layout, dynamics=env.dynamics, horizon=env.horizon,
                    net=trainer.cfg.net, members=members, params=stacked, config=job.to_dict())
    return load_population(out)


def _template(trainer, key):
    from gamma_coop.rl.loop import init_runs
    return init_runs(trainer, key[None]).params


def _choose_best(env, trainer, partner, earlier, job: ComediJob, k: int):
    """A before_call hook: every job.choose_every calls, point the cross-play and mixed-play partner at the
    earlier convention the current policy scores highest with (both seats, EVAL_EPISODES each)."""
    ids = np.stack([np.zeros(k * EVAL_EPISODES, int), np.repeat(np.arange(k), EVAL_EPISODES)], 1)

    def before_call(runner, call, history):
        if call % job.choose_every == 0:
            me = Agent(policy_partner(trainer.cfg.net, 1), runner.params)  # runner is stacked over 1 run
            them = Agent(partner, earlier)
            key = jax.random.fold_in(jax.random.PRNGKey(job.seed + 31337), call)
            r0, _, _ = play(env, me, them, ids, key)
            r1, _, _ = play(env, them, me, ids[:, ::-1], jax.random.fold_in(key, 1))
            probs = jax.nn.one_hot(best_partner(r0, r1, k), k)[None]
            runner = runner.replace(partner_probs=probs)
        return runner, earlier, None
    return before_call


def best_partner(as_seat0: np.ndarray, as_seat1: np.ndarray, k: int) -> int:
    """pi_best: the earlier convention the current policy scores highest with over both seats. The returns are
    grouped by convention, the same number of episodes each: [k * episodes] with the policy in seat 0, in seat 1."""
    return int(np.argmax((np.asarray(as_seat0) + np.asarray(as_seat1)).reshape(k, -1).mean(-1)))
