"""The actor-critic network.

Two torsos, chosen by `NetConfig.torso`:
  * "cnn": the paper's policy, conv [32, 64, 32] 3x3 ReLU on the 26-channel lossless grid, then a hidden layer
    of 64 and (when `gru` > 0) a GRU of 64, then the heads;
  * "mlp": dense layers on the flattened observation (the lossless grid or the 96 featurized values), the
    CPU preset: on a 5x4 grid it learns as fast per step as the CNN at a small fraction of the compute.

One call is one time step: `(hidden, obs, reset) -> (hidden, logits, values)`, `reset` zeroing the recurrent
state at episode starts. Feed-forward nets carry a dummy hidden of width 1 so every caller has one signature.
`values` has `num_values` heads (CoMeDi keeps separate critics for self-play, cross-play and mixed play).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class NetConfig:
    torso: str = "mlp"                 # "mlp" or "cnn"
    obs: str = "lossless"              # "lossless" (W x H x 26 grid) or "featurized" (96 values)
    hidden: tuple[int, ...] = (64, 64)  # dense layers after the convs (cnn) or on the flat input (mlp)
    channels: tuple[int, ...] = (32, 64, 32)
    gru: int = 0                       # recurrent width; 0 = feed-forward
    activation: str = "tanh"
    num_values: int = 1

    def __post_init__(self):
        if self.torso not in ("mlp", "cnn"):
            raise ValueError(f"torso must be 'mlp' or 'cnn', not {self.torso!r}")
        if self.obs not in ("lossless", "featurized"):
            raise ValueError(f"obs must be 'lossless' or 'featurized', not {self.obs!r}")
        if self.torso == "cnn" and self.obs != "lossless":
            raise ValueError("the cnn torso reads the lossless grid")
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"activation must be 'tanh' or 'relu', not {self.activation!r}")

    @property
    def hidden_size(self) -> int:
        return 2 * self.gru if self.gru else 1

    @classmethod
    def from_dict(cls, d: dict) -> "NetConfig":
        return config_from_dict(cls, d)


def config_from_dict(cls, d: dict):
    """A frozen net config from its JSON form (lists back to the tuples that keep it hashable)."""
    return cls(**{k: tuple(v) if k in ("hidden", "channels") else v for k, v in d.items()})


def _orthogonal(scale: float):
    return nn.initializers.orthogonal(scale)


class Conv3x3(nn.Module):
    """A 3x3 "SAME" convolution with nn.Conv's parameters, computed as one matmul over the 9 shifted copies of
    its input. XLA:CPU computes a convolution's kernel gradient ~10x slower inside a loop (each epoch of SGD is
    one) than outside; slices and a matmul have no such cliff (docs/profile.md)."""
    features: int
    kernel_init: Callable

    @nn.compact
    def __call__(self, x):  # [N, W, H, C] -> [N, W, H, features]
        kernel = self.param("kernel", self.kernel_init, (3, 3, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        W, H = x.shape[1:3]
        padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
        shifted = [padded[:, i:i + W, j:j + H] for i in range(3) for j in range(3)]
        return jnp.concatenate(shifted, -1) @ kernel.reshape(-1, self.features) + bias


class Torso(nn.Module):
    """Observation -> features (convs, dense layers, optional GRU)."""
    cfg: NetConfig

    @nn.compact
    def __call__(self, hidden, obs, reset):
        cfg = self.cfg
        act = nn.tanh if cfg.activation == "tanh" else nn.relu
        x = obs.astype(jnp.float32)
        if cfg.torso == "cnn":
            for i, c in enumerate(cfg.channels):
                x = act(Conv3x3(c, _orthogonal(np.sqrt(2)), name=f"Conv_{i}")(x))
        x = x.reshape(x.shape[0], -1)
        for width in cfg.hidden:
            x = act(nn.Dense(width, kernel_init=_orthogonal(np.sqrt(2)))(x))
        if cfg.gru:
            hidden = jnp.where(reset[:, None], 0.0, hidden)
            hidden, x = nn.GRUCell(cfg.gru)(hidden, x)
        return hidden, x


class PolicyNet(nn.Module):
    """Separate actor and critic torsos (as PureJaxRL and MAPPO have them: a shared torso lets the value
    loss disturb the policy features, and learns markedly slower here). The hidden state is the two GRU
    states side by side."""
    cfg: NetConfig
    num_actions: int = 6

    @nn.compact
    def __call__(self, hidden, obs, reset):
        g = self.cfg.gru
        h_actor, h_critic = (hidden[:, :g], hidden[:, g:]) if g else (hidden, hidden)
        h_actor, x = Torso(self.cfg, name="actor")(h_actor, obs, reset)
        h_critic, y = Torso(self.cfg, name="critic")(h_critic, obs, reset)
        logits = nn.Dense(self.num_actions, kernel_init=_orthogonal(0.01))(x)
        values = nn.Dense(self.cfg.num_values, kernel_init=_orthogonal(1.0))(y)
        return (jnp.concatenate([h_actor, h_critic], -1) if g else hidden), logits, values

    def initial_hidden(self, batch: int) -> jax.Array:
        return jnp.zeros((batch, self.cfg.hidden_size), jnp.float32)


def without_critic(params):
    """PolicyNet params (stacked or not) with the critic torso and the value head zeroed: the same actions (the
    torsos are separate), in a file that compresses to the actor's size (the agents shipped to play only).
    Flax names the heads in creation order: Dense_0 the logits, Dense_1 the values."""
    def zero_critic(path, leaf):
        names = [getattr(key, "key", None) for key in path]
        return jnp.zeros_like(leaf) if "critic" in names or names[1:2] == ["Dense_1"] else leaf
    return jax.tree_util.tree_map_with_path(zero_critic, params)


def with_context(obs: jax.Array, features: jax.Array) -> jax.Array:
    """A learner's input with extra features (the z-conditioned Cooperator's estimate of its partner's z):
    appended to a flat observation, or as constant planes of a grid one. obs [..., *S], features [..., D]."""
    obs = obs.astype(jnp.float32)
    lead = features.shape[:-1]
    if obs.ndim == len(lead) + 1:
        return jnp.concatenate([obs, features], -1)
    planes = jnp.broadcast_to(features[..., None, None, :], (*obs.shape[:-1], features.shape[-1]))
    return jnp.concatenate([obs, planes], -1)
