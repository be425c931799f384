"""Named configurations. "quick" fits a 2-core laptop in minutes; "paper" is the paper's appendix.

Quick self-play: separate 64-64 tanh MLPs (actor, critic) on the 96 featurized values, 32 envs x 128 steps per
update, lr 2e-3. On cramped_room that reaches a mean sparse return of 200 in ~0.4M env steps, about twice as
fast in wall time as the same MLP on the flattened 520-value lossless grid (whose first layer is 90% of the
compute). The featurized encoding cannot see objects on counters (overcooked_ai's quirk): on forced_coordination
(won by passing items over counters) and counter_circuit (where featurized self-play learned to pick up soups
and park them on counters, never serving one in 4M steps, while the lossless grid serves 150+ by 1.5M) the
quick net reads the lossless grid instead.
Paper: CNN [32, 64, 32] + 64 + GRU 64 (ReLU), 200 envs x 400 steps, 15 epochs, lr 5e-4 (the appendix table);
population members are feed-forward (the official code's self-play agents use a CNN without a GRU).
"""

from __future__ import annotations

import dataclasses

from gamma_coop.nets.policy import NetConfig
from gamma_coop.rl.ppo import PPOConfig

PRESETS = ("quick", "paper")

QUICK_NET = NetConfig(torso="mlp", obs="featurized", hidden=(64, 64), activation="tanh")
LOSSLESS_LAYOUTS = ("forced_coordination", "counter_circuit_o_1order")
PAPER_NET = NetConfig(torso="cnn", obs="lossless", hidden=(64,), channels=(32, 64, 32), gru=64, activation="relu")


def _check(preset: str) -> None:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")


def quick_net(layout: str = "cramped_room") -> NetConfig:
    return dataclasses.replace(QUICK_NET, obs="lossless") if layout in LOSSLESS_LAYOUTS else QUICK_NET


def selfplay_config(preset: str = "quick", layout: str = "cramped_room") -> PPOConfig:
    _check(preset)
    if preset == "quick":
        return PPOConfig(num_envs=32, num_steps=128, total_steps=1_500_000, epochs=4, minibatches=4, lr=2e-3,
                         shaping_horizon=1_000_000, updates_per_call=10, net=quick_net(layout))
    return PPOConfig(num_envs=200, num_steps=400, total_steps=20_000_000, epochs=15, minibatches=4, lr=5e-4,
                     shaping_horizon=10_000_000, updates_per_call=1,
                     net=dataclasses.replace(PAPER_NET, gru=0))


def paper_cooperator_config() -> PPOConfig:
    """The appendix's Cooperator PPO: recurrent, 200 envs x 400 steps, 15 epochs; shaping for 100M steps."""
    return PPOConfig(num_envs=200, num_steps=400, total_steps=100_000_000, epochs=15, minibatches=4, lr=5e-4,
                     shaping_horizon=100_000_000, chunk_len=20, updates_per_call=1, net=PAPER_NET)


def cooperator_config(preset: str = "quick", layout: str = "cramped_room") -> PPOConfig:
    """Cooperator PPO. quick: the quick self-play network and batch, 1M env steps, shaping over the first half
    (a fixed partner pool is an easier, less shifting target than self-play); paper: the appendix's."""
    _check(preset)
    if preset == "quick":
        return dataclasses.replace(selfplay_config("quick", layout), total_steps=1_000_000, shaping_horizon=500_000)
    return paper_cooperator_config()
