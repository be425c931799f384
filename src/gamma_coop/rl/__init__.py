"""PPO (one implementation for every trainer), its driver loop and checkpoints."""

from gamma_coop.rl.ppo import SELF_PLAY, EnvKind, PPOConfig, Runner, Scenario, make_trainer

__all__ = ["SELF_PLAY", "EnvKind", "PPOConfig", "Runner", "Scenario", "make_trainer"]
