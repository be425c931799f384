"""The z-conditioned Cooperator (the paper's appendix): the policy also reads an estimate of its partner's z,
inferred online by the VAE's encoder from what the partner has done so far in the episode.

The estimate is the mean of q(z | the partner's observations and actions up to the previous step), 0 (the
prior's mean) before the partner has acted. Nothing in it needs the partner to *have* a z: it reads behaviour
only, so the same Cooperator plays with VAE partners, population members, BC proxies and humans.

`Context` is the one description used by both sides: PPO carries its state per env and slot while training;
`zcond_partner` carries it in the partner state (fed by the rollout's `hear` call) when the trained
Cooperator is evaluated or plays in the study.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp

from gamma_coop.generative.vae import VAE
from gamma_coop.nets.policy import NetConfig, PolicyNet, with_context
from gamma_coop.nets.vae import Encoder
from gamma_coop.partners.base import Partner


@dataclasses.dataclass(frozen=True, eq=False)
class Context:
    """What a learner knows about its partner, one sample at a time (callers vmap):
    init() -> state; update(state, partner_obs, partner_action) -> state; features(state) -> [size]."""
    obs: str                      # the encoding update() reads the partner's observation in
    size: int
    init: Callable[[], Any]
    update: Callable[[Any, jax.Array, jax.Array], Any]
    features: Callable[[Any], jax.Array]


def online_encoder(vae: VAE) -> Context:
    """The posterior mean of `vae`'s encoder over the partner's history so far."""
    module, net, enc_params = Encoder(vae.net), vae.net, vae.params["encoder"]

    def init():
        return jnp.zeros(net.gru, jnp.float32), jnp.zeros(net.latent, jnp.float32)

    def update(state, obs, action):
        hidden, _ = state
        hidden, mean, _ = module.apply(enc_params, hidden[None], obs[None], action[None])
        return hidden[0], mean[0]

    return Context(net.obs, net.latent, init, update, lambda state: state[1])


@functools.lru_cache(maxsize=None)
def zcond_partner(net: NetConfig, num_identities: int, context: Context, name: str = "zcond") -> Partner:
    """A trained z-conditioned Cooperator as a Partner (stacked PolicyNet params): its state holds the policy's
    recurrent state and the context; the rollout's `hear` feeds it the other player's observation and action."""
    module = PolicyNet(net)

    def init(params, key):
        return jnp.zeros(net.hidden_size, jnp.float32), context.init()

    def act(params, state, obs, key):
        hidden, ctx = state
        x = with_context(obs[None], context.features(ctx)[None])
        hidden, logits, _ = module.apply(params, hidden[None], x, jnp.zeros(1, bool))
        return jax.random.categorical(key, logits[0]).astype(jnp.int32), (hidden[0], ctx)

    def hear(params, state, other_obs, other_action):
        hidden, ctx = state
        return hidden, context.update(ctx, other_obs, other_action)

    return Partner(name, num_identities, init, act, net.obs, hears=context.obs, hear=hear)
