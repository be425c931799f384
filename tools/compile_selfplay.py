"""Compile time of the quick self-play trainer's two programs, cold, and the cost of a few train calls.

    JAX_ENABLE_COMPILATION_CACHE=false LD_PRELOAD=libtcmalloc_minimal.so.4 python tools/compile_selfplay.py [--rolled]

--rolled gives threefry back JAX's own CPU lowering (a loop) in place of `gamma_coop.prng_lowering`'s. Prints the seconds to lower and to compile `trainer.init` and `trainer.train` (10 PPO updates a call) on
cramped_room, the time of 4 train calls, and a checksum of the parameters after them: two versions of the code
that compute the same thing print the same checksum (docs/profile.md, "Random draws and the persistent cache").
"""

import dataclasses
import sys
import time

import jax
import jax.numpy as jnp

from gamma_coop.overcooked import Overcooked
from gamma_coop.presets import selfplay_config
from gamma_coop.rl.ppo import make_trainer


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def use_jaxs_rolled_lowering() -> None:
    from jax._src.random import threefry2x32 as threefry
    from jax.extend.random import threefry2x32_p
    from jax.interpreters import mlir
    mlir.register_lowering(threefry2x32_p, threefry._threefry2x32_cpu_lowering_rule, platform="cpu")


def main(calls: int = 4) -> None:
    cfg = dataclasses.replace(selfplay_config("quick"), total_steps=3_000_000)
    trainer = make_trainer(cfg, Overcooked("cramped_room"))
    key = jax.random.PRNGKey(0)
    lowered, lower_s = timed(jax.jit(trainer.init).lower, key)
    init, compile_s = timed(lowered.compile)
    runner = init(key)
    print(f"init   lower {lower_s:.2f} s  compile {compile_s:.2f} s")
    lowered, lower_s = timed(jax.jit(lambda r: trainer.train(r)).lower, runner)
    train, compile_s = timed(lowered.compile)
    print(f"train  lower {lower_s:.2f} s  compile {compile_s:.2f} s")
    seconds = []
    for _ in range(calls):
        (runner, _), s = timed(lambda r: jax.block_until_ready(train(r)), runner)
        seconds.append(s)
    print("train calls", " ".join(f"{s:.3f}" for s in seconds), "s")
    print("checksum", float(sum(jnp.sum(jnp.abs(x)) for x in jax.tree.leaves(runner.params))))


if __name__ == "__main__":
    if "--rolled" in sys.argv[1:]:
        use_jaxs_rolled_lowering()
    main()
