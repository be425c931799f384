"""Self-play, FCP and MEP populations: N runs trained together (vmapped), snapshots through training, and
the members chosen from those snapshots.

FCP (Strouse et al. 2021) keeps per seed the snapshots whose self-play return is closest to 0, 1/2 and 1 times
the seed's best ("init", "mid", "final"); the last `heldout` seeds keep only their final policy and are marked
held out (evaluation partners, never training partners). MEP (Zhao et al. 2023) stage 1 is the same loop with
the population-entropy bonus alpha * -log(mean_k pi_k(a | s)) added to every reward.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console

from gamma_coop.artifacts import load_checkpoint
from gamma_coop.nets.policy import PolicyNet
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import policy_partner
from gamma_coop.partners import Agent
from gamma_coop.partners.population import Member, Population, load_population, save_population
from gamma_coop.partners.rollout import selfplay_returns
from gamma_coop.rl.loop import RunResult, train_runs
from gamma_coop.rl.ppo import PPOConfig, make_trainer

CHECKPOINT_KINDS = ("init", "mid", "final")
EVAL_EPISODES = 8


@dataclasses.dataclass(frozen=True)
class PopulationJob:
    method: str                 # "selfplay" | "fcp" | "mep"
    layout: str
    ppo: PPOConfig              # per run (`gamma_coop.presets.selfplay_config`)
    seed: int = 0
    runs: int = 1               # seeds (self-play, FCP) or members (MEP), trained together
    heldout: int = 0            # of the runs, held out as evaluation partners (final policy only)
    checkpoints: tuple[str, ...] = ("final",)
    entropy_alpha: float = 0.0  # MEP's population-entropy weight
    snapshots: int = 20         # snapshots kept through training, for checkpoint selection

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "checkpoints": list(self.checkpoints), "ppo": self.ppo.to_dict()}


def population_entropy_bonus(net: PolicyNet, alpha: float):
    """MEP's reward bonus: alpha * -log pi_bar(a | s), pi_bar the mean action distribution of the population
    (all members' current params, given as bonus_params [K, ...])."""
    if net.cfg.gru:
        raise ValueError("MEP's population entropy needs feed-forward members (no GRU)")

    def bonus(population_params, obs, actions):
        hidden = jnp.zeros((obs.shape[0], net.cfg.hidden_size))
        logits = jax.vmap(lambda p: net.apply(p, hidden, obs, jnp.zeros(obs.shape[0], bool))[1])(population_params)
        mean_prob = jax.nn.softmax(logits).mean(0)
        return -alpha * jnp.log(jnp.take_along_axis(mean_prob, actions[:, None], -1)[:, 0] + 1e-8)
    return bonus


def train_population(job: PopulationJob, out: Path, resume: bool = False,
                     console: Optional[Console] = None) -> tuple[Population, RunResult]:
    if not 0 <= job.heldout < job.runs:
        raise ValueError(f"heldout must be between 0 and runs - 1 ({job.runs - 1}), not {job.heldout}")
    unknown = set(job.checkpoints) - set(CHECKPOINT_KINDS)
    if unknown:
        raise ValueError(f"unknown checkpoint kinds {sorted(unknown)}; choose from {CHECKPOINT_KINDS}")
    out = Path(out)
    cfg = job.ppo
    env = Overcooked(job.layout, horizon=cfg.horizon)
    bonus = None
    if job.entropy_alpha > 0:
        bonus = population_entropy_bonus(PolicyNet(cfg.net), job.entropy_alpha)
    trainer = make_trainer(cfg, env, reward_bonus=bonus)
    before_call = (lambda runner, call, history: (runner, None, runner.params)) if bonus is not None else None
    keys = jax.random.split(jax.random.PRNGKey(job.seed), job.runs)
    every = max(1, cfg.num_calls // job.snapshots)
    result = train_runs(trainer, keys, out / "train", job.to_dict(), resume=resume, label=f"{job.method} {job.layout}",
                        before_call=before_call, snapshot_every=every, console=console)
    members, params = select_checkpoints(env, trainer, result, job)
    for (run, steps), kinds in same_snapshot(members).items():
        (console or Console(stderr=True)).print(
            f"[yellow]warning:[/] run {run}'s {' / '.join(kinds)} members are one snapshot (env step {steps:,}): "
            f"the population holds copies; train longer or take more snapshots")
    population = save_population(out, method=job.method, layout=job.layout, dynamics=env.dynamics,
                                 horizon=env.horizon, net=trainer.cfg.net, members=members, params=params,
                                 config=job.to_dict())
    return load_population(population), result


def snapshot_returns(env: Overcooked, trainer, result: RunResult, key) -> tuple[np.ndarray, list]:
    """Self-play return [S, R] of every snapshot of every run, and the snapshots' params (stacked over runs)."""
    runs = jax.tree.leaves(result.runner.params)[0].shape[0]
    agent_partner = policy_partner(trainer.cfg.net, runs)
    returns, params = [], []
    for i, path in enumerate(result.snapshots):
        p, _ = load_checkpoint(path, result.runner.params)
        params.append(p)
        returns.append(selfplay_returns(env, Agent(agent_partner, p), agent_partner.num_identities, EVAL_EPISODES,
                                        jax.random.fold_in(key, i)))
    return np.stack(returns), params


def checkpoint_choices(returns: np.ndarray, heldout: int, kinds: tuple[str, ...]) -> list[tuple[int, int, str]]:
    """FCP's members from the self-play returns [snapshots, runs] of every snapshot: (snapshot, run, kind) with,
    per run, the first snapshot whose return is closest to 0 (init), to half the run's best (mid) and to its best
    (final); the last `heldout` runs keep their final only."""
    runs = returns.shape[1]
    choices = []
    for run in range(runs):
        r = returns[:, run]
        for kind in ("final",) if run >= runs - heldout else kinds:
            goal = {"init": 0.0, "mid": 0.5 * r.max(), "final": r.max()}[kind]
            choices.append((int(np.argmin(np.abs(r - goal))), run, kind))
    return choices


def same_snapshot(members: list[Member]) -> dict[tuple[int, int], list[str]]:
    """Snapshots (run, env steps) chosen for several members of a run (init, mid, final): their kinds."""
    by_snapshot: dict[tuple[int, int], list[str]] = {}
    for m in members:
        by_snapshot.setdefault((m.run, m.env_steps), []).append(m.checkpoint)
    return {snapshot: kinds for snapshot, kinds in by_snapshot.items() if len(kinds) > 1}


def select_checkpoints(env: Overcooked, trainer, result: RunResult, job: PopulationJob):
    returns, snaps = snapshot_returns(env, trainer, result, jax.random.PRNGKey(job.seed + 7919))
    calls = [int(p.stem) for p in result.snapshots]
    steps_per_call = trainer.cfg.steps_per_update * trainer.cfg.updates_per_call
    members, chosen = [], []
    for s, run, kind in checkpoint_choices(returns, job.heldout, job.checkpoints):
        heldout = run >= job.runs - job.heldout
        members.append(Member(f"s{run}-{kind}", run, kind, calls[s] * steps_per_call, float(returns[s, run]), heldout))
        chosen.append((s, run))
    params = jax.tree.map(lambda *leaves: jnp.stack(leaves),
                          *[jax.tree.map(lambda x, run=run: x[run], snaps[s]) for s, run in chosen])
    return members, params


def prioritised_probs(returns, power: float = 3.0, eps: float = 1e-6) -> np.ndarray:
    """MEP stage 2's partner distribution: p_k proportional to rank(1 / (R_k + eps))^power, rank 1 for the
    partner with the highest return, so the partners the Cooperator does worst with are drawn most."""
    inv = 1.0 / (np.asarray(returns, np.float64) + eps)
    ranks = np.empty(len(inv))
    ranks[np.argsort(inv, kind="stable")] = np.arange(1, len(inv) + 1)
    w = ranks ** power
    return w / w.sum()
