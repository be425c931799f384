"""Is the VAE a good partner model? How well it predicts held-out behaviour (action accuracy with z from the
posterior, inferred online, or 0, beside a BC model on the same steps; the data's likelihood under latent
samplers), and whether its partners are competent (returns with a population's members, beside the members' own
cross-play). Whether they reach behaviour the members do not: `gamma_coop.evaluation.coverage`."""

from __future__ import annotations

from typing import Optional

import jax
import numpy as np

from gamma_coop.data.sequences import Replayer, covering_windows, to_sequences
from gamma_coop.generative.adapt import marginal_log_likelihood
from gamma_coop.generative.partner import vae_agent
from gamma_coop.generative.accuracy import ACCURACY_MODES, action_accuracy
from gamma_coop.generative.vae import VAE, evaluate
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners.bc import bc_accuracy
from gamma_coop.partners.population import Population
from gamma_coop.partners.rollout import mean_se, play
from gamma_coop.populations.dataset import pair_schedule


def vae_accuracy(model: VAE, trajectories: list, source: str, bc: Optional[Population] = None,
                 samplers: tuple[str, ...] = (), samples: int = 32, seed: int = 0) -> dict:
    """{"data", "trajectories", "vae_ll", "vae_kl", ..., "vae_accuracy_MODE", "bc_accuracy[_second_half]",
    "marginal_ll_SAMPLER"} on the trajectories' covering windows of the VAE's chunk length."""
    for name in samplers:
        model.sampler(name)  # an unknown sampler fails before the work
    seqs = to_sequences(trajectories)
    chunk = int(model.manifest["config"]["chunk"])
    windows = covering_windows(seqs, chunk)
    replay = Replayer(seqs, model.net.obs, chunk)
    key = jax.random.PRNGKey(seed)
    metrics = evaluate(model.net, model.params, replay, windows, key)
    record = {"data": source, "trajectories": len(seqs), **{f"vae_{k}": v for k, v in metrics.items()}}
    for mode in ACCURACY_MODES:
        record[f"vae_accuracy_{mode}"] = action_accuracy(model.net, model.params, replay, windows, mode)
    if bc is not None:
        params = jax.tree.map(lambda p: p[0], bc.params)  # a BC model has one member
        for half in (False, True):
            record[f"bc_accuracy{'_second_half' if half else ''}"] = bc_accuracy(
                bc.net, params, Replayer(seqs, bc.net.obs, chunk), windows, second_half_only=half)
    for name in samplers:
        record[f"marginal_ll_{name}"] = marginal_log_likelihood(model, seqs, model.sampler(name), samples=samples,
                                                                key=key)
    return record


def vae_with_population(model: VAE, pop: Population, sampler: str = "prior", episodes: int = 8,
                        temperature: float = 1.0, seed: int = 0) -> dict:
    """VAE partners (a new z every episode) with each training member in both seats, `episodes` times, beside
    every ordered pair of members `episodes` times: their returns (is a VAE partner competent?). Whether
    VAE partners reach behaviour the members do not is `gamma_coop.evaluation.coverage`."""
    if (pop.layout, pop.dynamics) != (model.layout, model.dynamics):
        raise ValueError(f"the VAE plays {model.layout}/{model.dynamics}, the population {pop.layout}/{pop.dynamics}")
    env = Overcooked(pop.layout, pop.dynamics, horizon=pop.horizon)
    members = pop.agent("train")
    m = members.partner.num_identities
    partner = vae_agent(model, (sampler,), temperature)
    key = jax.random.PRNGKey(seed)
    pairs = pair_schedule(m, m * m * episodes, np.random.default_rng(seed))  # every ordered pair `episodes` times
    xp_returns, _, _ = play(env, members, members, pairs, jax.random.fold_in(key, 1))
    ids = np.repeat(np.arange(m), episodes)
    r0, _, _ = play(env, partner, members, np.stack([np.zeros_like(ids), ids], 1), jax.random.fold_in(key, 2))
    r1, _, _ = play(env, members, partner, np.stack([ids, np.zeros_like(ids)], 1), jax.random.fold_in(key, 3))
    vae_returns = np.concatenate([r0, r1])
    mean, se = mean_se(vae_returns)
    return {"members": m, "member_return": float(xp_returns.mean()), "vae_return": mean, "vae_return_se": se,
            "vae_episodes": len(vae_returns)}
