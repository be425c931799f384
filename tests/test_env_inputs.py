"""The env at its API boundary: eager calls refuse actions that are not two integers in 0..5 (which the jitted
step would misread: -1 as an orientation, 6 and 7 as no-ops), and the jitted path stays as it was."""

import jax
import numpy as np
import pytest

from gamma_coop.overcooked import Overcooked


@pytest.mark.parametrize("actions", [[-1, -100], [6, 0], [0, 7], [2 ** 31 - 1, 0], [0.5, 1], np.array([1.0, 2.0]),
                                     [[0, 1]], [0], [0, 1, 2], [True, False]])
def test_eager_step_refuses_actions_outside_the_action_space(actions):
    env = Overcooked("cramped_room")
    with pytest.raises(ValueError, match="two integers in 0..5"):
        env.step(None, env.initial_state(), actions)


def test_valid_actions_step_the_same_eagerly_and_under_jit():
    env = Overcooked("cramped_room")
    state = env.initial_state()
    for actions in ([0, 5], np.array([3, 4], np.int32), jax.numpy.array([5, 5])):
        eager, reward, _ = env.step(None, state, actions)
        jitted, jitted_reward, _ = jax.jit(env.step)(None, state, actions)
        assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted)))
        assert float(reward) == float(jitted_reward)
