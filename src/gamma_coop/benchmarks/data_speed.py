"""The trajectory store at scale: collect N episodes, save, load, stack for replay; size beside what storing
the lossless observations of the same episodes would take."""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.data import load_trajectories, save_trajectories
from gamma_coop.data.sequences import to_sequences
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import random_partner
from gamma_coop.partners import Agent
from gamma_coop.populations.dataset import collect


def store_roundtrip(layout: str, episodes: int, path: Path, agent: Agent | None = None, member_ids=None,
                    seed: int = 0) -> dict:
    """Uniformly random players by default: their actions compress worst, so the size is an upper bound."""
    env = Overcooked(layout)
    agent = agent or Agent(random_partner(), jnp.zeros(1))
    member_ids = member_ids or [f"id{i}" for i in range(agent.partner.num_identities)]
    t0 = time.perf_counter()
    trajectories = collect(env, agent, member_ids, episodes, jax.random.PRNGKey(seed), meta={"source": "bench"},
                           batch=4096)
    collect_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    save_trajectories(path, trajectories)
    save_s = time.perf_counter() - t0
    del trajectories
    t0 = time.perf_counter()
    loaded = load_trajectories(path)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    to_sequences(loaded, env)
    stack_s = time.perf_counter() - t0
    obs_bytes = int(np.prod(env.lossless_obs(env.reset(jax.random.PRNGKey(0))).shape)) * env.horizon
    size = Path(path).stat().st_size
    return {"layout": layout, "episodes": episodes, "steps": episodes * env.horizon, "file_bytes": size,
            "bytes_per_episode": size / episodes, "lossless_obs_bytes": obs_bytes * episodes,
            "collect_s": collect_s, "save_s": save_s, "load_s": load_s, "to_sequences_s": stack_s}
