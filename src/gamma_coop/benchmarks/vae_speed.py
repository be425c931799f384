"""`gamma bench vae`: ELBO training throughput of the quick and paper VAEs, beside what this CPU can do.

Timed: `gamma_coop.generative.vae.make_train_step`, the step `train_vae` runs (forward and backward through the
encoder and the decoder over [batch, chunk] windows, AdamW), on windows of random-play trajectories gathered
from the cached observations, as in training. Throughput is player-steps (one player's step of one window) per
second, the best of `repeats` timed runs of `calls` steps. Beside it, in the same process:

* the FLOPs a player-step needs, counted from the network's shapes: 2 per multiply-add of every dense layer and
  convolution of one encoder step and one decoder step, times 3 for forward and backward (XLA's own cost analysis
  counts a scan's body once, not once per step); and the GFLOP/s that the measured throughput attains;
* the anchor, this CPU's reach: the GFLOP/s of a large float32 matmul ([2048, 1024] x [1024, 1024]), the best
  case for the same hardware, so `attained / reach` is the share of the machine the step uses;
* the minor page faults per step: glibc returns XLA's per-call blocks (tens of MB) to the kernel on free, so
  every call maps them in again (docs/profile.md);
* the same network run the straightforward way, every layer of a step inside the time scan (what the VAE did
  before the per-step layers were hoisted out of it), and the window source replaying every window from its
  trajectory's start instead of gathering cached observations.
"""

from __future__ import annotations

import dataclasses
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.data.sequences import Replayer, random_windows, to_sequences
from gamma_coop.generative.vae import gaussian_kl, make_train_step, optimizer
from gamma_coop.nets.vae import Decoder, Encoder, init_vae
from gamma_coop.overcooked import Overcooked, example_obs
from gamma_coop.partners import random_partner
from gamma_coop.partners import Agent
from gamma_coop.populations.dataset import played_trajectories


@dataclasses.dataclass
class VAERecord:
    preset: str
    layout: str
    variant: str                 # "hoisted" (ours) | "per-step scan" | "replayed windows" | "matmul reach"
    batch: int
    player_steps_per_s: float    # (for the matmul: nan)
    mflop_per_player_step: float
    gflops: float                # attained
    compile_s: float             # the first call: compiling it, and (replayed windows) the replay
    faults_per_step: float       # minor page faults per timed call


def matmul_reach(repeats: int = 5) -> VAERecord:
    a = jax.random.normal(jax.random.PRNGKey(0), (2048, 1024))
    b = jax.random.normal(jax.random.PRNGKey(1), (1024, 1024))
    f = jax.jit(lambda a, b: a @ b)
    seconds, compile_s, faults = _best_time(lambda: f(a, b), repeats, calls=10)
    return VAERecord("-", "-", "matmul reach", 2048, float("nan"), float("nan"), 2 * 2048 * 1024 * 1024 / seconds / 1e9,
                     compile_s, faults)


def training_flops(net, obs_shape) -> float:
    """FLOPs of one player-step of ELBO training: 3 x 2 x the multiply-adds of an encoder and a decoder step."""
    def dense(n_in, n_out):
        return n_in * n_out
    if net.torso == "cnn":
        cells, c_in, macs = int(np.prod(obs_shape[:-1])), obs_shape[-1], 0
        for c in net.channels:
            macs, c_in = macs + cells * 9 * c_in * c, c
        width = cells * c_in
    else:
        macs, width = 0, int(np.prod(obs_shape))
    for h in net.hidden:
        macs, width = macs + dense(width, h), h
    body = macs + dense(width + net.cond, net.gru) + 2 * dense(net.gru, 3 * net.gru)
    encoder = body + dense(6, net.cond) + dense(net.cond, net.cond)   # the action's conditioning, every step
    decoder = body + dense(net.gru, 6)                                # z's conditioning: once per chunk
    return 3 * 2 * (encoder + decoder)


def _best_time(run, repeats: int, calls: int) -> tuple[float, float, float]:
    """(best seconds per call over `repeats` runs of `calls` calls, seconds of the first call, minor page faults
    per timed call)."""
    t0 = time.perf_counter()
    jax.block_until_ready(run())
    compile_s = time.perf_counter() - t0
    best, faults = float("inf"), resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            out = run()
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best, compile_s, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / (repeats * calls)


def random_play(layout: str, episodes: int = 32, seed: int = 0):
    env = Overcooked(layout)
    agent = Agent(random_partner(), jnp.zeros(1))
    ids = np.zeros((episodes, 2), np.int64)
    return to_sequences(played_trajectories(env, agent, agent, ids, jax.random.PRNGKey(seed), lambda row: {}))


def _per_step_loss(net, params, obs, actions, mask, key, beta):
    """The ELBO with every layer of a step inside the time scan (the straightforward recurrent formulation)."""
    enc, dec = Encoder(net), Decoder(net)
    B = actions.shape[0]
    xs = (jnp.swapaxes(obs, 0, 1), jnp.swapaxes(actions, 0, 1), jnp.swapaxes(mask, 0, 1))

    def enc_step(carry, x):
        hidden, mean = carry
        o, a, m = x
        new, step_mean, log_std = enc.apply(params["encoder"], hidden, o, a)
        return (jnp.where(m[:, None], new, hidden), jnp.where(m[:, None], step_mean, mean)), log_std

    (_, mean), log_std = jax.lax.scan(enc_step, (jnp.zeros((B, net.gru)), jnp.zeros((B, net.latent))), xs)
    log_std = log_std[-1]
    z = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)

    def dec_step(hidden, x):
        o, a, m = x
        new, logits = dec.apply(params["decoder"], hidden, o, z)
        logp = jnp.take_along_axis(jax.nn.log_softmax(logits), a[:, None], -1)[:, 0]
        return jnp.where(m[:, None], new, hidden), jnp.where(m, logp, 0.0)

    _, logp = jax.lax.scan(dec_step, jnp.zeros((B, net.gru)), xs)
    steps = jnp.maximum(mask.sum(), 1)
    kl = gaussian_kl(mean, log_std)
    return (-logp.sum() + beta * kl.sum()) / steps, (logp.sum() / steps, kl.mean())


def _per_step_train_step(net, opt):
    import optax

    @jax.jit
    def step(state_pv, batch, key, beta):
        params, opt_state = state_pv
        (loss, aux), grads = jax.value_and_grad(lambda p: _per_step_loss(net, p, *batch, key, beta),
                                                has_aux=True)(params)
        updates, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), (loss, *aux)
    return step


def bench_vae(preset: str, cfg, layout: str, seqs, variants=("hoisted", "per-step scan", "replayed windows"),
              repeats: int = 3, calls: int = 5) -> list[VAERecord]:
    """Records of the VAE training step of `cfg` (a VAETrainConfig) on `seqs`, one per variant."""
    net = cfg.net
    params = init_vae(net, jax.random.PRNGKey(0), example_obs(layout, net.obs))
    opt = optimizer(cfg)
    state = (params, opt.init(params))
    windows = random_windows(np.random.default_rng(0), seqs, cfg.chunk)[:cfg.batch]
    cached = Replayer(seqs, net.obs, cfg.chunk, cached=True)
    batch = cached(windows)
    key, beta = jax.random.PRNGKey(1), jnp.float32(0.1)
    flops = training_flops(net, batch[0].shape[2:])
    out = []
    for variant in variants:
        step = _per_step_train_step(net, opt) if variant == "per-step scan" else make_train_step(net, opt)
        if variant == "replayed windows":
            replay = Replayer(seqs, net.obs, cfg.chunk)
            run = lambda step=step, replay=replay: step(state, replay(windows), key, beta)  # noqa: E731
        else:
            run = lambda step=step: step(state, batch, key, beta)  # noqa: E731
        seconds, compile_s, faults = _best_time(run, repeats, calls)
        rate = cfg.batch * cfg.chunk / seconds
        out.append(VAERecord(preset, layout, variant, cfg.batch, rate, flops / 1e6, flops * rate / 1e9, compile_s,
                             faults))
    return out
