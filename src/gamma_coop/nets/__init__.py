"""Flax networks: the actor-critic used by every PPO trainer (and, later, the VAE)."""

from gamma_coop.nets.policy import NetConfig, PolicyNet

__all__ = ["NetConfig", "PolicyNet"]
