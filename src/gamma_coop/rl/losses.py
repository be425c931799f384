"""PPO's estimates and losses, pure functions of arrays: GAE, the clipped surrogate with its value and entropy
terms, per-kind advantage normalisation, the running value statistics (MAPPO's ValueNorm), explained variance."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from gamma_coop.rl.config import PPOConfig


def gae(values, rewards, dones, last_value, gamma: float, lam: float):
    """Generalised advantage estimates and value targets. values/rewards [T, E, 2], dones [T, E] (the
    transition ended its episode), last_value [E, 2] the value of the state after the last transition."""
    def body(carry, x):
        next_adv, next_value = carry
        value, reward, done = x
        live = 1.0 - done[:, None]
        delta = reward + gamma * next_value * live - value
        adv = delta + gamma * lam * live * next_adv
        return (adv, value), adv
    _, adv = jax.lax.scan(body, (jnp.zeros_like(last_value), last_value), (values, rewards, dones), reverse=True)
    return adv, adv + values


def ppo_loss(cfg: PPOConfig, logits, values, batch: dict, value_stats):
    """The PPO objective of one minibatch from the network's outputs (logits [L, N, A], every critic head's
    values [L, N, K]): the clipped surrogate, the clipped or Huber value loss (on normalised targets under
    value_norm), minus the entropy bonus; each term a `weight`-weighted sum over the trained samples (`mask`)
    divided by their number. batch: action, log_prob, value, advantage, target, mask, weight [L, N]; head [N],
    the critic head of each sequence. Returns (loss, metrics)."""
    value = jnp.take_along_axis(values, batch["head"][None, :, None], -1)[..., 0]
    log_probs = jax.nn.log_softmax(logits)
    log_prob = jnp.take_along_axis(log_probs, batch["action"][..., None], -1)[..., 0]
    entropy = -jnp.sum(jnp.exp(log_probs) * log_probs, -1)
    ratio = jnp.exp(log_prob - batch["log_prob"])
    adv = batch["advantage"]
    pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
    target = normalise(cfg, value_stats, batch["target"])
    old_value = normalise(cfg, value_stats, batch["value"])
    if cfg.value_loss == "clipped":
        clipped = old_value + jnp.clip(value - old_value, -cfg.clip_eps, cfg.clip_eps)
        vl = 0.5 * jnp.maximum(jnp.square(value - target), jnp.square(clipped - target))
    else:
        vl = optax.huber_loss(value, target, delta=cfg.huber_delta)
    w = batch["weight"]
    denom = jnp.maximum(jnp.sum(batch["mask"]), 1.0)
    mean = lambda x: jnp.sum(w * x) / denom
    loss = mean(pg) + cfg.vf_coef * mean(vl) - cfg.ent_coef * mean(entropy)
    masked = lambda x: jnp.sum(batch["mask"] * x) / denom
    return loss, dict(policy_loss=mean(pg), value_loss=mean(vl), entropy=mean(entropy),
                      approx_kl=masked((ratio - 1) - jnp.log(ratio)),
                      clip_fraction=masked((jnp.abs(ratio - 1) > cfg.clip_eps).astype(jnp.float32)))


def explained_variance(values, targets, mask):
    """1 - Var(target - value) / Var(target) over the trained samples: 1 for a perfect critic, 0 for one that
    predicts the mean, negative for a worse one."""
    n = jnp.maximum(mask.sum(), 1.0)
    var = lambda x: jnp.sum(mask * jnp.square(x - jnp.sum(mask * x) / n)) / n
    return 1.0 - var(targets - values) / jnp.maximum(var(targets), 1e-8)


def normalise_per_kind(advantage, mask, kinds, num_kinds):
    """Advantages normalised separately within each env kind's trained samples, so a kind's loss weight
    (not its reward scale) sets its share of the gradient."""
    out = advantage
    for k in range(num_kinds):
        m = mask * (kinds == k)[None, :, None]
        n = jnp.maximum(m.sum(), 1.0)
        mean = jnp.sum(m * advantage) / n
        std = jnp.sqrt(jnp.sum(m * jnp.square(advantage - mean)) / n)
        out = jnp.where(m > 0, (advantage - mean) / (std + 1e-8), out)
    return out


VALUE_NORM_DECAY = 0.999


def value_moments(stats):
    debias = jnp.maximum(stats[2], 1e-5)
    mean, mean_sq = stats[0] / debias, stats[1] / debias
    return mean, jnp.maximum(mean_sq - mean ** 2, 1e-2)


def update_value_stats(stats, targets, mask):
    m = mask.astype(jnp.float32)
    n = jnp.maximum(m.sum(), 1.0)
    batch = jnp.array([jnp.sum(m * targets) / n, jnp.sum(m * targets ** 2) / n, 1.0])
    return stats * VALUE_NORM_DECAY + batch * (1 - VALUE_NORM_DECAY)


def normalise(cfg, stats, x):
    if not cfg.value_norm:
        return x
    mean, var = value_moments(stats)
    return (x - mean) / jnp.sqrt(var)
