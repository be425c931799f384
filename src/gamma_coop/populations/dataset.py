"""Joint trajectories of a population, for the VAE: every ordered pair of members (self-pairs included, so
both seats), stochastic actions, written to the trajectory store."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from gamma_coop.data.store import Trajectory, save_trajectories
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import Agent
from gamma_coop.partners.rollout import play_joint


def pair_schedule(num_members: int, episodes: int, rng: np.random.Generator) -> np.ndarray:
    """[episodes, 2] member indices: all num_members**2 ordered pairs, each within one of episodes / pairs
    times (the pairs left over by an uneven division are drawn at random)."""
    i, j = np.meshgrid(np.arange(num_members), np.arange(num_members), indexing="ij")
    pairs = np.stack([i.ravel(), j.ravel()], 1)
    reps = -(-episodes // len(pairs))
    order = np.concatenate([rng.permutation(len(pairs)) for _ in range(reps)])[:episodes]
    return pairs[order]


def played_trajectories(env: Overcooked, agent0: Agent, agent1: Agent, ids: np.ndarray, key,
                        meta_of) -> list[Trajectory]:
    """One episode per row of ids [E, 2] (as `play_joint`), each a stored trajectory with meta_of(ids row)."""
    _, _, starts, actions, rewards = play_joint(env, agent0, agent1, ids, key)
    return [Trajectory(env.layout.name, env.dynamics, jax.tree.map(lambda x, e=e: x[e], starts), actions[e],
                       rewards[e], meta_of(row)) for e, row in enumerate(ids)]


def collect(env: Overcooked, agent: Agent, member_ids: list[str], episodes: int, key, *, meta: dict,
            batch: int = 1024, progress=None) -> list[Trajectory]:
    """`episodes` episodes of `agent`'s identities paired by `pair_schedule`; each trajectory's meta names its
    two members (seat 0, seat 1) plus `meta`."""
    key_pairs, key = jax.random.split(key)
    ids = pair_schedule(len(member_ids), episodes, np.random.default_rng(np.asarray(key_pairs)))
    out: list[Trajectory] = []
    for first in range(0, episodes, batch):
        chunk = ids[first:first + batch]
        out += played_trajectories(env, agent, agent, chunk, jax.random.fold_in(key, first),
                                   lambda row: {**meta, "members": [member_ids[row[0]], member_ids[row[1]]]})
        if progress:
            progress(len(chunk))
    return out


def collect_population(pop, env: Overcooked, episodes: int, heldout_episodes: int, seed: int,
                       console=None) -> tuple[list[Trajectory], list[tuple]]:
    """A population's dataset: `episodes` among its training members (meta split "train") and
    `heldout_episodes` among its held-out members (split "heldout", the validation / test data).
    Returns the trajectories and per split (split, members, episodes, mean return)."""
    from gamma_coop.progress import track
    trajectories, rows = [], []
    for split, count in (("train", episodes), ("heldout", heldout_episodes)):
        members = pop.indices(split)
        if count == 0 or len(members) == 0:
            continue
        agent = pop.agent(split)
        with track(f"collect {split}", count, "episodes", console=console) as update:
            got = collect(env, agent, [pop.members[i].id for i in members], count,
                          jax.random.fold_in(jax.random.PRNGKey(seed), len(trajectories)),
                          meta={"source": f"population:{pop.path}", "method": pop.method, "split": split},
                          progress=lambda n: update(f"{n} episodes", advance=n))
        trajectories += got
        rows.append((split, len(members), len(got), float(np.mean([t.rewards.sum() for t in got]))))
    return trajectories, rows


def write_population_dataset(pop, out: Path, episodes: int, heldout_episodes: int, seed: int,
                             console=None) -> tuple[list[Trajectory], list[tuple]]:
    """`collect_population` on the population's own game, saved as one trajectory file `out`."""
    env = Overcooked(pop.layout, pop.dynamics, horizon=pop.horizon)
    trajectories, rows = collect_population(pop, env, episodes, heldout_episodes, seed, console=console)
    save_trajectories(out, trajectories, extra={"population": str(pop.path), "method": pop.method})
    return trajectories, rows
