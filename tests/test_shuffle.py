"""gamma_coop.shuffle: the same permutations as jax.random.permutation, and the same stable order as a key-value
sort, ties included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gamma_coop.shuffle import MAX_ROWS, permutation, rounds, stable_order


@pytest.mark.parametrize("n", [0, 1, 2, 3, 100, 1625, 1626, 4096, 8192, 10_000, MAX_ROWS, MAX_ROWS + 1])
def test_the_permutation_is_jaxs(n):
    ours = jax.jit(jax.vmap(lambda k: permutation(k, n)))
    keys = jax.random.split(jax.random.PRNGKey(n), 4)
    expected = jax.vmap(lambda k: jax.random.permutation(k, n))(keys)
    got = ours(keys)
    assert got.dtype == expected.dtype
    np.testing.assert_array_equal(got, expected)


def test_rounds_follow_jaxs_heuristic():
    assert [rounds(n) for n in (0, 1, 2, 1625, 1626, 4096, MAX_ROWS)] == [0, 0, 1, 1, 2, 2, 2]


@pytest.mark.parametrize("n", [2, 5, 300, 4096, MAX_ROWS])
@pytest.mark.parametrize("distinct", [1, 2, 17, 1 << 20, 1 << 32])
def test_ties_keep_their_order_as_a_stable_key_value_sort_does(n, distinct):
    rng = np.random.default_rng([n, distinct % 1000])
    low = rng.integers(0, distinct, n, dtype=np.uint64).astype(np.uint32)
    for keys in (low, low | np.uint32(0xFFFF0000), np.uint32(0xFFFFFFFF) - low):  # ties in either half of the bits
        keys = jnp.asarray(keys)
        np.testing.assert_array_equal(stable_order(keys), jax.lax.sort_key_val(keys, jnp.arange(n))[1])
