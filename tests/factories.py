"""Small artifacts for tests, made in a second without training."""

import jax
import jax.numpy as jnp

from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.partners.population import Member, save_population


def tiny_population(path, method: str = "test", returns=(0.0, 0.0, 0.0), layout: str = "cramped_room"):
    """Three untrained featurized members a, b and c (c held out) on `layout`, old dynamics."""
    net = NetConfig(obs="featurized", hidden=(8,))
    params = jax.tree.map(lambda *x: jnp.stack(x), *[
        PolicyNet(net).init(jax.random.PRNGKey(i), jnp.zeros((1, 1)), jnp.zeros((1, 96)), jnp.ones(1, bool))
        for i in range(3)])
    members = [Member(name, i, "final", 0, r, name == "c") for i, (name, r) in enumerate(zip("abc", returns))]
    return save_population(path, method=method, layout=layout, dynamics="old", horizon=400, net=net,
                           members=members, params=params, config={})
