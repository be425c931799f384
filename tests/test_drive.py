"""The one partner driver (`partners.drive`): observations built once per encoding and step, the other seat's
column for one seat per batch or one per env, and hearing only for partners that watch."""

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.overcooked import Overcooked
from gamma_coop.partners import drive, random_partner
from gamma_coop.partners.base import Partner


def test_each_encoding_is_observed_once_per_step(monkeypatch):
    env = Overcooked("cramped_room")
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    built = []
    monkeypatch.setattr(drive, "observe", lambda env, encoding, states: built.append(encoding) or jnp.zeros((3, 2)))
    observations = drive.Observations(env, states)
    for encoding in ("lossless", "featurized", "lossless", "featurized"):
        observations[encoding]
    assert built == ["lossless", "featurized"]


def test_the_other_seat_is_the_same_for_one_seat_or_one_per_env():
    x = jnp.arange(4 * 2 * 3).reshape(4, 2, 3)
    for seat in (0, 1):
        np.testing.assert_array_equal(drive.other_seat(x, seat), x[:, 1 - seat])
        np.testing.assert_array_equal(drive.other_seat(x, jnp.full(4, seat)), x[:, 1 - seat])
    mixed = drive.other_seat(x, jnp.array([0, 1, 1, 0]))
    np.testing.assert_array_equal(mixed, jnp.stack([x[0, 1], x[1, 0], x[2, 0], x[3, 1]]))


def test_only_partners_that_watch_hear_the_other_player():
    env = Overcooked("cramped_room")
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    joint = jnp.array([[1, 4], [2, 5]])
    plain = random_partner()
    assert drive.hear(plain, None, "untouched", drive.Observations(env, states), 0, joint) == "untouched"
    mimic = Partner("mimic", 1, lambda params, key: jnp.zeros((), jnp.int32), lambda p, s, o, k: (s, s),
                    hear_obs="featurized", hear=lambda params, state, other_obs, other_action: other_action)
    heard = drive.hear(mimic, jnp.zeros((2, 1)), jnp.zeros(2, jnp.int32), drive.Observations(env, states),
                       jnp.array([0, 1]), joint)
    np.testing.assert_array_equal(heard, [4, 2])  # env 0 sits in seat 0 (hears seat 1), env 1 in seat 1
