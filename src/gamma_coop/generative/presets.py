"""VAE presets. quick: MLP torso (on the encoding the layout's quick policies read), 128-unit GRU, latent 16,
40 epochs. paper: the appendix's CNN [32, 64, 32] + 3 x 256 + GRU 256, latent 16, 500 epochs, lr 5e-4."""

from __future__ import annotations

from gamma_coop.generative.vae import VAETrainConfig
from gamma_coop.nets.vae import VAEConfig
from gamma_coop.populations.presets import PRESETS, quick_net


def vae_config(preset: str = "quick", layout: str = "cramped_room", **overrides) -> VAETrainConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if preset == "quick":
        cfg = dict(net=VAEConfig(torso="mlp", obs=quick_net(layout).obs, hidden=(128,), cond=64, gru=128, latent=16),
                   epochs=40, lr=1e-3)
    else:
        cfg = dict(net=VAEConfig(torso="cnn", obs="lossless", hidden=(256, 256, 256), cond=256, gru=256, latent=16),
                   epochs=500, lr=5e-4)
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return VAETrainConfig(**cfg)
