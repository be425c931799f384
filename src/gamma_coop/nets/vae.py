"""The GAMMA VAE: encoder q(z | tau) and decoder p(a_t | z, tau_0..t-1).

Encoder and decoder share one body shape (the official design): the observation through a torso (the paper's
CNN [32, 64, 32] on the lossless grid, or an MLP on the featurized values at the CPU preset) and dense layers
with LayerNorm; a conditioning vector -- the one-hot action for the encoder, z for the decoder -- through two
dense layers and LayerNorm; both concatenated, a dense layer, a GRU, LayerNorm. The encoder's head is a
diagonal Gaussian whose log-std is a learned, state-independent parameter, read at the last step of the
trajectory; the decoder's head is a categorical over the six actions at every step.

Each module is one time step, batched: `(hidden, obs, cond) -> (hidden, out)`, so the same decoder serves
training (scanned over a chunk) and play (one step per env step inside a rollout). `encode` and `decode` scan
them over [B, T] chunks; steps where `mask` is False leave the GRU state untouched.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp

from gamma_coop.nets.policy import NetConfig, Torso, config_from_dict
from gamma_coop.overcooked.state import NUM_ACTIONS


@dataclasses.dataclass(frozen=True)
class VAEConfig:
    torso: str = "mlp"                   # "cnn" (paper) or "mlp"
    obs: str = "featurized"              # "lossless" or "featurized"
    hidden: tuple[int, ...] = (128,)     # dense layers after the torso (paper: 3 x 256)
    channels: tuple[int, ...] = (32, 64, 32)
    cond: int = 64                       # width of the conditioning layers (paper: 256)
    gru: int = 128                       # (paper: 256)
    latent: int = 16

    def __post_init__(self):
        self.torso_config  # validates torso / obs

    @property
    def torso_config(self) -> NetConfig:
        return NetConfig(torso=self.torso, obs=self.obs, hidden=self.hidden, channels=self.channels, gru=0,
                         activation="relu")

    @classmethod
    def from_dict(cls, d: dict) -> "VAEConfig":
        return config_from_dict(cls, d)


class Body(nn.Module):
    cfg: VAEConfig

    @nn.compact
    def __call__(self, hidden, obs, cond):
        cfg = self.cfg
        _, x = Torso(cfg.torso_config)(None, obs, None)
        x = nn.LayerNorm()(x)
        c = nn.relu(nn.Dense(cfg.cond)(cond))
        c = nn.LayerNorm()(nn.relu(nn.Dense(cfg.cond)(c)))
        x = nn.relu(nn.Dense(cfg.gru)(jnp.concatenate([x, c], -1)))
        hidden, x = nn.GRUCell(cfg.gru)(hidden, x)
        return hidden, nn.LayerNorm()(x)


class Encoder(nn.Module):
    """One step of q: (hidden, obs, action) -> (hidden, mean, log_std); q(z | tau) is read at the last step."""
    cfg: VAEConfig

    @nn.compact
    def __call__(self, hidden, obs, action):
        hidden, x = Body(self.cfg)(hidden, obs, jax.nn.one_hot(action, NUM_ACTIONS))
        mean = nn.Dense(self.cfg.latent)(x)
        log_std = self.param("log_std", nn.initializers.zeros, (self.cfg.latent,))
        return hidden, mean, jnp.broadcast_to(log_std, mean.shape)


class Decoder(nn.Module):
    """One step of p: (hidden, obs, z) -> (hidden, action logits)."""
    cfg: VAEConfig

    @nn.compact
    def __call__(self, hidden, obs, z):
        hidden, x = Body(self.cfg)(hidden, obs, z)
        return hidden, nn.Dense(NUM_ACTIONS)(x)


def init_vae(cfg: VAEConfig, key, obs_example) -> dict:
    """{"encoder": ..., "decoder": ...} for observations shaped like obs_example (one observation)."""
    k1, k2 = jax.random.split(key)
    h, o = jnp.zeros((1, cfg.gru)), jnp.asarray(obs_example)[None]
    return {"encoder": Encoder(cfg).init(k1, h, o, jnp.zeros(1, jnp.int32)),
            "decoder": Decoder(cfg).init(k2, h, o, jnp.zeros((1, cfg.latent)))}


def _scan_masked(step, hidden, xs, mask):
    """Run step(hidden, *x_t) over time ([B, T, ...] inputs); masked-out steps keep the hidden state."""
    def body(hidden, inputs):
        *x, m = inputs
        new, out = step(hidden, *x)
        return jnp.where(m[:, None], new, hidden), out
    xs = [jnp.swapaxes(x, 0, 1) for x in (*xs, mask)]
    return jax.lax.scan(body, hidden, xs)


def encode(cfg: VAEConfig, enc_params, obs, actions, mask):
    """q(z | chunk) for chunks obs [B, T, ...], actions [B, T]: (mean [B, L], log_std [B, L])."""
    module = Encoder(cfg)
    B = actions.shape[0]

    def step(hidden, o, a):
        hidden, mean, log_std = module.apply(enc_params, hidden, o, a)
        return hidden, (mean, log_std)

    _, (means, log_stds) = _scan_masked(step, jnp.zeros((B, cfg.gru)), (obs, actions), mask)
    last = jnp.max(jnp.where(mask, jnp.arange(mask.shape[1]), 0), 1)  # the last valid step of each chunk
    return means[last, jnp.arange(B)], log_stds[last, jnp.arange(B)]


def decode(cfg: VAEConfig, dec_params, obs, z, mask):
    """Action logits [B, T, 6] of the decoder conditioned on z [B, L] (held for the whole chunk)."""
    module = Decoder(cfg)
    B = z.shape[0]
    _, logits = _scan_masked(lambda h, o: module.apply(dec_params, h, o, z), jnp.zeros((B, cfg.gru)), (obs,), mask)
    return jnp.swapaxes(logits, 0, 1)
