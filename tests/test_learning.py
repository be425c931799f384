"""Training learns: quick-preset self-play on cramped_room reaches a mean sparse return of 150 within 600k env
steps, and a Cooperator trained with that (fixed, competent) agent scores at least 20 more with it than an
untrained one. Both fail for a policy that does not learn (e.g. a learning rate of 0)."""

import dataclasses

import jax
import numpy as np
import pytest

from gamma_coop.cooperator.train import CooperatorJob, train_cooperator
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners.rollout import Agent, evaluate_pair
from gamma_coop.populations.selfplay import PopulationJob, train_population
from gamma_coop.presets import cooperator_config, selfplay_config
from gamma_coop.rl.loop import load_snapshot
from gamma_coop.sources import PartnerSource, population_partner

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
    member = Agent(*selfplay.partner())
    assert evaluate_pair(env, member, member, EPISODES, jax.random.PRNGKey(1)).mean >= 150


def test_a_cooperator_learns_to_play_with_a_fixed_partner(selfplay, tmp_path):
    ppo = dataclasses.replace(cooperator_config("quick", "cramped_room"), total_steps=300_000, shaping_horizon=150_000)
    job = CooperatorJob("coop", "cramped_room", PartnerSource("population", str(selfplay.path)), ppo, snapshots=2)
    coop, result = train_cooperator(job, tmp_path / "coop")
    env = Overcooked("cramped_room")
    partner = Agent(*selfplay.partner())
    initial = load_snapshot(result.snapshots[0], coop.params)[0]  # the first snapshot: the initial params
    before = Agent(*population_partner(coop, "all", params=initial))
    after = Agent(*population_partner(coop))
    untrained = evaluate_pair(env, before, partner, EPISODES, jax.random.PRNGKey(2)).mean
    trained = evaluate_pair(env, after, partner, EPISODES, jax.random.PRNGKey(2)).mean
    # measured on this machine: 104.4 -> 149.4 as the suite compiles (103.8 -> 139.4 optimised); self-play 229.4
    assert trained >= untrained + 20, (untrained, trained)
    assert np.isfinite(result.history[-1][0]["explained_variance"])
