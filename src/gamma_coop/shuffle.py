"""`permutation(key, n)`: `jax.random.permutation(key, n)` to the bit, built from sorts that XLA:CPU runs fast.

JAX shuffles by stable key-value sorts on random 32-bit keys, two rounds for the PPO minibatches' 4,096 or
8,192 rows. XLA:CPU runs a key-value sort by calling a compiled comparator once per comparison. A sort of one
uint32 array goes to `std::sort` instead: the permutation of 4,096 rows takes 0.55 ms against JAX's 2.13 ms here
(`tools/permutation_ab.py`, docs/profile.md). A stable sort by a 32-bit key is
two such sorts, least significant digit first. The first sorts the key's low bits with each row's position packed
below them. The second sorts the high bits with each row's rank from the first sort packed below them. The keys
are the same and so is the order, so the permutation is the same (tests/test_shuffle.py). Positions must fit in
16 bits; above 2**16 rows it is JAX's own.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

MAX_ROWS = 1 << 16


def rounds(n: int) -> int:
    """How many sorts JAX's shuffle makes for n rows (its heuristic, so the keys drawn are the same)."""
    return int(np.ceil(3 * np.log(max(1, n)) / np.log(np.iinfo(np.uint32).max)))


def stable_order(sort_keys: jax.Array) -> jax.Array:
    """int32 positions that put uint32 `sort_keys` [..., n] (n <= 2**16) in ascending order, ties in their
    original order: `lax.sort_key_val(sort_keys, arange(n))[1]`."""
    n = sort_keys.shape[-1]
    p = max(1, math.ceil(math.log2(n)))  # bits of a position
    below = jnp.uint32((1 << p) - 1)
    position = jnp.arange(n, dtype=jnp.uint32)
    low = sort_keys & jnp.uint32((1 << (32 - p)) - 1)
    by_low = jnp.sort((low << p) | position) & below                     # rows by (low bits, position)
    high = jnp.take_along_axis(sort_keys, by_low.astype(jnp.int32), -1) >> (32 - p)
    rank = jnp.sort((high << p) | position) & below                       # ... then stably by the high bits
    return jnp.take_along_axis(by_low, rank.astype(jnp.int32), -1).astype(jnp.int32)


def permutation(key: jax.Array, n: int) -> jax.Array:
    """A random permutation of range(n), equal to `jax.random.permutation(key, n)`."""
    if n > MAX_ROWS:
        return jax.random.permutation(key, n)
    x = jnp.arange(n)
    for _ in range(rounds(n)):
        key, subkey = jax.random.split(key)
        x = x[stable_order(jax.random.bits(subkey, (n,), jnp.uint32))]
    return x
