"""Human-adaptive GAMMA (GAMMA-HA): fine-tune a VAE on a little human data and centre the sampler on humans.

* DFT trains the decoder only (the encoder, hence q and its KL, stay those of the base model);
* FFT trains both, beta annealed linearly up to a larger KL weight (the paper's remedy for FFT overfitting
  small data; the official scripts: 0.01 -> 2), the model chosen by the base model's KL target (by the rule of
  its `schedule`).
z_bar = the mean of the encoder means over `chunks` random chunks of every human (trajectory, player); the
samplers N(z_bar, I) ("human") and N(z_bar, diag(empirical variance)) ("human_diag") join the manifest.
`marginal_log_likelihood` measures how well a sampler explains held-out humans:
    (1 / steps) * sum_chunks log (1/K) sum_k p(a_chunk | z_k),  z_k ~ sampler.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from rich.console import Console

from gamma_coop.artifacts import write_manifest
from gamma_coop.data.sequences import Replayer, Sequences, covering_windows, random_windows
from gamma_coop.generative.vae import (VAE, VAETrainConfig, load_vae, posterior_means, sample_latent,
                                       sampled_log_likelihoods, train_vae)

MODES = ("dft", "fft")


def finetune(vae: VAE, human: Sequences, mode: str, out: Path, *, source: str, beta: float = 2.0, epochs: int = 30,
             lr: float = 5e-4, seed: int = 0, resume: bool = False, console: Optional[Console] = None) -> VAE:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, not {mode!r}")
    if (human.env.layout.name, human.env.dynamics) != (vae.layout, vae.dynamics):
        raise ValueError(f"human data is {human.env.layout.name}/{human.env.dynamics}, the VAE was trained on "
                         f"{vae.layout}/{vae.dynamics}")
    base = VAETrainConfig.from_dict(vae.manifest["config"])
    # DFT leaves q untouched, so no KL target applies and beta stays at `beta`; FFT anneals beta from the base
    # model's start to `beta` (the official scripts: 0.01 -> 2) and is selected by the base model's KL target.
    target = math.inf if mode == "dft" else base.kl_target
    cfg = dataclasses.replace(base, epochs=epochs, lr=lr, beta_schedule="linear",
                              beta_start=beta if mode == "dft" else base.beta_start, beta_end=beta,
                              val_fraction=0.25, kl_targets=(target,), kl_target=target, seed=seed,
                              train="decoder" if mode == "dft" else "all")
    tuned = train_vae(human, cfg, out, source=source, resume=resume, init_params=vae.params, console=console,
                      extra={"finetune": {"mode": mode, "beta": beta, "base": str(vae.path)}})
    means = human_latents(tuned, human, chunks=4, seed=seed)
    z_bar, std = means.mean(0), means.std(0, ddof=1) if len(means) > 1 else np.ones(means.shape[1])
    samplers = {"human": {"mean": z_bar.tolist(), "std": [1.0] * len(z_bar)},
                "human_diag": {"mean": z_bar.tolist(), "std": np.maximum(std, 1e-3).tolist()}}
    tuned.manifest["samplers"] = samplers
    tuned.manifest["human_latents"] = len(means)
    write_manifest(out, tuned.manifest)
    return load_vae(out)


def human_latents(vae: VAE, seqs: Sequences, chunks: int, seed: int = 0, chunk: int = 100) -> np.ndarray:
    """Encoder means [rows * 2 * chunks, L] of `chunks` random chunks of every (trajectory, player)."""
    rng = np.random.default_rng(seed)
    windows = random_windows(rng, seqs, chunk)
    keys = windows[:, 0] * 2 + windows[:, 1]
    pick = np.concatenate([rng.choice(np.flatnonzero(keys == k), chunks) for k in np.unique(keys)])
    return encode_windows(vae, Replayer(seqs, vae.net.obs, chunk), windows[pick])


def encode_windows(vae: VAE, replay: Replayer, windows: np.ndarray, batch: int = 256) -> np.ndarray:
    """Posterior means [N, L] of the windows under `vae`'s encoder."""
    return posterior_means(vae.net, vae.params["encoder"], replay, windows, batch)


def marginal_log_likelihood(vae: VAE, seqs: Sequences, sampler: tuple, *, samples: int = 32, key, chunk: int = 100,
                            batch: int = 16) -> float:
    """Per-step log-likelihood of every step of `seqs` (both players) under z ~ sampler = (mean, scale), K samples
    per chunk."""
    windows = covering_windows(seqs, chunk)
    replay = Replayer(seqs, vae.net.obs, chunk)
    mean, scale = (jnp.asarray(x) for x in sampler)
    total, steps = 0.0, 0
    for i in range(0, len(windows), batch):
        obs, actions, mask = replay(windows[i:i + batch])
        total += float(_marginal(vae.net, vae.params["decoder"], obs, actions, mask, mean, scale,
                                 jax.random.fold_in(key, i), samples))
        steps += int(mask.sum())
    return total / steps


@functools.partial(jax.jit, static_argnums=(0, 8))
def _marginal(net, dec_params, obs, actions, mask, mean, scale, key, samples):
    z = sample_latent(mean, scale, jax.random.normal(key, (samples, actions.shape[0], net.latent)))
    per_chunk = sampled_log_likelihoods(net, dec_params, obs, actions, mask, z)
    return jnp.sum(jax.nn.logsumexp(per_chunk, 0) - jnp.log(samples))
