"""Pair agents and play whole episodes: the one evaluation rollout (any two partner sources, both seats).

An `Agent` (`partners.agent`) is a Partner with its params; every env names the identity that sits in each seat, so one
jitted batch holds all the pairings of a cross-play matrix. Returns are the sparse team return over the
horizon; event counts (EVENTS, per seat) come along for diversity measures.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.overcooked import EVENTS, Overcooked
from gamma_coop.partners import drive
from gamma_coop.partners.agent import Agent
from gamma_coop.partners.base import Partner


@functools.partial(jax.jit, static_argnums=(0, 1, 3, 5))
def _play(env: Overcooked, partner0: Partner, params0, partner1: Partner, params1, record: bool, ids, key):
    """ids [E, 2]: identity of seat 0 (in partner0) and seat 1 (in partner1). One episode per env."""
    E = ids.shape[0]
    partners, params = (partner0, partner1), (params0, params1)
    k_reset, k_init, k_run = jax.random.split(key, 3)
    states = jax.vmap(env.reset)(jax.random.split(k_reset, E))
    seat_params = [drive.select(p, pp, ids[:, s]) for s, (p, pp) in enumerate(zip(partners, params))]
    init_keys = jax.random.split(k_init, 2 * E).reshape(2, E, -1)
    pstates = [drive.start(p, sp, k) for p, sp, k in zip(partners, seat_params, init_keys)]

    def step(carry, key):
        states, pstates = carry
        k_act, k_env = jax.random.split(key)
        observations = drive.Observations(env, states)
        seat_keys = jax.random.split(k_act, 2)
        acted = [drive.act(p, sp, ps, observations[p.obs][:, seat], jax.random.split(seat_keys[seat], E))
                 for seat, (p, sp, ps) in enumerate(zip(partners, seat_params, pstates))]
        joint = jnp.stack([a for a, _ in acted], 1)
        new_pstates = [drive.hear(p, sp, ps, observations, seat, joint)
                       for seat, (p, sp, (_, ps)) in enumerate(zip(partners, seat_params, acted))]
        next_states, reward, info = jax.vmap(env.step)(jax.random.split(k_env, E), states, joint)
        events = jnp.stack([info["events"][name] for name in EVENTS], -1)  # [E, 2, K]
        out = (reward, events, joint.astype(jnp.int8), (states, joint) if record else None)
        return (next_states, new_pstates), out

    starts = states
    _, (rewards, events, joints, trace) = jax.lax.scan(step, (states, pstates), jax.random.split(k_run, env.horizon))
    return rewards.sum(0), events.sum(0), trace, (starts, joints, rewards)


def play(env: Overcooked, agent0: Agent, agent1: Agent, ids: np.ndarray, key, record: bool = False):
    """Play one episode per row of ids [E, 2]. Returns (returns [E], event counts [E, 2, len(EVENTS)], trace),
    trace = (states [T, E], joint actions [T, E, 2]) when record is set."""
    returns, events, trace, _ = _play(env, agent0.partner, agent0.params, agent1.partner, agent1.params, record,
                                      jnp.asarray(ids, jnp.int32), key)
    return np.asarray(returns), np.asarray(events), trace


def play_joint(env: Overcooked, agent0: Agent, agent1: Agent, ids: np.ndarray, key):
    """Like play, for datasets: (returns [E], events [E, 2, K], start states [E], joint actions int8[E, T, 2],
    sparse rewards [E, T]) -- everything a stored trajectory needs, without the per-step states."""
    returns, events, _, (starts, joints, rewards) = _play(env, agent0.partner, agent0.params, agent1.partner,
                                                          agent1.params, False, jnp.asarray(ids, jnp.int32), key)
    return (np.asarray(returns), np.asarray(events), jax.device_get(starts), np.asarray(joints).swapaxes(0, 1),
            np.asarray(rewards).swapaxes(0, 1))


@dataclasses.dataclass
class PairResult:
    mean: float
    se: float
    returns: np.ndarray           # per episode, seat orders concatenated (a in seat 0 first)
    by_seat: tuple[float, float]  # mean with a in seat 0, with a in seat 1


def mean_se(x) -> tuple[float, float]:
    x = np.asarray(x, np.float64)
    se = float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0
    return float(x.mean()), se


def evaluate_pair(env: Overcooked, a: Agent, b: Agent, episodes: int, key, id_a: int = 0,
                  id_b: int = 0) -> PairResult:
    """`episodes` episodes with a in seat 0 and as many with a in seat 1."""
    k0, k1 = jax.random.split(key)
    ids = np.tile([id_a, id_b], (episodes, 1))
    r0, _, _ = play(env, a, b, ids, k0)
    r1, _, _ = play(env, b, a, ids[:, ::-1], k1)
    mean, se = mean_se(np.concatenate([r0, r1]))
    return PairResult(mean, se, np.concatenate([r0, r1]), (float(r0.mean()), float(r1.mean())))


def crossplay(env: Overcooked, agent: Agent, num: int, episodes: int, key, members=None):
    """Cross-play of `num` identities of one agent source: (mean [M, M], se [M, M], events [M, M, 2, K]),
    entry [i, j] with i in seat 0 and j in seat 1; all M*M*episodes episodes in one batch."""
    members = np.arange(num) if members is None else np.asarray(members)
    M = len(members)
    i, j = np.meshgrid(np.arange(M), np.arange(M), indexing="ij")
    pairs = np.stack([i.ravel(), j.ravel()], 1)
    ids = np.repeat(members[pairs], episodes, 0)
    returns, events, _ = play(env, agent, agent, ids, key)
    returns = returns.reshape(M, M, episodes)
    se = returns.std(-1, ddof=1) / np.sqrt(episodes) if episodes > 1 else np.zeros((M, M))
    return returns.mean(-1), se, events.reshape(M, M, episodes, 2, -1).mean(2)


def selfplay_returns(env: Overcooked, agent: Agent, num: int, episodes: int, key) -> np.ndarray:
    """Mean self-play return of each identity with itself: [num]."""
    ids = np.repeat(np.arange(num), episodes)[:, None].repeat(2, 1)
    returns, _, _ = play(env, agent, agent, ids, key)
    return returns.reshape(num, episodes).mean(-1)


def episode_gif(env: Overcooked, a: Agent, b: Agent, id_a: int, id_b: int, path, key) -> float:
    """Play one episode (a in seat 0) and write it as a GIF; returns its return."""
    from gamma_coop.overcooked.render import write_gif
    returns, _, (states, _) = play(env, a, b, np.array([[id_a, id_b]]), key, record=True)
    host = jax.tree.map(np.asarray, states)
    write_gif(env, [jax.tree.map(lambda x, t=t: x[t, 0], host) for t in range(env.horizon)], path)
    return float(returns[0])
