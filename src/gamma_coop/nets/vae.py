"""The GAMMA VAE: encoder q(z | tau) and decoder p(a_t | z, tau_0..t-1).

Encoder and decoder share one body shape (the official design): the observation through a torso (the paper's
CNN [32, 64, 32] on the lossless grid, or an MLP on the featurized values at the CPU preset) and dense layers
with LayerNorm; a conditioning vector -- the one-hot action for the encoder, z for the decoder -- through two
dense layers and LayerNorm; both concatenated, a dense layer, a GRU, LayerNorm. The encoder's head is a
diagonal Gaussian whose log-std is a learned, state-independent parameter, read at the last step of the
trajectory; the decoder's head is a categorical over the six actions at every step.

Each module called is one time step, batched: `(hidden, obs, cond) -> (hidden, out)`, so the same decoder serves
play (one step per env step inside a rollout). `encode` and `decode` run [B, T] chunks: the per-step layers for
all steps at once, then a scan of only the GRU's recurrence (most of the work no longer waits on the previous
step); steps where `mask` is False leave the GRU state untouched.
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
    """One time step is `__call__(hidden, obs, cond) -> (hidden, features)`. Everything before the GRU's recurrence
    depends on the step's inputs alone, so sequences compute it for all steps at once (`inputs`, any leading
    shape) and scan only `recur`, the part that needs the previous hidden state: one small matmul per step.
    The GRU is written out (the gate formulas of flax's GRUCell) to hoist its input projection as well."""
    cfg: VAEConfig

    def setup(self):
        cfg = self.cfg
        self.torso = Torso(cfg.torso_config)
        self.obs_norm = nn.LayerNorm()
        self.cond_in, self.cond_out, self.cond_norm = nn.Dense(cfg.cond), nn.Dense(cfg.cond), nn.LayerNorm()
        self.joint = nn.Dense(cfg.gru)
        self.gates_x = nn.Dense(3 * cfg.gru)                                          # r, z, n from the input
        self.gates_h = nn.Dense(3 * cfg.gru, kernel_init=nn.initializers.orthogonal())  # ... from the hidden state
        self.out_norm = nn.LayerNorm()

    def inputs(self, obs, cond):
        """The input half of the GRU's gates [..., 3 x gru] for observations [..., *obs] and conditions [..., c];
        a condition with fewer leading axes (the decoder's z [B, L] for obs [B, T, ...]) holds for every step."""
        lead = obs.shape[:obs.ndim - (1 if self.cfg.obs == "featurized" else 3)]
        _, x = self.torso(None, obs.reshape(-1, *obs.shape[len(lead):]), None)
        x = self.obs_norm(x).reshape(*lead, -1)
        c = self.cond_norm(nn.relu(self.cond_out(nn.relu(self.cond_in(cond)))))
        c = jnp.broadcast_to(c.reshape(*c.shape[:-1], *[1] * (x.ndim - c.ndim), c.shape[-1]), (*lead, c.shape[-1]))
        return self.gates_x(nn.relu(self.joint(jnp.concatenate([x, c], -1))))

    def recur(self, hidden, gates_x):
        r_x, z_x, n_x = jnp.split(gates_x, 3, -1)
        r_h, z_h, n_h = jnp.split(self.gates_h(hidden), 3, -1)
        r, z = nn.sigmoid(r_x + r_h), nn.sigmoid(z_x + z_h)
        return (1 - z) * jnp.tanh(n_x + r * n_h) + z * hidden

    def features(self, hidden):
        return self.out_norm(hidden)

    def __call__(self, hidden, obs, cond):
        hidden = self.recur(hidden, self.inputs(obs, cond))
        return hidden, self.features(hidden)


class Encoder(nn.Module):
    """q: one step `(hidden, obs, action) -> (hidden, mean, log_std)`; q(z | tau) is read at the last step."""
    cfg: VAEConfig

    def setup(self):
        self.body = Body(self.cfg)
        self.mean = nn.Dense(self.cfg.latent)
        self.log_std = self.param("log_std", nn.initializers.zeros, (self.cfg.latent,))

    def inputs(self, obs, action):
        return self.body.inputs(obs, jax.nn.one_hot(action, NUM_ACTIONS))

    def recur(self, hidden, gates_x):
        return self.body.recur(hidden, gates_x)

    def head(self, hidden):
        mean = self.mean(self.body.features(hidden))
        return mean, jnp.broadcast_to(self.log_std, mean.shape)

    def __call__(self, hidden, obs, action):
        hidden = self.recur(hidden, self.inputs(obs, action))
        return (hidden, *self.head(hidden))


class Decoder(nn.Module):
    """p: one step `(hidden, obs, z) -> (hidden, action logits)`."""
    cfg: VAEConfig

    def setup(self):
        self.body = Body(self.cfg)
        self.logits = nn.Dense(NUM_ACTIONS)

    def inputs(self, obs, z):
        return self.body.inputs(obs, z)

    def recur(self, hidden, gates_x):
        return self.body.recur(hidden, gates_x)

    def head(self, hidden):
        return self.logits(self.body.features(hidden))

    def __call__(self, hidden, obs, z):
        hidden = self.recur(hidden, self.inputs(obs, z))
        return hidden, self.head(hidden)


def init_vae(cfg: VAEConfig, key, obs_example) -> dict:
    """{"encoder": ..., "decoder": ...} for observations shaped like obs_example (one observation)."""
    k1, k2 = jax.random.split(key)
    h, o = jnp.zeros((1, cfg.gru)), jnp.asarray(obs_example)[None]
    return {"encoder": Encoder(cfg).init(k1, h, o, jnp.zeros(1, jnp.int32)),
            "decoder": Decoder(cfg).init(k2, h, o, jnp.zeros((1, cfg.latent)))}


def _hidden_states(module: nn.Module, params, gates_x, mask, every_step: bool = True):
    """The GRU's hidden state after every step [B, T, gru] (or only after the last, [B, gru]) from the inputs'
    gates [B, T, 3 gru]; steps where mask is False keep the previous state."""
    def step(hidden, inputs):
        g, m = inputs
        hidden = jnp.where(m[:, None], module.apply(params, hidden, g, method="recur"), hidden)
        return hidden, hidden if every_step else None
    B = mask.shape[0]
    last, hidden = jax.lax.scan(step, jnp.zeros((B, module.cfg.gru), gates_x.dtype),
                                (jnp.swapaxes(gates_x, 0, 1), jnp.swapaxes(mask, 0, 1)))
    return jnp.swapaxes(hidden, 0, 1) if every_step else last


def encode(cfg: VAEConfig, enc_params, obs, actions, mask):
    """q(z | chunk) for chunks obs [B, T, ...], actions [B, T]: (mean [B, L], log_std [B, L]), read from the GRU
    state after the chunk's last valid step (the scan's final state: masked steps leave it alone)."""
    module = Encoder(cfg)
    gates = module.apply(enc_params, obs, actions, method="inputs")
    return module.apply(enc_params, _hidden_states(module, enc_params, gates, mask, every_step=False), method="head")


def decode(cfg: VAEConfig, dec_params, obs, z, mask):
    """Action logits [B, T, 6] of the decoder conditioned on z [B, L] (held for the whole chunk)."""
    module = Decoder(cfg)
    hidden = _hidden_states(module, dec_params, module.apply(dec_params, obs, z, method="inputs"), mask)
    return module.apply(dec_params, hidden, method="head")
