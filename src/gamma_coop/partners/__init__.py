"""One interface for every partner: population members, BC models, VAE partners (gamma_coop.generative.partner),
scripted and random agents.

A `Partner` is a static description plus a params pytree whose leading axis indexes its identities
(population members). Per env and episode a rollout draws an identity, calls `init` once, and `act` every step:

    init(params_i, key)                    -> partner_state
    act(params_i, partner_state, obs, key) -> (action, partner_state)

`params_i = select(params, identity)` is one identity's params, `obs` one player's observation in the encoding
`obs` names.
A partner that watches the other player also has `hear(params_i, partner_state, other_obs, other_action)`, called
by the rollout after every step's actions.
Because identities are plain array indices, one jitted, vmapped rollout mixes any number of partners.
An `Agent` is a Partner with its params, identities' names and game: what rollouts, trainers and the study take.
"""

from gamma_coop.partners.agent import Agent
from gamma_coop.partners.base import (Partner, constant_partner, mix_partners, policy_partner, random_partner,
                                      select_identity)

__all__ = ["Agent", "Partner", "constant_partner", "mix_partners", "policy_partner", "random_partner",
           "select_identity"]
