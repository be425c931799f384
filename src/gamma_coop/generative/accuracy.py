"""How often a VAE's decoder predicts a player's actions: its most likely action against the action taken, with
z from the whole chunk, from its first half only, or the prior's mean."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.data.sequences import Replayer, second_half
from gamma_coop.nets.vae import VAEConfig, decode, encode

ACCURACY_MODES = ("posterior", "online", "prior")


def action_accuracy(cfg: VAEConfig, params, replay: Replayer, windows: np.ndarray, mode: str,
                    batch: int = 256) -> float:
    """Per-step accuracy of the decoder's most likely action, z chosen by `mode`:
    posterior -- the mean of q(z | the whole chunk) (reconstruction; q has seen the actions it is scored on),
    online    -- the mean of q(z | the chunk's first half), scored on the second half only (no peeking),
    prior     -- z = 0, the prior's mean (what the decoder knows without any latent)."""
    if mode not in ACCURACY_MODES:
        raise ValueError(f"mode must be one of {ACCURACY_MODES}")
    sums = np.zeros(2)
    for i in range(0, len(windows), batch):
        sums += np.asarray(_accuracy_batch(cfg, mode, params, replay(windows[i:i + batch])))
    return float(sums[0] / max(sums[1], 1))


def scored_steps(mask, mode: str):
    """The steps a mode scores: all valid steps, or (online) those in the second half of the chunk."""
    return second_half(mask) if mode == "online" else mask


@functools.partial(jax.jit, static_argnums=(0, 1))
def _accuracy_batch(cfg: VAEConfig, mode: str, params, batch):
    obs, actions, mask = batch
    if mode == "prior":
        z = jnp.zeros((actions.shape[0], cfg.latent))
    else:
        seen = mask & ~scored_steps(mask, mode) if mode == "online" else mask
        z = encode(cfg, params["encoder"], obs, actions, seen)[0]
    scored = scored_steps(mask, mode)
    logits = decode(cfg, params["decoder"], obs, z, mask)
    return jnp.stack([jnp.sum((logits.argmax(-1) == actions) & scored), scored.sum()]).astype(jnp.float32)
