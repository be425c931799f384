"""JAX's minibatch permutation against gamma_coop.shuffle's, in one process, calls interleaved.

    LD_PRELOAD=libtcmalloc_minimal.so.4 python tools/permutation_ab.py [SEEDS]

First times the permutation alone: 4,096 and 8,192 rows (a quick Cooperator's and a self-play trainer's
minibatch rows per seed), once and for 5 seeds vmapped, best of 50 calls. Then builds the quick self-play trainer twice on cramped_room: once with `jax.random.permutation` put back into
`gamma_coop.rl.ppo`, once as it is. With SEEDS, each trainer trains SEEDS seeds vmapped in one program, as a stage
does. Checks that one train call (10 PPO updates) gives the same parameters both ways. Then it times 8 calls of
each, alternating, and prints the per-pair ratios. Interleaving is what makes the ratio mean something on a VM
whose speed drifts between minutes (docs/profile.md).
"""

import dataclasses
import sys
import time

import jax
import numpy as np

import gamma_coop.rl.ppo as ppo
from gamma_coop.overcooked import Overcooked
from gamma_coop.presets import selfplay_config


def best_ms(fn, arg, repeats: int = 50) -> float:
    jax.block_until_ready(fn(arg))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(arg))
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def time_permutations() -> None:
    key, keys = jax.random.PRNGKey(3), jax.random.split(jax.random.PRNGKey(9), 5)
    for n in (4096, 8192):
        for name, fn, arg in (("one", lambda f: jax.jit(lambda k: f(k, n)), key),
                              ("5 vmapped", lambda f: jax.jit(jax.vmap(lambda k: f(k, n))), keys)):
            print(f"permutation of {n} rows, {name}: jax {best_ms(fn(jax.random.permutation), arg):.3f} ms, "
                  f"ours {best_ms(fn(ppo.permutation), arg):.3f} ms")


def main(seeds: int | None, calls: int = 8) -> None:
    time_permutations()
    cfg = dataclasses.replace(selfplay_config("quick"), total_steps=3_000_000)
    ours = ppo.permutation
    arms = {}
    for name, permutation in (("jax", jax.random.permutation), ("ours", ours)):
        ppo.permutation = permutation  # read when the trainer's program is traced, below
        trainer = ppo.make_trainer(cfg, Overcooked("cramped_room"))
        if seeds:
            init, train = jax.jit(jax.vmap(trainer.init)), jax.jit(jax.vmap(trainer.train))
            runner = init(jax.random.split(jax.random.PRNGKey(0), seeds))
        else:
            init, train = jax.jit(trainer.init), jax.jit(trainer.train)
            runner = init(jax.random.PRNGKey(0))
        after, _ = jax.block_until_ready(train(runner))
        arms[name] = (train, runner, after)
    ppo.permutation = ours
    same = all(bool((a == b).all()) for a, b in zip(jax.tree.leaves(arms["jax"][2].params),
                                                      jax.tree.leaves(arms["ours"][2].params)))
    print("the same parameters after one call:", same)
    seconds = {name: [] for name in arms}
    for _ in range(calls):
        for name, (train, runner, _) in arms.items():
            start = time.perf_counter()
            jax.block_until_ready(train(runner))
            seconds[name].append(time.perf_counter() - start)
    for name, s in seconds.items():
        print(f"{name:5s} call s", " ".join(f"{x:.3f}" for x in s), f" median {np.median(s):.3f}")
    print("jax / ours, per pair:", " ".join(f"{a / b:.2f}" for a, b in zip(seconds["jax"], seconds["ours"])))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else None)
