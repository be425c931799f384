"""The PPO objective term by term against a plain numpy computation on a tiny batch: the clipped surrogate on
both sides of the clip, clipped and Huber value losses, value normalisation, the entropy bonus, per-sample loss
weights over the trained samples, the critic head of each env kind, the reported KL and clip fraction; and advantages
normalised per env kind."""

import dataclasses

import numpy as np
import pytest

from gamma_coop.rl.losses import normalise_per_kind, ppo_loss, update_value_stats
from gamma_coop.rl.ppo import PPOConfig

CFG = PPOConfig(num_envs=2, num_steps=4, minibatches=1, clip_eps=0.2, vf_coef=0.5, ent_coef=0.01)
rng = np.random.default_rng(0)
L, N, A, K = 1, 8, 6, 3
LOGITS = rng.normal(size=(L, N, A)).astype(np.float32)
VALUES = rng.normal(size=(L, N, K)).astype(np.float32) * 3
ACTION = rng.integers(0, A, (L, N))
HEAD = np.array([0, 1, 2, 0, 1, 2, 0, 0])
# ratios new / old: inside the clip, above 1 + eps and below 1 - eps, each with positive and negative advantages
RATIO = np.array([[1.05, 1.6, 0.4, 0.95, 1.6, 0.4, 1.3, 0.7]])
ADV = np.array([[1.0, 1.0, 1.0, -1.0, -1.0, -1.0, 2.0, -2.0]])


def _np_log_softmax(x):
    x = x - x.max(-1, keepdims=True)
    return x - np.log(np.exp(x).sum(-1, keepdims=True))


def _batch(mask, weight):
    lp = np.take_along_axis(_np_log_softmax(LOGITS), ACTION[..., None], -1)[..., 0]
    old_value = np.take_along_axis(VALUES, HEAD[None, :, None], -1)[..., 0] + rng.normal(size=(L, N)) * 0.5
    return dict(action=ACTION, log_prob=(lp - np.log(RATIO)).astype(np.float32), value=old_value.astype(np.float32),
                advantage=ADV.astype(np.float32), target=(old_value + rng.normal(size=(L, N)) * 20).astype(np.float32),
                mask=mask.astype(np.float32), weight=weight.astype(np.float32), head=HEAD)


def _expected(cfg, batch, stats):
    log_probs = _np_log_softmax(LOGITS.astype(np.float64))
    value = np.take_along_axis(VALUES, HEAD[None, :, None], -1)[..., 0].astype(np.float64)
    ratio = np.exp(np.take_along_axis(log_probs, ACTION[..., None], -1)[..., 0] - batch["log_prob"])
    pg = -np.minimum(ratio * ADV, np.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * ADV)
    target, old = batch["target"].astype(np.float64), batch["value"].astype(np.float64)
    if cfg.value_norm:
        debias = max(stats[2], 1e-5)
        mean, var = stats[0] / debias, max(stats[1] / debias - (stats[0] / debias) ** 2, 1e-2)
        target, old = (target - mean) / np.sqrt(var), (old - mean) / np.sqrt(var)
    if cfg.value_loss == "clipped":
        clipped = old + np.clip(value - old, -cfg.clip_eps, cfg.clip_eps)
        vl = 0.5 * np.maximum((value - target) ** 2, (clipped - target) ** 2)
    else:
        err = np.abs(value - target)
        vl = np.where(err <= cfg.huber_delta, 0.5 * err ** 2, cfg.huber_delta * (err - 0.5 * cfg.huber_delta))
    entropy = -(np.exp(log_probs) * log_probs).sum(-1)
    n = max(batch["mask"].sum(), 1.0)
    mean_of = lambda x: (batch["weight"] * x).sum() / n
    return {"loss": mean_of(pg) + cfg.vf_coef * mean_of(vl) - cfg.ent_coef * mean_of(entropy),
            "policy_loss": mean_of(pg), "value_loss": mean_of(vl), "entropy": mean_of(entropy),
            "clip_fraction": (batch["mask"] * (np.abs(ratio - 1) > cfg.clip_eps)).sum() / n,
            "approx_kl": (batch["mask"] * ((ratio - 1) - np.log(ratio))).sum() / n}


@pytest.mark.parametrize("value_loss, value_norm", [("clipped", False), ("huber", False), ("clipped", True),
                                                    ("huber", True)])
def test_the_objective_matches_numpy(value_loss, value_norm):
    cfg = dataclasses.replace(CFG, value_loss=value_loss, value_norm=value_norm, huber_delta=5.0)
    mask = np.array([[1, 1, 1, 1, 1, 1, 1, 0]])
    weight = mask * np.array([[1.0, 0.25, 1.0, 0.25, 1.0, 0.25, 1.0, 1.0]])  # per env kind: 0.25 for cross-play
    batch = _batch(mask, weight)
    stats = np.asarray(update_value_stats(np.zeros(3), batch["target"] * 0.5 + 3.0, mask))
    loss, metrics = ppo_loss(cfg, LOGITS, VALUES, batch, stats)
    expected = _expected(cfg, batch, stats)
    assert float(loss) == pytest.approx(expected["loss"], rel=1e-5)
    for key in ("policy_loss", "value_loss", "entropy", "clip_fraction", "approx_kl"):
        assert float(metrics[key]) == pytest.approx(expected[key], rel=1e-5, abs=1e-7), key
    assert float(metrics["clip_fraction"]) == pytest.approx(5 / 7)  # four outside the clip, one masked out
    one = np.zeros((L, N))
    one[0, 2] = 1  # a single trained sample: every mean is its own value
    batch = _batch(one, one)
    loss, _ = ppo_loss(cfg, LOGITS, VALUES, batch, stats)
    assert float(loss) == pytest.approx(_expected(cfg, batch, stats)["loss"], rel=1e-5)
    # targets of small variance: normalised by the floor of 1e-2 on the variance, not by a larger one
    small = np.asarray(update_value_stats(np.zeros(3), batch["target"] * 0.01, mask))
    loss, _ = ppo_loss(cfg, LOGITS, VALUES, batch, small)
    assert float(loss) == pytest.approx(_expected(cfg, batch, small)["loss"], rel=1e-5)


def test_value_statistics_are_moving_moments_of_the_trained_targets():
    targets = np.array([[1.0, 2.0, 3.0, 100.0]], np.float32)
    mask = np.array([[1, 1, 1, 0]], np.float32)
    np.testing.assert_allclose(update_value_stats(np.zeros(3), targets, mask), 0.001 * np.array([2.0, 14 / 3, 1.0]),
                               rtol=1e-5)
    one = np.array([[0, 1, 0, 0]], np.float32)  # one trained sample: its moments
    np.testing.assert_allclose(update_value_stats(np.array([1.0, 2.0, 1.0]), targets, one),
                               0.999 * np.array([1.0, 2.0, 1.0]) + 0.001 * np.array([2.0, 4.0, 1.0]), rtol=1e-5)


def test_the_surrogate_is_pessimistic_on_both_sides_of_the_clip():
    batch = _batch(np.ones((L, N)), np.ones((L, N)))
    _, metrics = ppo_loss(CFG, LOGITS, VALUES, batch, np.zeros(3))
    # by hand: -min(r A, clip(r) A) for each of the eight samples
    by_hand = [-1.05, -1.2, -0.4, 0.95, 1.6, 0.8, -2.4, 1.6]
    assert float(metrics["policy_loss"]) == pytest.approx(np.mean(by_hand), rel=1e-5)


def test_each_sequence_is_scored_on_its_own_critic_head():
    cfg = dataclasses.replace(CFG, value_loss="huber", huber_delta=1e9)  # a plain 0.5 squared error
    batch = _batch(np.ones((L, N)), np.ones((L, N)))
    for head in (HEAD, np.zeros(N, int)):
        _, metrics = ppo_loss(cfg, LOGITS, VALUES, {**batch, "head": head}, np.zeros(3))
        assert float(metrics["value_loss"]) == pytest.approx(_value_loss_on(VALUES, head, batch), rel=1e-5)
    assert _value_loss_on(VALUES, HEAD, batch) != pytest.approx(_value_loss_on(VALUES, np.zeros(N, int), batch))


def _value_loss_on(values, head, batch):
    value = np.take_along_axis(values, head[None, :, None], -1)[..., 0]
    return np.mean(0.5 * (value - batch["target"]) ** 2)


def test_advantages_are_normalised_within_each_env_kind():
    adv = rng.normal(size=(5, 6, 2)) * np.array([1.0, 1.0, 10.0, 10.0, 100.0, 100.0])[None, :, None] + 3.0
    mask = (rng.random((5, 6, 2)) < 0.8).astype(np.float32)
    mask[:, 4:] = 0
    mask[2, 5, 1] = 1  # the third kind has one trained sample: it normalises to 0
    kinds = np.array([0, 0, 1, 1, 2, 2])  # three kinds, as CoMeDi's (two would hide a kind pooled with the others)
    out = np.asarray(normalise_per_kind(adv.astype(np.float32), mask, kinds, 3))
    assert out[2, 5, 1] == 0
    for k in (0, 1, 2):
        m = (mask > 0) & (kinds == k)[None, :, None]
        np.testing.assert_allclose(out[m], (adv[m] - adv[m].mean()) / (adv[m].std() + 1e-8), rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(out[mask == 0], adv[mask == 0].astype(np.float32))  # untrained: untouched
