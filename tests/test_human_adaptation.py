"""GAMMA-HA's samplers against a plain numpy computation over the same chunks: z_bar is the mean of the encoder
means of 4 random chunks of every human (trajectory, player); human_diag's std their per-dimension sample std."""

import jax
import numpy as np

from gamma_coop.data.sequences import Replayer, random_windows, to_sequences
from gamma_coop.generative.adapt import finetune
from gamma_coop.generative.vae import VAETrainConfig, train_vae
from gamma_coop.nets.vae import VAEConfig, encode
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import random_partner
from gamma_coop.partners import Agent
from gamma_coop.populations.dataset import collect


def test_z_bar_and_human_diag_are_the_moments_of_the_humans_encoder_means(tmp_path):
    env = Overcooked("cramped_room", horizon=120)
    trajectories = collect(env, Agent(random_partner(), jax.numpy.zeros((1, 1))), ["r"], 6, jax.random.PRNGKey(0),
                           meta={"source": "test"})
    seqs = to_sequences(trajectories, env)
    net = VAEConfig(torso="mlp", obs="featurized", hidden=(8,), cond=4, gru=8, latent=3)
    base = train_vae(seqs.subset(range(3)), VAETrainConfig(net=net, epochs=1, batch=8, chunk=50, kl_targets=(1000,),
                                                           kl_target=1000), tmp_path / "base", source="test")
    humans = seqs.subset(range(3, 6))
    tuned = finetune(base, humans, "dft", tmp_path / "dft", source="humans", epochs=1, seed=3)

    # the same chunks, drawn as finetune draws them: 4 random 100-step windows of each (trajectory, player)
    rng = np.random.default_rng(3)
    windows = random_windows(rng, humans, 100)
    owner = windows[:, 0] * 2 + windows[:, 1]
    picked = np.concatenate([rng.choice(np.flatnonzero(owner == k), 4) for k in np.unique(owner)])
    assert len(picked) == 4 * 2 * len(humans)
    replay = Replayer(humans, net.obs, 100)
    means = np.stack([np.asarray(encode(net, tuned.params["encoder"], *replay(windows[[i]]))[0][0]) for i in picked])
    mean, scale = tuned.sampler("human")
    np.testing.assert_allclose(mean, means.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(scale, np.eye(3, dtype=np.float32))
    diag_mean, diag_scale = tuned.sampler("human_diag")
    np.testing.assert_allclose(diag_mean, mean)
    np.testing.assert_allclose(diag_scale, np.diag(np.maximum(means.std(0, ddof=1), 1e-3)), rtol=1e-4)
    assert tuned.manifest["human_latents"] == len(picked)
