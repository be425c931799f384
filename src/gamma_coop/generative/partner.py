"""VAE partners: the decoder as a policy whose z is drawn once per episode.

Identities are latent samplers (a mean and a scale matrix each: N(0, I), N(z_bar, I), N(z_bar, diag var), the
aggregate posterior N(mean, cov), ...). At an episode start `init` draws z = mean + scale @ eps, eps ~ N(0, I), and
zeroes the decoder's GRU; every step samples an action from the decoder's logits / temperature. z lives in the
per-env partner state, so one jitted batch plays thousands of different partners.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.generative.vae import VAE, sample_latent
from gamma_coop.nets.vae import Decoder, VAEConfig
from gamma_coop.partners.agent import Agent
from gamma_coop.partners.base import Partner


@functools.lru_cache(maxsize=None)
def vae_partner(net: VAEConfig, num_samplers: int = 1, temperature: float = 1.0) -> Partner:
    decoder = Decoder(net)

    def init(params, key):
        z = sample_latent(params["mean"], params["scale"], jax.random.normal(key, (net.latent,)))
        return z, jnp.zeros(net.gru, jnp.float32)

    def act(params, state, obs, key):
        z, hidden = state
        hidden, logits = decoder.apply(params["decoder"], hidden[None], obs[None], z[None])
        action = jax.random.categorical(key, logits[0] / temperature).astype(jnp.int32)
        return action, (z, hidden[0])

    def select(params, index):  # one decoder for every identity; the samplers are stacked
        return {"decoder": params["decoder"], "mean": params["mean"][index], "scale": params["scale"][index]}

    return Partner("vae", num_samplers, init, act, net.obs, select)


def vae_agent(vae: VAE, samplers=("prior",), temperature: float = 1.0) -> Agent:
    """An Agent with one identity per named sampler of `vae`."""
    means, scales = zip(*(vae.sampler(s) for s in samplers))
    params = {"decoder": vae.params["decoder"], "mean": jnp.asarray(np.stack(means)),
              "scale": jnp.asarray(np.stack(scales))}
    # cached by net: decoders of one net share a Partner, hence one compiled rollout
    return Agent(vae_partner(vae.net, len(samplers), float(temperature)), params, tuple(samplers), vae.layout,
                 vae.dynamics, vae.horizon, {"method": "vae", "sampler": ",".join(samplers)})
