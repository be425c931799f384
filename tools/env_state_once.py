"""Would computing the env's new state once make `gamma bench env`'s obs mode fast without slowing our rollout?

    LD_PRELOAD=libtcmalloc_minimal.so.4 JAX_ENABLE_COMPILATION_CACHE=false python tools/env_state_once.py

The bench's obs mode steps, then observes the new state, and XLA recomputes the step inside each observation
channel's fusion (docs/profile.md, "The env bench's loop order"). On the CPU, XLA drops
`lax.optimization_barrier` before fusion, but it does not duplicate a reduction into its consumers. The "once" arm
routes every leaf of `step_autoreset`'s new state through an exact reduction (x + 0 over a stacked pair), so the
step is computed once and its consumers read the state from memory. This tool times, for the plain code and the
"once" arm, alternated in one process (batch 4096, 400 steps, the best of 3 runs, each arm three times):
- "after": the bench's obs-mode program (step, then observe), gamma_coop.benchmarks.env_speed;
- "before": our PPO rollout's order (observe the carried state, then step), tools/env_loop_order.py;
- "dynamics": the bench's dynamics-only program;
and JaxMARL's obs-mode program once per round, as the bench's anchor. A measurement, not a change: the "once"
arm is patched in here and is not in the env (docs/profile.md gives the outcome).
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

from gamma_coop.benchmarks.env_speed import _gamma_program, _jaxmarl_program, time_jax_program
from gamma_coop.overcooked import env as env_module

sys.path.insert(0, str(Path(__file__).parent))
import env_loop_order  # noqa: E402  (a sibling tool)

BATCH, STEPS, HORIZON, ROUNDS = 4096, 400, 400, 3
LAYOUTS = ("cramped_room", "counter_circuit_o_1order")


def computed_once(state):
    def leaf(x):
        pair = jnp.stack([x, jnp.zeros_like(x)])
        return pair.any(0) if x.dtype == jnp.bool_ else pair.sum(0, dtype=x.dtype)
    return jax.tree.map(leaf, state)


PLAIN_STEP = env_module.Overcooked.step_autoreset


def once_step(self, key, state, actions):
    next_state, reward, info = PLAIN_STEP(self, key, state, actions)
    return computed_once(next_state), reward, info


def main() -> None:
    programs = {"after": lambda layout: _gamma_program(layout, BATCH, STEPS, True, HORIZON),
                "before": env_loop_order.gamma_before,
                "dynamics": lambda layout: _gamma_program(layout, BATCH, STEPS, False, HORIZON)}
    for round_ in range(ROUNDS):
        for layout in LAYOUTS:
            for arm, step in (("plain", PLAIN_STEP), ("once", once_step)):
                env_module.Overcooked.step_autoreset = step
                for order, program in programs.items():
                    steps_per_s, _ = time_jax_program(program(layout), BATCH, STEPS, 3)
                    print(f"{round_} {layout:25s} {arm:5s} {order:8s} {steps_per_s:12,.0f} steps/s", flush=True)
            env_module.Overcooked.step_autoreset = PLAIN_STEP
            steps_per_s, _ = time_jax_program(_jaxmarl_program(layout, BATCH, STEPS, True, HORIZON), BATCH, STEPS, 3)
            print(f"{round_} {layout:25s} JaxMARL after    {steps_per_s:12,.0f} steps/s", flush=True)


if __name__ == "__main__":
    main()
