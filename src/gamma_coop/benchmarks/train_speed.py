"""`gamma bench train`: wall time and env steps for self-play to reach a mean sparse return, ours beside
JaxMARL 0.2.0's IPPO, in the same process.

The anchor re-creates `baselines/IPPO/ippo_ff_overcooked.py` (JaxMARL's repository; the script is not part of
the PyPI package) on the `jaxmarl` package's Overcooked: one shared actor-critic with separate 64-64 tanh MLPs on
the flattened 26-channel observation, 16 envs x 128 steps, 4 epochs x 4 minibatches, lr 2.5e-4 annealed,
clip 0.2, entropy 0.01, value coefficient 0.5, gradient norm 0.5, GAE 0.95, gamma 0.99, advantages normalised
per minibatch, shaped reward annealed over 2.5M steps, 5M steps in all. Both sides are timed the same way:
the run is a Python loop over jitted calls of `updates_per_call` updates; after each call the mean sparse
return of the episodes finished in it is read; the clock starts before the first call (so compilation is
included; it is also reported alone) and stops at the first call whose mean return reaches the target.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.benchmarks.env_speed import JAXMARL_LAYOUT


@dataclasses.dataclass
class TrainRecord:
    impl: str
    layout: str
    wall_s_to_200: float | None   # None: the target was not reached within the step budget
    steps_to_200: int | None
    compile_s: float
    steps_per_s: float
    final_return: float
    target: float


def _time_to_target(init, train, key, steps_per_call: int, max_calls: int, target: float, read_return):
    t0 = time.perf_counter()
    compiled = train.lower(init(key)).compile()
    compile_s = time.perf_counter() - t0
    state = init(key)
    reached_s = reached_steps = None
    ret = float("nan")
    for call in range(max_calls):
        state, metrics = compiled(state)
        ret = read_return(metrics)
        if ret >= target:
            reached_s, reached_steps = time.perf_counter() - t0, (call + 1) * steps_per_call
            break
    elapsed = time.perf_counter() - t0 - compile_s
    return reached_s, reached_steps, compile_s, (call + 1) * steps_per_call / elapsed, ret


def gamma_selfplay(layout: str, target: float, max_steps: int, preset: str = "quick", seed: int = 0) -> TrainRecord:
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.presets import selfplay_config
    from gamma_coop.rl.loop import summarise_call
    from gamma_coop.rl.ppo import make_trainer
    cfg = dataclasses.replace(selfplay_config(preset), total_steps=max_steps)
    trainer = make_trainer(cfg, Overcooked(layout))
    train = jax.jit(lambda r: trainer.train(r))
    steps_per_call = cfg.steps_per_update * cfg.updates_per_call
    read = lambda m: summarise_call(jax.tree.map(lambda x: x[None], m), ["selfplay"])[0]["return"]
    out = _time_to_target(jax.jit(trainer.init), train, jax.random.PRNGKey(seed), steps_per_call,
                          cfg.num_calls, target, read)
    return TrainRecord(f"gamma-{preset}" if preset != "quick" else "gamma", layout, *out, target)


JAXMARL_IPPO = dict(lr=2.5e-4, num_envs=16, num_steps=128, epochs=4, minibatches=4, gamma=0.99, gae_lambda=0.95,
                    clip_eps=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5, shaping_horizon=2.5e6,
                    total_steps=5e6)


def jaxmarl_ippo(layout: str, target: float, max_steps: int, seed: int = 0, updates_per_call: int = 10) -> TrainRecord:
    import flax.linen as nn
    import optax
    from jaxmarl.environments.overcooked import Overcooked as JaxMARLOvercooked
    from jaxmarl.environments.overcooked import overcooked_layouts
    c = JAXMARL_IPPO
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = JaxMARLOvercooked(layout=overcooked_layouts[JAXMARL_LAYOUT[layout]])
    agents = env.agents
    E, T, A = c["num_envs"], c["num_steps"], 2 * c["num_envs"]
    num_updates = int(c["total_steps"]) // T // E
    ortho = nn.initializers.orthogonal

    class ActorCritic(nn.Module):
        @nn.compact
        def __call__(self, x):
            def mlp(x, out, scale):
                for _ in range(2):
                    x = nn.tanh(nn.Dense(64, kernel_init=ortho(np.sqrt(2)))(x))
                return nn.Dense(out, kernel_init=ortho(scale))(x)
            return mlp(x, 6, 0.01), mlp(x, 1, 1.0)[..., 0]

    net = ActorCritic()
    lr = lambda count: c["lr"] * (1.0 - (count // (c["minibatches"] * c["epochs"])) / num_updates)
    tx = optax.chain(optax.clip_by_global_norm(c["max_grad_norm"]), optax.adam(lr, eps=1e-5))
    shaping = optax.linear_schedule(1.0, 0.0, int(c["shaping_horizon"]))
    flat = lambda obs: jnp.concatenate([obs[a].reshape(E, -1) for a in agents]).astype(jnp.float32)

    def init(key):
        k_net, k_env, k_run = jax.random.split(key, 3)
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_env, E))
        params = net.init(k_net, flat(obs))
        return (params, tx.init(params), env_state, obs, jnp.zeros(E), jnp.zeros((), jnp.int32), k_run)

    def update(carry, _):
        def step(carry, _):
            params, opt, env_state, obs, ep_ret, update_i, key = carry
            key, k_act, k_env = jax.random.split(key, 3)
            x = flat(obs)
            logits, value = net.apply(params, x)
            action = jax.random.categorical(k_act, logits)
            logp = jax.nn.log_softmax(logits)[jnp.arange(A), action]
            acts = {a: action[i * E:(i + 1) * E] for i, a in enumerate(agents)}
            obs, env_state, reward, done, info = jax.vmap(env.step)(jax.random.split(k_env, E), env_state, acts)
            w = shaping(update_i * T * E)
            r = jnp.concatenate([reward[a] + w * info["shaped_reward"][a] for a in agents])
            d = jnp.concatenate([done[a] for a in agents]).astype(jnp.float32)
            ep_ret = ep_ret + reward["agent_0"]
            finished = done["__all__"]
            out = (x, action, logp, value, r, d, jnp.where(finished, ep_ret, 0.0), finished)
            return (params, opt, env_state, obs, jnp.where(finished, 0.0, ep_ret), update_i, key), out

        carry, (x, action, logp, value, r, d, ret, finished) = jax.lax.scan(step, carry, None, T)
        params, opt, env_state, obs, ep_ret, update_i, key = carry
        _, last_value = net.apply(params, flat(obs))

        def gae_step(carry, inp):
            adv, next_v = carry
            v, rew, dn = inp
            delta = rew + c["gamma"] * next_v * (1 - dn) - v
            adv = delta + c["gamma"] * c["gae_lambda"] * (1 - dn) * adv
            return (adv, v), adv
        _, adv = jax.lax.scan(gae_step, (jnp.zeros(A), last_value), (value, r, d), reverse=True)
        target = adv + value
        batch = jax.tree.map(lambda y: y.reshape(T * A, *y.shape[2:]), (x, action, logp, value, adv, target))

        def loss(params, mb):
            x, action, logp, v_old, adv, target = mb
            logits, v = net.apply(params, x)
            lp_all = jax.nn.log_softmax(logits)
            lp = jnp.take_along_axis(lp_all, action[:, None], -1)[:, 0]
            v_clip = v_old + jnp.clip(v - v_old, -c["clip_eps"], c["clip_eps"])
            v_loss = 0.5 * jnp.maximum(jnp.square(v - target), jnp.square(v_clip - target)).mean()
            ratio = jnp.exp(lp - logp)
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - c["clip_eps"], 1 + c["clip_eps"]) * adv).mean()
            ent = -(jnp.exp(lp_all) * lp_all).sum(-1).mean()
            return pg + c["vf_coef"] * v_loss - c["ent_coef"] * ent

        def epoch(carry, k):
            params, opt = carry
            order = jax.random.permutation(k, T * A).reshape(c["minibatches"], -1)

            def minibatch(carry, idx):
                params, opt = carry
                grads = jax.grad(loss)(params, jax.tree.map(lambda y: y[idx], batch))
                updates, opt = tx.update(grads, opt, params)
                return (optax.apply_updates(params, updates), opt), None
            return jax.lax.scan(minibatch, (params, opt), order)[0], None

        key, k_epochs = jax.random.split(key)
        (params, opt), _ = jax.lax.scan(epoch, (params, opt), jax.random.split(k_epochs, c["epochs"]))
        metrics = (jnp.sum(ret), jnp.sum(finished))
        return (params, opt, env_state, obs, ep_ret, update_i + 1, key), metrics

    train = jax.jit(lambda s: jax.lax.scan(update, s, None, updates_per_call))
    steps_per_call = E * T * updates_per_call
    read = lambda m: float(np.sum(m[0]) / max(np.sum(m[1]), 1))
    max_calls = min(num_updates, max_steps // (E * T)) // updates_per_call
    out = _time_to_target(jax.jit(init), train, jax.random.PRNGKey(seed), steps_per_call, max_calls, target, read)
    return TrainRecord("jaxmarl", layout, *out, target)


def paper_network_steps_per_s(layout: str, calls: int = 1, num_envs: int = 8) -> float:
    """Training env steps/s (rollout + SGD, the paper's 15 epochs) of self-play with the paper's CNN + GRU
    policy, on `num_envs` envs x 400 steps (the paper's 200 envs take minutes per update on a CPU)."""
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.presets import paper_cooperator_config
    from gamma_coop.rl.ppo import make_trainer
    cfg = dataclasses.replace(paper_cooperator_config(), num_envs=num_envs, updates_per_call=1)
    trainer = make_trainer(cfg, Overcooked(layout))
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    train = jax.jit(lambda r: trainer.train(r)).lower(runner).compile()
    t0 = time.perf_counter()
    for _ in range(calls):
        runner, _ = train(runner)
    jax.block_until_ready(runner)
    return calls * cfg.steps_per_update / (time.perf_counter() - t0)
