"""Partner sources: a trained policy (any population member), random, constant and mixtures of these."""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp

from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.overcooked.env import NUM_ACTIONS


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

    def __post_init__(self):
        if self.select is None:
            object.__setattr__(self, "select", select_identity)


def select_identity(params, index):
    """One identity's params (index scalar) or one per env (index [E])."""
    return jax.tree.map(lambda p: p[index], params)


@functools.lru_cache(maxsize=None)
def policy_partner(net: NetConfig, num_identities: int, greedy: bool = False, name: str = "policy") -> Partner:
    """Members of a population (stacked PolicyNet params), sampling from their policy (or its argmax).
    Cached: jitted rollouts take the Partner as a static argument, so an equal one must be the same object."""
    module = PolicyNet(net)

    def init(params, key):
        return jnp.zeros(net.hidden_size, jnp.float32)

    def act(params, hidden, obs, key):
        hidden, logits, _ = module.apply(params, hidden[None], obs[None], jnp.zeros(1, bool))
        logits = logits[0]
        action = jnp.argmax(logits) if greedy else jax.random.categorical(key, logits)
        return action.astype(jnp.int32), hidden[0]

    return Partner(name, num_identities, init, act, net.obs)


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
