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

from gamma_coop.nets.policy import NetConfig, PolicyNet, with_context
from gamma_coop.nets.vae import Encoder, VAEConfig
from gamma_coop.partners.base import Partner, select_identity


@dataclasses.dataclass(frozen=True, eq=False)
class Context:
    """What a learner knows about its partner, one sample at a time (callers vmap):
    init() -> state; update(params, state, partner_obs, partner_action) -> state; features(state) -> [size].
    The encoder's params are an argument, not a constant: the Context is a static part of compiled rollouts,
    so one per VAE shape serves every trained VAE of that shape."""
    obs: str                      # the encoding update() reads the partner's observation in
    size: int
    init: Callable[[], Any]
    update: Callable[[Any, Any, jax.Array, jax.Array], Any]
    features: Callable[[Any], jax.Array]


@functools.lru_cache(maxsize=None)
def online_encoder(net: VAEConfig) -> Context:
    """The posterior mean of a VAE encoder (its params: `vae.params["encoder"]`) over the partner's history so
    far."""
    module = Encoder(net)

    def init():
        return jnp.zeros(net.gru, jnp.float32), jnp.zeros(net.latent, jnp.float32)

    def update(enc_params, state, obs, action):
        hidden, _ = state
        hidden, mean, _ = module.apply(enc_params, hidden[None], obs[None], action[None])
        return hidden[0], mean[0]

    return Context(net.obs, net.latent, init, update, lambda state: state[1])


@functools.lru_cache(maxsize=None)
def zcond_partner(net: NetConfig, num_identities: int, context: Context, name: str = "zcond") -> Partner:
    """A trained z-conditioned Cooperator as a Partner, params {"policy": stacked PolicyNet params, "context": the
    encoder's params}: its state holds the policy's recurrent state and the context; the rollout's `hear` feeds
    it the other player's observation and action."""
    module = PolicyNet(net)

    def init(params, key):
        return jnp.zeros(net.hidden_size, jnp.float32), context.init()

    def act(params, state, obs, key):
        hidden, ctx = state
        x = with_context(obs[None], context.features(ctx)[None])
        hidden, logits, _ = module.apply(params["policy"], hidden[None], x, jnp.zeros(1, bool))
        return jax.random.categorical(key, logits[0]).astype(jnp.int32), (hidden[0], ctx)

    def hear(params, state, other_obs, other_action):
        hidden, ctx = state
        return hidden, context.update(params["context"], ctx, other_obs, other_action)

    def select(params, index):  # one encoder for every identity
        return {"policy": select_identity(params["policy"], index), "context": params["context"]}

    return Partner(name, num_identities, init, act, net.obs, select=select, hear_obs=context.obs, hear=hear)
