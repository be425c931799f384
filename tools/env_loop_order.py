"""`gamma bench env`'s obs-mode program in two loop orders, ours and JaxMARL's, alternated in one process.

    LD_PRELOAD=libtcmalloc_minimal.so.4 JAX_ENABLE_COMPILATION_CACHE=false python tools/env_loop_order.py [LAYOUT]

"after": the bench's own program (gamma_coop.benchmarks.env_speed). Each iteration steps and then builds the
observation of the state it just made; JaxMARL's `step` returns that observation. "before": each iteration
builds the observation of the state it was handed, then steps, as our PPO rollout does (rl/ppo.py, `env_step`).
Both orders build one observation per step and carry it to the next iteration. In "before", JaxMARL's `get_obs`
is called on the carried state, and the observation its `step` returns is unused. Batch 4096, 400 steps, the best
of 3 runs, each arm twice. This is a diagnosis, not the bench: the bench's obs mode stays the measure its target
was set on (docs/profile.md).
"""

import sys
import warnings

import jax
import jax.numpy as jnp

from gamma_coop.benchmarks.env_speed import (JAXMARL_LAYOUT, _gamma_program, _jaxmarl_program, _summary,
                                             time_jax_program)

BATCH, STEPS, HORIZON = 4096, 400, 400


def observe_then_step(reset, observe, step):
    """The "before" program: reset(keys) -> state; observe(state) -> obs; step(keys, state, actions) -> state, reward."""
    def run(key):
        state = reset(jax.random.split(key, BATCH))
        obs = observe(state)

        def body(carry, _):
            key, state, _, total = carry
            obs = observe(state)
            key, k_act, k_step = jax.random.split(key, 3)
            actions = jax.random.randint(k_act, (BATCH, 2), 0, 6)
            state, reward = step(jax.random.split(k_step, BATCH), state, actions)
            return (key, state, obs, total + reward.sum()), None

        return _summary(jax.lax.scan(body, (key, state, obs, jnp.float32(0)), None, length=STEPS)[0])
    return run


def gamma_before(layout):
    from gamma_coop.overcooked import Overcooked
    env = Overcooked(layout, horizon=HORIZON)
    step = jax.vmap(env.step_autoreset)
    return observe_then_step(jax.vmap(env.reset), jax.vmap(env.lossless_obs),
                             lambda keys, state, actions: step(keys, state, actions)[:2])


def jaxmarl_before(layout):
    from jaxmarl.environments.overcooked import Overcooked, overcooked_layouts
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = Overcooked(layout=overcooked_layouts[JAXMARL_LAYOUT[layout]], max_steps=HORIZON)
    step = jax.vmap(env.step)

    def step_team(keys, state, actions):
        _, state, reward, _, _ = step(keys, state, {"agent_0": actions[:, 0], "agent_1": actions[:, 1]})
        return state, reward["agent_0"]
    return observe_then_step(lambda keys: jax.vmap(env.reset)(keys)[1], jax.vmap(env.get_obs), step_team)


def main(layout: str) -> None:
    arms = {"ours, after": lambda: _gamma_program(layout, BATCH, STEPS, True, HORIZON),
            "JaxMARL, after": lambda: _jaxmarl_program(layout, BATCH, STEPS, True, HORIZON),
            "ours, before": lambda: gamma_before(layout),
            "JaxMARL, before": lambda: jaxmarl_before(layout)}
    for repeat in range(2):
        for name, program in arms.items():
            steps_per_s, compile_s = time_jax_program(program(), BATCH, STEPS, 3)
            print(f"{repeat} {name:16s} {steps_per_s:12,.0f} steps/s  (compile {compile_s:.1f} s)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "cramped_room")
