"""JAX's threefry hash compiled unrolled on the CPU (`gamma_coop.prng_lowering`): the same bits as JAX's own
rolled loop, and no loop left in the programs."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry2x32_p

from gamma_coop import prng_lowering

# a JAX that moved its lowering keeps its own (the same bits, slower to compile): nothing of ours to check then
unrolled = pytest.mark.skipif(not prng_lowering.use_unrolled(), reason="this JAX has no unrolled threefry lowering")


def test_the_hash_gives_random123s_known_answer():
    # Random123's known-answer vector for threefry2x32 with 20 rounds (also in JAX's own tests)
    out = jax.jit(lambda k1, k2, x1, x2: threefry2x32_p.bind(k1, k2, x1, x2))(
        *(jnp.array([v], jnp.uint32) for v in (0x13198A2E, 0x03707344, 0x243F6A88, 0x85A308D3)))
    assert [int(o[0]) for o in out] == [0xC4923A9C, 0x483DF7A0]


@unrolled
def test_the_unrolled_hash_is_jaxs_rolled_loop_bit_for_bit():
    from jax._src.random import threefry2x32 as threefry
    rng = np.random.default_rng(0)
    k1, k2, x1, x2 = (jnp.asarray(rng.integers(0, 2**32, 1000, dtype=np.uint64).astype(np.uint32)) for _ in range(4))
    ours = jax.jit(lambda *a: threefry2x32_p.bind(*a))(k1, k2, x1, x2)
    rolled = jax.jit(lambda *a: threefry._threefry2x32_lowering(*a, use_rolled_loops=True))(k1, k2, x1, x2)
    for a, b in zip(ours, rolled):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@unrolled
@pytest.mark.parametrize("package", ["gamma_coop.overcooked", "gamma_coop.nets"])
def test_importing_either_lowest_layer_that_builds_programs_unrolls_the_draws(package):
    # a fresh process that imports only that package (the nets do not import the env)
    script = (f"import jax, {package}; k = jax.random.PRNGKey(3); "
              "print(jax.jit(lambda k: (jax.random.normal(k, (7, 5)), jax.random.split(k, 4)))"
              ".lower(k).compile().as_text().count(' while('))")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0"
