"""Cooperators: PPO against a partner source (population, BC model, VAE), and the z-conditioned variant."""
