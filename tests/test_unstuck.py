"""Carroll et al.'s unstuck rule for BC agents: when the player's position *and* orientation have not changed
over the last k steps, every action it took in them is ruled out. Checked with a policy of fixed preferences
(N > S > E > W > STAY > INTERACT, played greedily) on mixed histories, in both observation encodings."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import policy_partner

N, S, E, W, STAY, INTERACT = range(6)
PREFERENCES = jnp.array([6.0, 5.0, 4.0, 3.0, 2.0, 1.0])


def _fixed_policy(net: NetConfig, obs):
    params = PolicyNet(net).init(jax.random.PRNGKey(0), jnp.zeros((1, 1)), obs[None], jnp.ones(1, bool))

    def fixed(path, x):  # the actor head (top-level Dense_0): logits = PREFERENCES whatever the observation
        name = jax.tree_util.keystr(path)
        if not name.startswith("['params']['Dense_0']"):
            return x
        return PREFERENCES if name.endswith("['bias']") else jnp.zeros_like(x)
    return jax.tree_util.tree_map_with_path(fixed, params)


def _obs(encoding: str, x: int, y: int, facing: int):
    """An observation of a player at (x, y) facing `facing`, in the game's own encoding."""
    env = Overcooked("cramped_room")
    state = env.reset(jax.random.PRNGKey(0))
    state = state.replace(pos=state.pos.at[0].set(jnp.array([x, y])), dir=state.dir.at[0].set(facing))
    return (env.lossless_obs if encoding == "lossless" else env.featurized_obs)(state)[0]


# (x, y, facing) seen at each step, and the action the rule leaves the greedy policy
STUCK = [((1, 2, N), N)] * 3 + [((1, 2, N), S), ((1, 2, N), E), ((1, 2, N), W), ((1, 2, N), N)]
TURNING = [((1, 2, N), N), ((1, 2, S), N), ((1, 2, N), N), ((1, 2, N), N), ((1, 2, E), N)]
MOVING = [((1, 1, N), N), ((1, 2, N), N), ((1, 2, N), N), ((1, 2, N), N), ((1, 2, N), S)]


@pytest.mark.parametrize("encoding", ["featurized", "lossless"])
@pytest.mark.parametrize("history", [STUCK, TURNING, MOVING], ids=["stuck", "turning", "moving"])
def test_unstuck_rules_out_every_action_of_an_unmoved_window(encoding, history):
    net = NetConfig(obs=encoding, hidden=(4,), activation="relu")
    params = _fixed_policy(net, _obs(encoding, 1, 2, N))
    partner = policy_partner(net, 1, greedy=True, unstuck_steps=3)
    state = partner.init(params, jax.random.PRNGKey(0))
    for t, ((x, y, facing), want) in enumerate(history):
        action, state = partner.act(params, state, _obs(encoding, x, y, facing), jax.random.PRNGKey(t))
        assert int(action) == want, f"step {t}"


def test_by_default_a_policy_partner_samples_and_has_no_unstuck_rule():
    net = NetConfig(obs="featurized", hidden=(4,), activation="relu")
    obs = _obs("featurized", 1, 2, N)
    params = _fixed_policy(net, obs)
    sampling = policy_partner(net, 1)
    state = sampling.init(params, jax.random.PRNGKey(0))
    sampled = {int(sampling.act(params, state, obs, jax.random.PRNGKey(t))[0]) for t in range(200)}
    assert len(sampled) > 1  # not the argmax (N) every time: softmax(PREFERENCES) gives S ~24%
    greedy = policy_partner(net, 1, greedy=True)
    state = greedy.init(params, jax.random.PRNGKey(0))
    for t in range(6):  # never moving, yet N every step: nothing is ruled out
        action, state = greedy.act(params, state, obs, jax.random.PRNGKey(t))
        assert int(action) == N, f"step {t}"


@pytest.mark.parametrize("encoding", ["featurized", "lossless"])
def test_a_recurrent_partner_keeps_its_memory_under_the_rule(encoding):
    """While the rule does not fire (the player moves every step), a GRU partner with the rule acts and remembers
    exactly as the same partner without it."""
    net = NetConfig(obs=encoding, hidden=(8,), gru=4)
    obs = [_obs(encoding, x, y, N) for x, y in [(1, 1), (1, 2), (2, 2), (3, 2), (3, 1), (2, 1)]]
    params = PolicyNet(net).init(jax.random.PRNGKey(1), jnp.zeros((1, net.hidden_size)), obs[0][None],
                                 jnp.ones(1, bool))
    plain, ruled = policy_partner(net, 1, greedy=True), policy_partner(net, 1, greedy=True, unstuck_steps=2)
    s_plain, s_ruled = plain.init(params, jax.random.PRNGKey(0)), ruled.init(params, jax.random.PRNGKey(0))
    for t, o in enumerate(obs):
        a_plain, s_plain = plain.act(params, s_plain, o, jax.random.PRNGKey(t))
        a_ruled, s_ruled = ruled.act(params, s_ruled, o, jax.random.PRNGKey(t))
        assert int(a_plain) == int(a_ruled), f"step {t}"
        np.testing.assert_array_equal(s_plain, s_ruled[0], err_msg=f"step {t}")
