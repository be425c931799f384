"""Driving partners through a game: the one place that observes, starts, acts and hears for a batch of seats.

The evaluation rollout, PPO's partner slots and the study's agent seats play a Partner the same way:

    observations = Observations(env, states)     # each encoding built once per step, whoever asks for it
    seat_params = select(partner, params, ids)   # at an episode's start: every seat's identity ...
    pstates = start(partner, seat_params, keys)  # ... and its initial partner state
    actions, pstates = act(partner, seat_params, pstates, observations[partner.obs][:, seat], keys)
    pstates = hear(partner, seat_params, pstates, observations, seat, joint)   # after the joint action

A batch is a leading axis of seats (envs); `shared=True` gives every seat of the batch one identity's params (PPO
plays both slots of an env with the env's partner). Seats are 0 / 1, one for the batch or one per env.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gamma_coop.overcooked import Overcooked, observe
from gamma_coop.partners.base import Partner


class Observations:
    """The observations of a batch of states, [E, 2, ...] by seat, built once per encoding a step asks for."""

    def __init__(self, env: Overcooked, states):
        self.env, self.states, self._built = env, states, {}

    def __getitem__(self, encoding: str) -> jax.Array:
        if encoding not in self._built:
            self._built[encoding] = observe(self.env, encoding, self.states)
        return self._built[encoding]


def select(partner: Partner, params, identities: jax.Array):
    """Every seat's identity's params: identities [E] -> params with a leading axis E."""
    return jax.vmap(lambda i: partner.select(params, i))(identities)


def start(partner: Partner, seat_params, keys: jax.Array, shared: bool = False):
    """The initial partner state of every seat (keys [E])."""
    return jax.vmap(partner.init, in_axes=(None if shared else 0, 0))(seat_params, keys)


def act(partner: Partner, seat_params, pstates, obs: jax.Array, keys: jax.Array, shared: bool = False):
    """(actions [E], partner states) of every seat acting on its own observation (obs [E, ...])."""
    return jax.vmap(partner.act, in_axes=(None if shared else 0, 0, 0, 0))(seat_params, pstates, obs, keys)


def hear(partner: Partner, seat_params, pstates, observations: Observations, seat, joint: jax.Array):
    """The partner states after watching the other player's observation and action (joint [E, 2]); unchanged
    for partners that do not watch."""
    if partner.hear is None:
        return pstates
    other_obs, other_action = (other_seat(x, seat) for x in (observations[partner.hear_obs], joint))
    return jax.vmap(partner.hear)(seat_params, pstates, other_obs, other_action)


def other_seat(x: jax.Array, seat) -> jax.Array:
    """x [E, 2, ...] at the other seat than `seat` (an int for the batch, or one per env)."""
    if isinstance(seat, int):
        return x[:, 1 - seat]
    return jnp.take_along_axis(x, (1 - jnp.asarray(seat)).reshape(-1, *([1] * (x.ndim - 1))), 1)[:, 0]
