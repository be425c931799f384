"""Evaluating Cooperators: every seed of a Cooperator artifact against evaluation partners (the held-out
human proxy `bc_test`, held-out self-play agents), both seats, in one batch per seat order.

Final numbers come from the **last** parameters of each seed, never from a checkpoint picked by its score
against the evaluation partners (the official code's rule, which leaks the test set into the choice). The
learning curve measures the training snapshots the same way with fewer episodes.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Optional

import jax
import numpy as np
from rich.console import Console

from gamma_coop.artifacts import load_checkpoint
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import Agent
from gamma_coop.partners.population import load_population
from gamma_coop.partners.rollout import play
from gamma_coop.progress import track
from gamma_coop.sources import population_agent
from gamma_coop.tblog import EventLog

EVALUATION = "evaluation.json"


def seed_returns(env: Overcooked, coop: Agent, seeds: int, partner: Agent, identities: int, episodes: int,
                 key) -> np.ndarray:
    """Mean return of every Cooperator seed with `partner`: [seeds], over `episodes` episodes in each seat,
    the partner's identities taken in turn (so give a multiple of their number for an even mix)."""
    seed_ids = np.repeat(np.arange(seeds), episodes)
    partner_ids = np.tile(np.arange(episodes) % identities, seeds)
    k0, k1 = jax.random.split(key)
    r0, _, _ = play(env, coop, partner, np.stack([seed_ids, partner_ids], 1), k0)
    r1, _, _ = play(env, partner, coop, np.stack([partner_ids, seed_ids], 1), k1)
    return (r0.reshape(seeds, episodes) + r1.reshape(seeds, episodes)).mean(1) / 2


def partner_key(key, name: str):
    """A partner's own evaluation stream, from its name (not its place in the list): adding, removing or reordering
    evaluation partners changes no other partner's episodes."""
    return jax.random.fold_in(key, zlib.crc32(name.encode()) & 0x7FFFFFFF)


def evaluate_cooperator(path: Path, evaluators: dict[str, Agent], *, episodes: int = 50, curve_episodes: int = 8,
                        seed: int = 0, console: Optional[Console] = None) -> dict:
    """{"final": {name: [per seed]}, "curve": {"env_steps": [...], name: [[per seed] per point]}} for the
    Cooperator artifact in `path`; evaluators maps a name to an Agent."""
    pop = load_population(Path(path))
    env = Overcooked(pop.layout, pop.dynamics, horizon=pop.horizon)
    seeds = len(pop.members)
    final = population_agent(pop, "all")
    snapshots = sorted((Path(path) / "train" / "snapshots").glob("*.npz"))
    if snapshots:  # a Cooperator trained here (a zoo agent has none): its curve's steps come from its PPO config
        ppo = pop.manifest["config"]["ppo"]
        steps_per_call = ppo["num_envs"] * ppo["num_steps"] * ppo["updates_per_call"]
    curve_key, final_key = jax.random.split(jax.random.PRNGKey(seed))
    curve = {"env_steps": [], **{name: [] for name in evaluators}}
    with track(f"evaluate {path.name}", len(snapshots) + 1, "checkpoints", console=console) as update:
        for i, snap in enumerate(snapshots):
            snapshot = population_agent(pop, "all", params=load_checkpoint(snap, pop.params)[0])
            curve["env_steps"].append(int(snap.stem) * steps_per_call)
            for name, partner in evaluators.items():
                r = seed_returns(env, snapshot, seeds, partner, partner.partner.num_identities, curve_episodes,
                                 jax.random.fold_in(partner_key(curve_key, name), i))
                curve[name].append(r.tolist())
            update(f"{curve['env_steps'][-1]:,} steps")
        scores = {}
        rounds = -(-episodes // curve_episodes)  # batches of the curve's shape: no new compilation
        for name, partner in evaluators.items():
            r = [seed_returns(env, final, seeds, partner, partner.partner.num_identities, curve_episodes,
                              jax.random.fold_in(partner_key(final_key, name), k))
                 for k in range(rounds)]
            scores[name] = np.mean(r, 0).tolist()
        update("final")
    if snapshots:  # a Cooperator trained here: its curves beside its training curves, per seed
        events = EventLog(Path(path) / "train")
        events.write((f"run{r}", f"evaluation/{name}", returns[r], steps) for name in evaluators
                     for steps, returns in zip(curve["env_steps"], curve[name]) for r in range(seeds))
        events.close()
    return {"final": scores, "curve": curve, "episodes": rounds * curve_episodes, "curve_episodes": curve_episodes,
            "members": [m.id for m in pop.members]}
