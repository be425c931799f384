"""Training learns: quick-preset self-play on cramped_room reaches a mean sparse return of 150 within 600k env
steps, and a Cooperator trained beside a partner that does nothing learns to cook alone (untrained ~0, trained
20+ in every seed). Both fail for a policy that does not learn (e.g. a learning rate of 0)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.overcooked import Overcooked
from gamma_coop.overcooked.state import STAY
from gamma_coop.partners import constant_partner, policy_partner
from gamma_coop.partners import Agent
from gamma_coop.partners.rollout import evaluate_pair
from gamma_coop.populations.selfplay import PopulationJob, train_population
from gamma_coop.presets import cooperator_config, selfplay_config
from gamma_coop.rl.loop import init_runs
from gamma_coop.rl.ppo import EnvKind, Scenario, make_trainer

pytestmark = pytest.mark.slow
EPISODES = 16


@pytest.fixture(scope="module")
def selfplay(tmp_path_factory):
    job = PopulationJob("selfplay", "cramped_room", selfplay_config("quick", "cramped_room", 600_000), seed=0,
                        snapshots=2)
    pop, _ = train_population(job, tmp_path_factory.mktemp("selfplay") / "sp")
    return pop


def test_quick_self_play_reaches_150(selfplay):
    env = Overcooked("cramped_room")
    member = selfplay.agent()
    assert evaluate_pair(env, member, member, EPISODES, jax.random.PRNGKey(1)).mean >= 150


def test_a_cooperator_learns_to_cook_beside_a_partner_that_does_nothing():
    """With a partner that only stays, every soup is the Cooperator's own, so an untrained one scores ~0 (a
    competent partner scores 100+ beside an untrained Cooperator, which left the old margin inside the spread
    between machines). Measured on the 2-core machine it was written on, seeds 0-2 in one vmapped run, 300k steps:
    untrained 0.6 / 0.6 / 0.6, trained 44.4 / 43.8 / 53.8 (16 episodes per seat). The bounds sit far outside that
    spread: untrained under 5 (two soups in 32 episodes), trained at least 20 in every seed."""
    seeds, steps = 3, 300_000
    cfg = dataclasses.replace(cooperator_config("quick", "cramped_room"), total_steps=steps, shaping_horizon=steps // 2)
    env = Overcooked("cramped_room", horizon=cfg.horizon)
    stay, stay_params = constant_partner(STAY), jnp.zeros((1, 1))
    trainer = make_trainer(cfg, env, Scenario((EnvKind("cooperator", partner=True),)), stay)
    runner = init_runs(trainer, jax.random.split(jax.random.PRNGKey(0), seeds), stay_params)
    initial = runner.params
    train = jax.jit(jax.vmap(trainer.train, in_axes=(0, None, None)))
    for _ in range(steps // (cfg.steps_per_update * cfg.updates_per_call)):
        runner, metrics = train(runner, stay_params, None)
    cooperators, partner = policy_partner(cfg.net, seeds), Agent(stay, stay_params)

    def returns(params):
        return [evaluate_pair(env, Agent(cooperators, params), partner, EPISODES, jax.random.PRNGKey(2), id_a=m).mean
                for m in range(seeds)]
    untrained, trained = returns(initial), returns(runner.params)
    assert max(untrained) < 5 and min(trained) >= 20, (untrained, trained)
    assert np.isfinite(np.asarray(metrics["explained_variance"])).all()
