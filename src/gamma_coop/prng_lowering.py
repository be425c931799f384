"""Threefry, JAX's random number generator, compiled as straight-line code on the CPU too.

JAX lowers its threefry2x32 hash on the CPU as a rolled loop (5 iterations of 4 rounds) and on every other
platform unrolled (20 rounds in a row). The two compute the same 32-bit integers; XLA:CPU compiles the loop far
more slowly: each `jax.random` call in a program is a loop of its own, and the 10 in self-play's training
program and the 12 in its init took about 2 of their 8 compile seconds here (docs/profile.md). `use_unrolled()`
gives the CPU the other platforms' lowering. Random draws, and so every result, stay the same to the bit
(tests/test_prng_lowering.py); only compile time changes. The env and the nets packages call it when imported:
every layer that builds JAX programs imports one of them.
"""

from __future__ import annotations

import functools


@functools.cache
def use_unrolled() -> bool:
    """Register the unrolled threefry lowering for the CPU, once per process; False (and JAX's own lowering kept)
    where this JAX does not have it where it used to be."""
    try:
        from jax._src.random import threefry2x32 as threefry
        from jax.extend.random import threefry2x32_p
        from jax.interpreters import mlir
        unrolled = threefry._threefry2x32_lowering_rule  # what JAX registers for every platform but the CPU
    except (ImportError, AttributeError):
        return False
    mlir.register_lowering(threefry2x32_p, unrolled, platform="cpu")
    return True
