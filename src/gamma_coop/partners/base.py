"""Partner sources: a trained policy (any population member), random, constant and mixtures of these."""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp

from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.overcooked.state import NUM_ACTIONS


@dataclasses.dataclass(frozen=True)
class Partner:
    """How a family of partners acts. `params` travels separately (a pytree with a leading identity axis)
    so the same Partner works inside jit with any member weights."""
    name: str
    num_identities: int
    init: Callable[[Any, jax.Array], Any]
    act: Callable[[Any, Any, jax.Array, jax.Array], tuple[jax.Array, Any]]
    obs: str = "lossless"          # the observation encoding act() reads
    select: Callable[[Any, jax.Array], Any] = None  # params, identity -> that identity's params
    # Partners that watch the other player (the z-conditioned Cooperator): after every step's actions the
    # rollout calls hear(params_i, state, other's observation in encoding `hear_obs`, other's action) -> state.
    hear_obs: Optional[str] = None
    hear: Optional[Callable[[Any, Any, jax.Array, jax.Array], Any]] = None

    def __post_init__(self):
        if self.select is None:
            object.__setattr__(self, "select", select_identity)


def select_identity(params, index):
    """One identity's params (index scalar) or one per env (index [E])."""
    return jax.tree.map(lambda p: p[index], params)


@functools.lru_cache(maxsize=None)
def policy_partner(net: NetConfig, num_identities: int, greedy: bool = False, name: str = "policy",
                   unstuck_steps: int = 0) -> Partner:
    """Members of a population (stacked PolicyNet params), sampling from their policy (or its argmax).
    `unstuck_steps` > 0 adds the play-time rule of Carroll et al.'s BC agents: when its position and
    orientation have not changed for that many steps, the actions it took in them are ruled out.
    Cached: jitted rollouts take the Partner as a static argument, so an equal one must be the same object."""
    module = PolicyNet(net)
    k = unstuck_steps

    def init(params, key):
        hidden = jnp.zeros(net.hidden_size, jnp.float32)
        if not k:
            return hidden
        # poses (x, y, orientation) of the last k steps, the actions taken in them; -1 = no history yet
        return hidden, jnp.full((k, 3), -1, jnp.int32), jnp.full(k, -1, jnp.int32)

    def act(params, state, obs, key):
        hidden = state[0] if k else state
        hidden, logits, _ = module.apply(params, hidden[None], obs[None], jnp.zeros(1, bool))
        logits, hidden = logits[0], hidden[0]
        if k:
            _, poses, actions = state
            pose = own_pose(obs, net.obs)
            stuck = jnp.all(poses == pose) & jnp.all(actions >= 0)
            tried = jnp.zeros(NUM_ACTIONS, bool).at[jnp.maximum(actions, 0)].set(True)
            logits = jnp.where(stuck & tried, -jnp.inf, logits)
        action = (jnp.argmax(logits) if greedy else jax.random.categorical(key, logits)).astype(jnp.int32)
        if not k:
            return action, hidden
        return action, (hidden, jnp.concatenate([poses[1:], pose[None]]), jnp.concatenate([actions[1:], action[None]]))

    return Partner(name, num_identities, init, act, net.obs)


def own_pose(obs: jax.Array, encoding: str) -> jax.Array:
    """(x, y, orientation) of the observing player, read off its observation."""
    if encoding == "featurized":  # orientation one-hot first, own absolute position last
        return jnp.concatenate([obs[-2:], jnp.argmax(obs[:4])[None]]).astype(jnp.int32)
    x, y = jnp.unravel_index(jnp.argmax(obs[..., 0]), obs.shape[:2])  # channel 0: own position
    return jnp.stack([x, y, jnp.argmax(obs[x, y, 2:6])]).astype(jnp.int32)


def random_partner() -> Partner:
    """Uniformly random actions (params: any array with one row)."""
    return Partner("random", 1, lambda params, key: jnp.zeros(()),
                   lambda params, s, obs, key: (jax.random.randint(key, (), 0, NUM_ACTIONS), s))


def constant_partner(action: int) -> Partner:
    """Always the same action, e.g. STAY: the partner who leaves all the work to you."""
    return Partner(f"constant{action}", 1, lambda params, key: jnp.zeros(()),
                   lambda params, s, obs, key: (jnp.asarray(action, jnp.int32), s))


def mix_partners(partners: list[Partner]) -> Partner:
    """One Partner whose identities are those of `partners`, concatenated; its params are the tuple of theirs.
    Every family acts and the identity's family is selected: inside vmap a switch would run all branches
    anyway, and this keeps each family's params stacked for a cheap per-env gather."""
    if len({p.obs for p in partners}) != 1:
        raise ValueError("mixed partners must read the same observation encoding")
    if any(p.hear is not None for p in partners):
        raise ValueError("partners that watch the other player cannot be mixed")
    offsets = [0]
    for p in partners:
        offsets.append(offsets[-1] + p.num_identities)

    def select(params, index):
        return tuple(p.select(fp, jnp.clip(index - offsets[k], 0, p.num_identities - 1))
                     for k, (p, fp) in enumerate(zip(partners, params))), index

    def init(params, key):
        family_params, _ = params
        return tuple(p.init(fp, key) for p, fp in zip(partners, family_params))

    def act(params, states, obs, key):
        family_params, index = params
        results = [p.act(fp, s, obs, key) for p, fp, s in zip(partners, family_params, states)]
        family = jnp.sum(index >= jnp.asarray(offsets[1:-1]))
        action = jnp.select([family == k for k in range(len(partners))], [a for a, _ in results])
        return action, tuple(s for _, s in results)

    return Partner("+".join(p.name for p in partners), offsets[-1], init, act, partners[0].obs, select)
