"""Flax networks: the actor-critic used by every PPO trainer (and, later, the VAE)."""

from gamma_coop import prng_lowering as _prng_lowering

_prng_lowering.use_unrolled()  # as the env package does: the nets do not import it

from gamma_coop.nets.policy import NetConfig, PolicyNet

__all__ = ["NetConfig", "PolicyNet"]
