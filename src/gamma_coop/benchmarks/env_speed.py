"""`gamma bench env`: environment steps per second, ours beside JaxMARL's Overcooked and overcooked_ai's.

Every JAX implementation runs the same program: `steps` joint steps of `batch` environments in one jitted
`lax.scan`, random joint actions drawn inside the scan, automatic reset at the horizon. In "obs" mode both
agents' 26-channel lossless observations (uint8 in both) are computed after every step and carried to the
next step, as a policy would read them, so the compiler must build them every step; in "dynamics" mode
only the state and a reward sum are carried and unused observations are dead code. Compilation is timed on its own; the throughput is the best of `repeats` timed runs of the
compiled program. overcooked_ai runs its Python `OvercookedEnv.step` plus `lossless_state_encoding` for
both players, one environment at a time.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

JAXMARL_LAYOUT = {"cramped_room": "cramped_room", "counter_circuit_o_1order": "counter_circuit",
                  "asymmetric_advantages": "asymm_advantages", "coordination_ring": "coord_ring",
                  "forced_coordination": "forced_coord"}


@dataclasses.dataclass
class Record:
    impl: str
    layout: str
    batch: int
    steps_per_s: float
    compile_s: float | None
    mode: str = "obs"


def _gamma_program(layout: str, batch: int, steps: int, with_obs: bool, horizon: int):
    from gamma_coop.overcooked import Overcooked
    env = Overcooked(layout, horizon=horizon)
    step = jax.vmap(env.step_autoreset)
    observe = jax.vmap(env.lossless_obs)

    def run(key):
        state = jax.vmap(env.reset)(jax.random.split(key, batch))
        obs = observe(state) if with_obs else None

        def body(carry, _):
            key, state, obs, total = carry
            key, k_act, k_step = jax.random.split(key, 3)
            actions = jax.random.randint(k_act, (batch, 2), 0, 6)
            state, reward, _ = step(jax.random.split(k_step, batch), state, actions)
            obs = observe(state) if with_obs else None
            return (key, state, obs, total + reward.sum()), None

        return _summary(jax.lax.scan(body, (key, state, obs, jnp.float32(0)), None, length=steps)[0])
    return run


def _summary(carry):
    """A scalar depending on the final observations and rewards, so nothing carried is dead code."""
    _, _, obs, total = carry
    return total + sum(o.sum(dtype=jnp.int32) for o in jax.tree.leaves(obs))


def _jaxmarl_program(layout: str, batch: int, steps: int, with_obs: bool, horizon: int):
    import warnings

    from jaxmarl.environments.overcooked import Overcooked as JaxMARLOvercooked
    from jaxmarl.environments.overcooked import overcooked_layouts
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # "OvercookedV2 is now released"
        env = JaxMARLOvercooked(layout=overcooked_layouts[JAXMARL_LAYOUT[layout]], max_steps=horizon)
    step = jax.vmap(env.step)

    def run(key):
        obs, state = jax.vmap(env.reset)(jax.random.split(key, batch))
        obs = obs if with_obs else None

        def body(carry, _):
            key, state, obs, total = carry
            key, k_act, k_step = jax.random.split(key, 3)
            a = jax.random.randint(k_act, (batch, 2), 0, 6)
            new_obs, state, reward, _, _ = step(jax.random.split(k_step, batch), state,
                                                {"agent_0": a[:, 0], "agent_1": a[:, 1]})
            return (key, state, new_obs if with_obs else None, total + reward["agent_0"].sum()), None

        return _summary(jax.lax.scan(body, (key, state, obs, jnp.float32(0)), None, length=steps)[0])
    return run


def time_jax_program(run, batch: int, steps: int, repeats: int) -> tuple[float, float]:
    key = jax.random.PRNGKey(0)
    start = time.perf_counter()
    compiled = jax.jit(run).lower(key).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(key))  # warm-up run, not timed
    best = float("inf")
    for r in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(jax.random.PRNGKey(r + 1)))
        best = min(best, time.perf_counter() - start)
    return batch * steps / best, compile_s


def time_overcooked_ai(layout: str, steps: int, horizon: int) -> float:
    if not hasattr(np, "Inf"):  # overcooked_ai 1.1.0 still uses the alias numpy 2 removed
        np.Inf = np.inf
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from overcooked_ai_py.mdp.actions import Action
        from overcooked_ai_py.mdp.overcooked_env import OvercookedEnv
        from overcooked_ai_py.mdp.overcooked_mdp import OvercookedGridworld
    mdp = OvercookedGridworld.from_layout_name(layout)
    env = OvercookedEnv.from_mdp(mdp, horizon=horizon, info_level=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 6, size=(steps, 2))
    start = time.perf_counter()
    for a, b in actions:
        state, _, done, _ = env.step((Action.INDEX_TO_ACTION[a], Action.INDEX_TO_ACTION[b]))
        mdp.lossless_state_encoding(state, horizon=horizon)
        if done:
            env.reset()
    return steps / (time.perf_counter() - start)


def jaxmarl_available() -> bool:
    import contextlib
    import io
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # jaxmarl prints about its optional submodules
            import jaxmarl.environments.overcooked  # noqa: F401
        return True
    except Exception:  # any import failure means the optional extra is not usable
        return False


def overcooked_ai_available() -> bool:
    import importlib.util
    return importlib.util.find_spec("overcooked_ai_py") is not None


def run_benchmark(layouts, batches, steps: int = 400, repeats: int = 3, horizon: int = 400,
                  modes=("obs", "dynamics"), oai_steps: int = 2000, on_record=None) -> list[Record]:
    records: list[Record] = []

    def add(record):
        records.append(record)
        if on_record:
            on_record(record)

    with_jaxmarl = jaxmarl_available()
    for layout in layouts:
        for mode in modes:
            for batch in batches:
                sps, comp = time_jax_program(_gamma_program(layout, batch, steps, mode == "obs", horizon),
                                             batch, steps, repeats)
                add(Record("gamma", layout, batch, sps, comp, mode))
                if with_jaxmarl:
                    sps, comp = time_jax_program(_jaxmarl_program(layout, batch, steps, mode == "obs", horizon),
                                                 batch, steps, repeats)
                    add(Record("jaxmarl", layout, batch, sps, comp, mode))
        if overcooked_ai_available():
            add(Record("overcooked_ai", layout, 1, time_overcooked_ai(layout, oai_steps, horizon), None, "obs"))
    return records
