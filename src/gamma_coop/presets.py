"""Every named configuration, in one place. "quick" fits a 2-core laptop in minutes; "cpu" is the quick preset at
the paper's population size with a recurrent Cooperator, for replicated experiments on a CPU (hours); "paper" is the
paper's appendix. Library code takes configurations as arguments; the CLI and `gamma run` resolve a preset name here.

Quick self-play: separate 64-64 tanh MLPs (actor, critic) on the 96 featurized values, 32 envs x 128 steps per
update, lr 2e-3. On cramped_room that reaches a mean sparse return of 200 in ~0.4M env steps, about twice as
fast in wall time as the same MLP on the flattened 520-value lossless grid (whose first layer is 90% of the
compute). The featurized encoding cannot see objects on counters (overcooked_ai's quirk): on forced_coordination
(won by passing items over counters) and counter_circuit (where featurized self-play learned to pick up soups
and park them on counters, never serving one in 4M steps, while the lossless grid serves 150+ by 1.5M) the
quick net reads the lossless grid instead.
Paper: CNN [32, 64, 32] + 64 + GRU 64 (ReLU), 200 envs x 400 steps, 15 epochs, lr 5e-4 (the appendix table);
population members are feed-forward (the official code's self-play agents use a CNN without a GRU).
VAE: quick = MLP torso (on the encoding the layout's quick policies read), 128-unit GRU (64 in `gamma run`),
latent 16, 40 epochs (24 in `gamma run`);
paper = the appendix's CNN [32, 64, 32] + 3 x 256 + GRU 256, latent 16, 500 epochs, lr 5e-4.
CPU: quick everywhere except the FCP / MEP / CoMeDi populations (10 runs, 2 of them held out: the paper's 8
training members; 5M self-play steps per run on the lossless layouts) and the Cooperator: the quick MLP with a
64-unit GRU after it, BPTT chunks of 16 steps, 2 Cooperator seeds per base seed (the base seed is the unit of
replication: results/replicated/PLAN.md).
Population sizes and `gamma run`'s sizes (datasets, epochs, evaluation episodes) are at the end.
"""

from __future__ import annotations

import dataclasses

from typing import Optional

from gamma_coop.generative.vae import VAETrainConfig
from gamma_coop.nets.policy import NetConfig
from gamma_coop.nets.vae import VAEConfig
from gamma_coop.rl.ppo import PPOConfig

PRESETS = ("quick", "cpu", "paper")
QUICK_BASED = ("quick", "cpu")  # the presets whose self-play, VAE and shaping are the quick ones

QUICK_NET = NetConfig(torso="mlp", obs="featurized", hidden=(64, 64), activation="tanh")
LOSSLESS_LAYOUTS = ("forced_coordination", "counter_circuit_o_1order")
PAPER_NET = NetConfig(torso="cnn", obs="lossless", hidden=(64,), channels=(32, 64, 32), gru=64, activation="relu")


def check_preset(preset: str) -> None:
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, not {preset!r}")


def _base(preset: str) -> str:
    """The preset whose self-play, VAE and shaping `preset` uses."""
    check_preset(preset)
    return "quick" if preset in QUICK_BASED else preset


def quick_net(layout: str = "cramped_room") -> NetConfig:
    return dataclasses.replace(QUICK_NET, obs="lossless") if layout in LOSSLESS_LAYOUTS else QUICK_NET


# The official code's MAPPO settings (DESIGN.md, "The official GAMMA code"): one minibatch of the whole rollout,
# a constant learning rate, Huber value loss on ValueNorm-normalised targets, gradients clipped at norm 10.
OFFICIAL_PPO = dict(minibatches=1, anneal_lr=False, value_loss="huber", huber_delta=10.0, value_norm=True,
                    max_grad_norm=10.0)

# The share of a run's env steps over which the shaped reward is annealed to 0, so that a run given another budget
# (--population-steps, --cooperator-steps, --steps) anneals over the same share of it.
SHAPING_FRACTIONS = {"quick": dict(selfplay=2 / 3, cooperator=0.5), "paper": dict(selfplay=0.5, cooperator=1.0)}


def with_budget(cfg: PPOConfig, total_steps: Optional[int], shaping_fraction: float) -> PPOConfig:
    """cfg run for `total_steps` env steps (None: its own), the shaped reward annealed over `shaping_fraction` of
    them."""
    steps = int(total_steps if total_steps is not None else cfg.total_steps)
    return dataclasses.replace(cfg, total_steps=steps, shaping_horizon=int(round(shaping_fraction * steps)))


def selfplay_config(preset: str = "quick", layout: str = "cramped_room",
                    total_steps: Optional[int] = None) -> PPOConfig:
    """Self-play PPO (self-play, FCP and MEP members); total_steps per run replaces the preset's, and the shaping
    horizon scales with it. paper: the official settings with random start cells, as its self-play agents."""
    preset = _base(preset)
    if preset == "quick":
        cfg = PPOConfig(num_envs=32, num_steps=128, total_steps=1_500_000, epochs=4, minibatches=4, lr=2e-3,
                        updates_per_call=10, net=quick_net(layout))
    else:
        cfg = PPOConfig(num_envs=200, num_steps=400, total_steps=20_000_000, epochs=15, lr=5e-4, random_start=True,
                        updates_per_call=1, net=dataclasses.replace(PAPER_NET, gru=0), **OFFICIAL_PPO)
    return with_budget(cfg, total_steps, SHAPING_FRACTIONS[preset]["selfplay"])


def comedi_config(preset: str = "quick", layout: str = "cramped_room", total_steps: Optional[int] = None) -> PPOConfig:
    """CoMeDi's PPO, per convention: the self-play one with twice its budget unless total_steps is given."""
    cfg = selfplay_config(preset, layout)
    return with_budget(cfg, total_steps if total_steps is not None else 2 * cfg.total_steps,
                       SHAPING_FRACTIONS[_base(preset)]["selfplay"])


def paper_cooperator_config(total_steps: Optional[int] = None) -> PPOConfig:
    """The appendix's Cooperator PPO: recurrent, 200 envs x 400 steps, 15 epochs, lr 5e-4; shaping over all of its
    100M steps; the official MAPPO settings and fixed start cells."""
    cfg = PPOConfig(num_envs=200, num_steps=400, total_steps=100_000_000, epochs=15, lr=5e-4, random_start=False,
                    chunk_len=20, updates_per_call=1, net=PAPER_NET, **OFFICIAL_PPO)
    return with_budget(cfg, total_steps, SHAPING_FRACTIONS["paper"]["cooperator"])


def cooperator_config(preset: str = "quick", layout: str = "cramped_room",
                      total_steps: Optional[int] = None) -> PPOConfig:
    """Cooperator PPO for total_steps (None: the preset's), the shaping horizon scaled with it. quick: the quick
    self-play network and batch, 1M env steps, shaping over the first half (a fixed partner pool is an easier,
    less shifting target than self-play); cpu: the quick one with a GRU of 64 after the MLP (a Cooperator with
    memory can infer which partner it has), CPU_COOPERATOR_STEPS by default; paper: the appendix's."""
    check_preset(preset)
    if preset == "paper":
        return paper_cooperator_config(total_steps)
    quick = selfplay_config("quick", layout)
    if preset == "cpu":
        quick = dataclasses.replace(quick, net=dataclasses.replace(quick.net, gru=64), chunk_len=16)
    default = CPU_COOPERATOR_STEPS if preset == "cpu" else 1_000_000
    return with_budget(quick, total_steps if total_steps is not None else default,
                       SHAPING_FRACTIONS[_base(preset)]["cooperator"])


# Provisional: results/replicated/PLAN.md chooses stage 2's budget from FCP's curve on a base seed of its own (the
# last fifth of training gains under 5% with bc_test) and passes it as --cooperator-steps.
CPU_COOPERATOR_STEPS = 3_000_000


def vae_config(preset: str = "quick", layout: str = "cramped_room", width: Optional[int] = None,
               population: Optional[str] = None, **overrides) -> VAETrainConfig:
    """The VAE's network and training; `width` narrows the quick network (dense and GRU width, the
    conditioning half of it); `population` (the method whose data it models: fcp, mep, comedi) sets the KL
    target by `kl_target`; overrides set any other field (None: the preset's)."""
    if _base(preset) == "quick":
        cfg = dict(net=VAEConfig(torso="mlp", obs=quick_net(layout).obs, hidden=(128,), cond=64, gru=128, latent=16),
                   epochs=40, lr=1e-3)
    else:
        cfg = dict(net=VAEConfig(torso="cnn", obs="lossless", hidden=(256, 256, 256), cond=256, gru=256, latent=16),
                   epochs=500, lr=5e-4)
    if width is not None:
        cfg["net"] = dataclasses.replace(cfg["net"], hidden=(width,), cond=width // 2, gru=width)
    cfg["kl_target"] = kl_target(layout, population)
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return VAETrainConfig(**cfg)


MEP_ENTROPY_ALPHA = 0.01  # MEP's population-entropy bonus weight (the paper's)

# Populations: runs per method, the last `*_heldout` of them kept out of training as evaluation partners (FCP seeds,
# MEP members, CoMeDi conventions); FCP and MEP keep init / mid / final checkpoints of every training run.
POPULATION_SIZES = {
    "quick": dict(fcp_seeds=4, heldout=1, mep_members=4, mep_heldout=1, comedi_conventions=4, comedi_heldout=1),
    "cpu": dict(fcp_seeds=10, heldout=2, mep_members=10, mep_heldout=2, comedi_conventions=10, comedi_heldout=2),
    "paper": dict(fcp_seeds=10, heldout=2, mep_members=10, mep_heldout=2, comedi_conventions=10, comedi_heldout=2),
}


def population_sizes(preset: str) -> dict:
    check_preset(preset)
    return dict(POPULATION_SIZES[preset])


def kl_target(layout: str, population: Optional[str]) -> float:
    """The KL target of the VAE of a population's data (the paper's appendix): 7 for forced_coordination's
    CoMeDi population, 32 otherwise (also for data of no one population: human data, mixed sources)."""
    return 7 if (layout, population) == ("forced_coordination", "comedi") else 32


# `gamma run`'s sizes beside the populations' (None: the network presets' own value). The quick VAE: 2,000
# episodes among the training members (plus a quarter among the held-out ones), 24 epochs, our band schedule (its
# few epochs leave a linear beta little room to bring KL down to the target); paper: the official schedule.
RUN_SIZES = {
    "quick": dict(seeds=3, population_steps=1_000_000, dataset_episodes=2000, vae_epochs=24, vae_width=64,
                  vae_schedule="band", finetune_epochs=15, eval_episodes=48, curve_points=6),
    "paper": dict(seeds=5, population_steps=None, dataset_episodes=100_000, vae_epochs=None, vae_width=None,
                  vae_schedule="official", finetune_epochs=30, eval_episodes=100, curve_points=20),
}


RUN_SIZES["cpu"] = {**RUN_SIZES["quick"], "seeds": 2, "curve_points": 10}

# The `cpu` preset's self-play budget per run on the two layouts where 1M steps had only begun to score: the first
# candidate of results/replicated/PLAN.md's self-play search whose final member reached a return of 100 (5M: 160 on
# counter_circuit_o_1order, 200 on forced_coordination; results/replicated/stage2/selfplay/selfplay.md).
CPU_POPULATION_STEPS = {"counter_circuit_o_1order": 5_000_000, "forced_coordination": 5_000_000}


def run_sizes(preset: str, layout: Optional[str] = None) -> dict:
    """Every size `gamma run` takes from its preset (on `layout`, where the preset sizes it per layout): Cooperator
    seeds, populations, datasets, epochs, episodes."""
    check_preset(preset)
    sizes = {**POPULATION_SIZES[preset], **RUN_SIZES[preset]}
    if preset == "cpu" and layout in CPU_POPULATION_STEPS:
        sizes["population_steps"] = CPU_POPULATION_STEPS[layout]
    return sizes
