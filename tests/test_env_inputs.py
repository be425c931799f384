"""The env at its API boundary: the constructor refuses arguments it would misread (a horizon of 0, -5 or 2.5, a
layout that is not one); a state of another layout is refused by step and both observation builders, eagerly
and under jit; eager calls refuse actions that are not two integers in 0..5 (which the jitted step would
misread: -1 as an orientation, 6 and 7 as no-ops), and the jitted path stays as it was."""

import jax
import numpy as np
import pytest

from gamma_coop.overcooked import Overcooked


@pytest.mark.parametrize("horizon", [0, -5, 2.5, "400", True, None])
def test_the_constructor_refuses_a_horizon_that_is_not_a_positive_whole_number(horizon):
    with pytest.raises(ValueError, match="horizon must be a positive whole number"):
        Overcooked("cramped_room", horizon=horizon)


def test_the_constructor_refuses_what_is_not_a_layout_and_a_bad_probability():
    with pytest.raises(TypeError, match="layout must be a layout name.*not int 123"):
        Overcooked(123)
    with pytest.raises(ValueError, match="random_object_prob"):
        Overcooked("cramped_room", random_object_prob=1.5)
    assert Overcooked("cramped_room", horizon=np.int64(7)).horizon == 7


@pytest.mark.parametrize("actions", [[-1, -100], [6, 0], [0, 7], [2 ** 31 - 1, 0], [0.5, 1], np.array([1.0, 2.0]),
                                     [[0, 1]], [0], [0, 1, 2], [True, False]])
def test_eager_step_refuses_actions_outside_the_action_space(actions):
    env = Overcooked("cramped_room")
    with pytest.raises(ValueError, match="two integers in 0..5"):
        env.step(None, env.initial_state(), actions)


def test_a_state_of_another_layout_is_refused_with_a_clear_error():
    env, other = Overcooked("cramped_room"), Overcooked("coordination_ring").initial_state()
    calls = [lambda s: env.step(None, s, [0, 0]), env.lossless_obs, env.featurized_obs]
    for call in calls + [jax.jit(c) for c in calls]:
        with pytest.raises(ValueError, match="25 grid cells but cramped_room has 20: a state of another layout"):
            call(other)


def test_valid_actions_step_the_same_eagerly_and_under_jit():
    env = Overcooked("cramped_room")
    state = env.initial_state()
    for actions in ([0, 5], np.array([3, 4], np.int32), jax.numpy.array([5, 5])):
        eager, reward, _ = env.step(None, state, actions)
        jitted, jitted_reward, _ = jax.jit(env.step)(None, state, actions)
        assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted)))
        assert float(reward) == float(jitted_reward)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_population_whose_params_are_not_finite_is_refused_at_load(tmp_path, bad):
    from factories import tiny_population
    from study_support import write_config
    from typer.testing import CliRunner

    from gamma_coop.artifacts import CheckpointError, read_checkpoint, save_checkpoint
    from gamma_coop.cli import app
    from gamma_coop.partners.population import PARAMS, load_population
    path = tiny_population(tmp_path / "runs" / "pop")  # under the study's agent roots (its folder's runs/)
    good = load_population(path)
    meta = read_checkpoint(path / PARAMS)[0]
    damaged = jax.tree.map(lambda x: np.asarray(x).copy(), good.params)
    leaf = jax.tree.leaves(damaged)[0]
    leaf.reshape(-1)[0] = bad
    save_checkpoint(path / PARAMS, damaged, meta)
    with pytest.raises(CheckpointError, match="1 NaN or infinite values"):
        load_population(path)
    r = CliRunner().invoke(app, ["eval", "--a", str(path), "--b", "scripted:random", "--episodes", "2"])
    assert r.exit_code == 2 and "NaN or infinite" in r.output and "Traceback" not in r.output
    config = write_config(tmp_path)                       # a study that would serve it
    config.write_text(config.read_text().replace('"scripted:random"', f'"population:{path}"'))
    assert f"population:{path}" in config.read_text()
    r = CliRunner().invoke(app, ["study", "serve", "--config", str(config), "--port", "8798"])
    assert r.exit_code == 2 and "NaN or infinite" in r.output and "Traceback" not in r.output, r.output
