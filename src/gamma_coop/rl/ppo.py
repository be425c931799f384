"""PPO for two-player Overcooked: the one implementation every trainer uses (self-play, FCP, MEP, CoMeDi,
and the Cooperator).

Each env has two *slots*. Slot A is always the learner, sitting in a seat drawn per episode; slot B is the other
seat, played by the learner too (self-play) or by a partner drawn per episode from a `Partner` source.
With a partner, `Runner.self_play_prob` makes an episode self-play instead (Carroll et al.'s PPO-BC warm-up,
annealed by the caller between calls).
What an env does is its `EnvKind`; a `Scenario` splits the batch of envs between kinds, e.g. CoMeDi's
self-play / cross-play / mixed-play thirds, each with its own reward sign, loss weight and critic head.

`make_trainer` returns pure functions over an explicit `Runner` pytree:

    init(key, partner_params)                   -> Runner
    train(runner, partner_params, bonus_params) -> (Runner, metrics)    # `updates_per_call` PPO updates

`train` is one jitted function (rollout, GAE and all SGD epochs inside `lax.scan`); independent runs
(seeds, population members) are `jax.vmap`ped over the Runner. Inside it, read top to bottom: `new_episodes`
(the per-episode draw of seat, partner and self-play), `slot_actions` (who plays each slot), `env_step` (one
step of every env, a `Transition`), then GAE, `loss_fn` and `update` (the rollout, then all epochs of SGD).
Besides the losses each update logs approx KL, the clip fraction and the critic's explained variance
(`rl.losses`; the configuration is `rl.config.PPOConfig`). Feed-forward and recurrent nets share the code path:
samples are sequences of `chunk_len` steps (1 for feed-forward) whose GRU state is the one the rollout had at
the chunk start (truncated BPTT), reset at episode starts.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional

import flax.struct as struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from gamma_coop.nets.policy import PolicyNet, with_context
from gamma_coop.overcooked import Overcooked, observe
from gamma_coop.partners import Partner, drive
from gamma_coop.rl.config import PPOConfig
from gamma_coop.rl.losses import (explained_variance, gae, normalise_per_kind, ppo_loss, update_value_stats,
                                  value_moments)
from gamma_coop.shuffle import permutation


@dataclasses.dataclass(frozen=True)
class EnvKind:
    """What one env does. `partner` plays slot B (else the learner plays it too, and both slots train);
    `mixed` is CoMeDi's mixed play: before a switch time drawn uniformly per episode, each slot is played per
    step by the learner or the partner with probability 1/2; only post-switch transitions train."""
    name: str = "selfplay"
    partner: bool = False
    mixed: bool = False
    reward_sign: float = 1.0
    loss_weight: float = 1.0
    shaped: bool = True
    value_head: int = 0


SELF_PLAY = EnvKind()


@dataclasses.dataclass(frozen=True)
class Scenario:
    kinds: tuple[EnvKind, ...] = (SELF_PLAY,)
    fractions: tuple[float, ...] = (1.0,)

    def env_kinds(self, num_envs: int) -> np.ndarray:
        """Kind index of every env, in contiguous blocks by fraction."""
        counts = np.floor(np.asarray(self.fractions) / sum(self.fractions) * num_envs).astype(int)
        counts[0] += num_envs - counts.sum()
        return np.repeat(np.arange(len(self.kinds)), counts)

    @property
    def needs_partner(self) -> bool:
        return any(k.partner or k.mixed for k in self.kinds)

    @property
    def num_values(self) -> int:
        return 1 + max(k.value_head for k in self.kinds)


@struct.dataclass
class Runner:
    """Everything a run carries between updates; saved whole in checkpoints."""
    params: Any
    opt_state: Any
    env_state: Any          # batched State [E]
    hidden: jax.Array       # [E, 2, H] learner recurrent state per slot
    first: jax.Array        # [E] the current observation starts an episode
    seat: jax.Array         # [E] seat of slot A
    partner_id: jax.Array   # [E]
    partner_state: Any      # [E, S] per partner-played slot
    context: Any            # [E, 2, ...] per slot, what a z-conditioned learner knows of the other slot's player
    switch: jax.Array       # [E] mixed-play switch time
    ep_return: jax.Array    # [E] sparse team return so far
    ep_shaped: jax.Array    # [E] shaped return so far (unweighted)
    partner_probs: jax.Array  # [M] distribution partner identities are drawn from
    self_play: jax.Array    # [E] this episode the learner plays slot B too (partner envs only)
    self_play_prob: jax.Array  # [] chance a partner env's episode is self-play instead
    value_stats: jax.Array  # [3] running mean, mean of squares, debias weight
    key: jax.Array
    update: jax.Array
    env_steps: jax.Array


@struct.dataclass
class Transition:
    """One rollout step of every env, per slot where it has one: [E, 2, ...] (scanned: [T, E, 2, ...])."""
    obs: jax.Array              # the learner's input in each slot (its observation, plus the context if any)
    first: jax.Array            # [E] the observation starts an episode
    hidden: jax.Array           # recurrent state before the step
    action: jax.Array           # the learner's sampled action in each slot (used where `trains`)
    log_prob: jax.Array
    value: jax.Array            # the env kind's critic head
    reward: jax.Array           # what the learner is trained on: sign x (sparse + w x shaped) + bonus
    sparse: jax.Array           # [E] what the game paid the team this step
    shaped: jax.Array           # its shaped reward for each slot's player, unweighted
    done: jax.Array             # [E] the step ended its episode
    trains: jax.Array           # the learner played this slot and learns from it
    episode_return: jax.Array   # [E] sparse return of the episode that ended here (else 0)
    episode_shaped: jax.Array   # [E] its unweighted shaped return
    episode_partner: jax.Array  # [E] its partner identity, -1 for a self-play episode


def shaping_weight(cfg: PPOConfig, env_steps):
    return jnp.clip(1.0 - env_steps / max(cfg.shaping_horizon, 1), 0.0, 1.0)


def make_optimizer(cfg: PPOConfig):
    lr = cfg.lr
    if cfg.anneal_lr:
        lr = optax.linear_schedule(cfg.lr, 0.0, cfg.num_updates * cfg.epochs * cfg.minibatches)
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(lr, eps=1e-5))


@dataclasses.dataclass(frozen=True)
class Trainer:
    cfg: PPOConfig
    env: Overcooked
    scenario: Scenario
    net: PolicyNet
    init: Callable
    train: Callable
    rollout: Callable  # (runner, partner_params, bonus_params) -> (runner, Transition [T, ...]), as train sees it


def make_trainer(cfg: PPOConfig, env: Overcooked, scenario: Scenario = Scenario(),
                 partner: Optional[Partner] = None,
                 reward_bonus: Optional[Callable] = None, context=None, context_params=None) -> Trainer:
    """Build the pure init/train functions of one run.

    One closure of about 250 lines, on purpose (the one function here over 120 lines): its parts --
    `new_episodes`, `slot_actions`, `env_step`, GAE, `loss_fn`, `update` -- are traced into one jitted `train`
    and share the run's static configuration (env, partner, scenario masks, net) by closure, as PureJaxRL's
    `make_train` does; as module functions each would take a dozen static arguments.

    context (a `gamma_coop.partners.zcond.Context`, with its `context_params`) makes a z-conditioned learner:
    each slot's policy also reads context.features of what the other slot's player has done this episode.

    reward_bonus(bonus_params, obs [N, ...], actions [N]) -> [N] is added to every learner transition's reward
    (MEP's population entropy); `bonus_params` is an argument of `train`, so it can change every call.
    """
    if scenario.needs_partner and partner is None:
        raise ValueError("this scenario needs a partner source")
    if partner is not None and partner.hear is not None:
        raise ValueError(f"{partner.name} watches the other player; such partners cannot be trained with")
    if cfg.net.num_values < scenario.num_values:
        cfg = dataclasses.replace(cfg, net=dataclasses.replace(cfg.net, num_values=scenario.num_values))
    net = PolicyNet(cfg.net)
    optimizer = make_optimizer(cfg)
    E, T, H = cfg.num_envs, cfg.num_steps, cfg.net.hidden_size
    kinds = jnp.asarray(scenario.env_kinds(E))
    per_kind = lambda field: jnp.asarray([getattr(k, field) for k in scenario.kinds])[kinds]
    kind_partner, kind_mixed = per_kind("partner"), per_kind("mixed")
    kind_sign, kind_weight = per_kind("reward_sign").astype(jnp.float32), per_kind("loss_weight").astype(jnp.float32)
    kind_shaped, kind_head = per_kind("shaped").astype(jnp.float32), per_kind("value_head")
    any_mixed = any(k.mixed for k in scenario.kinds)
    partner_slots = 2 if any_mixed else 1  # partner acts in slot B, and in slot A too under mixed play
    # the game the learner plays: the caller's layout and dynamics with this config's horizon and random starts
    env = Overcooked(env.layout, env.dynamics, cfg.horizon, random_start_pos=cfg.random_start)

    def by_slot(x, seat):  # [E, 2(seat), ...] -> [E, 2(slot), ...]
        return jnp.where((seat == 0).reshape(-1, 1, *([1] * (x.ndim - 2))), x, x[:, ::-1])

    per_slot = lambda f: jax.vmap(jax.vmap(f))  # over [E, 2]

    def learner_obs(obs_by_seat, seat, context_state):
        obs = by_slot(obs_by_seat, seat)
        return obs if context is None else with_context(obs, per_slot(context.features)(context_state))

    def fresh_context():
        if context is None:
            return jnp.zeros((E, 2))
        one = context.init()
        return jax.tree.map(lambda x: jnp.broadcast_to(x, (E, 2, *x.shape)), one)

    def reset_context(context_state, first):
        """A new episode starts knowing nothing of the partner."""
        if context is None:
            return context_state
        return jax.tree.map(lambda f, c: jnp.where(_expand(first, c), f, c), fresh_context(), context_state)

    # ----------------------------------------------------------------------------------- episodes
    def new_episodes(key, runner, partner_params, mask):
        """The runner with a fresh seat, partner identity, partner state, switch time and self-play draw for the
        envs in `mask` (the others keep theirs)."""
        k_seat, k_id, k_init, k_switch, k_self = jax.random.split(key, 5)
        seat = jnp.where(mask, jax.random.bernoulli(k_seat, 0.5, (E,)).astype(jnp.int32), runner.seat)
        switch = jnp.where(mask, jax.random.randint(k_switch, (E,), 0, cfg.horizon), runner.switch)
        self_play = jnp.where(mask, jax.random.bernoulli(k_self, runner.self_play_prob, (E,)), runner.self_play)
        runner = runner.replace(seat=seat, switch=switch, self_play=self_play)
        if partner is None:
            return runner
        ids = jax.random.categorical(k_id, jnp.log(runner.partner_probs), shape=(E,))
        ids = jnp.where(mask, ids, runner.partner_id)
        keys = jax.random.split(k_init, E * partner_slots).reshape(E, partner_slots, -1)
        fresh = jax.vmap(lambda i, ks: drive.start(partner, partner.select(partner_params, i), ks, shared=True))(
            ids, keys)
        state = jax.tree.map(lambda f, old: jnp.where(_expand(mask, f), f, old), fresh, runner.partner_state)
        return runner.replace(partner_id=ids, partner_state=state)

    def init(key, partner_params=None):
        k_params, k_env, k_ep, k_run = jax.random.split(key, 4)
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, E))
        # Shapes only: tracing the observation here would add its whole graph to init's compile time.
        obs = jax.eval_shape(lambda s: learner_obs(observe(env, cfg.net.obs, s), jnp.zeros(E, jnp.int32),
                                                   fresh_context())[:, 0], env_state)
        params = net.init(k_params, net.initial_hidden(E), jnp.zeros(obs.shape, obs.dtype), jnp.ones(E, bool))
        if partner is not None:
            probs = jnp.full(partner.num_identities, 1.0 / partner.num_identities)
            dummy = drive.start(partner, partner.select(partner_params, 0), jax.random.split(k_ep, partner_slots),
                                shared=True)
            pstate = jax.tree.map(lambda x: jnp.broadcast_to(x, (E, *x.shape)), dummy)
        else:
            probs, pstate = jnp.ones(1), jnp.zeros((E, partner_slots))
        runner = Runner(params=params, opt_state=optimizer.init(params), env_state=env_state,
                        hidden=jnp.zeros((E, 2, H)), first=jnp.ones(E, bool), seat=jnp.zeros(E, jnp.int32),
                        partner_id=jnp.zeros(E, jnp.int32), partner_state=pstate, context=fresh_context(),
                        switch=jnp.zeros(E, jnp.int32), ep_return=jnp.zeros(E), ep_shaped=jnp.zeros(E),
                        partner_probs=probs, self_play=jnp.zeros(E, bool), self_play_prob=jnp.zeros(()),
                        value_stats=jnp.array([0.0, 0.0, 0.0]), key=k_run,
                        update=jnp.zeros((), jnp.int32), env_steps=jnp.zeros((), jnp.int32))
        return new_episodes(k_ep, runner, partner_params, jnp.ones(E, bool))

    # ----------------------------------------------------------------------------------- rollout
    def value_denorm(stats, v):
        if not cfg.value_norm:
            return v
        mean, var = value_moments(stats)
        return v * jnp.sqrt(var) + mean

    def policy_step(params, hidden, obs, first):
        """Learner on both slots: [E, 2, ...] -> hidden, logits [E, 2, A], value [E, 2] (the env kind's head)."""
        h, logits, values = net.apply(params, hidden.reshape(2 * E, H), obs.reshape(2 * E, *obs.shape[2:]),
                                      jnp.repeat(first, 2))
        values = values.reshape(E, 2, -1)
        value = jnp.take_along_axis(values, kind_head[:, None, None], -1)[..., 0]
        return h.reshape(E, 2, H), logits.reshape(E, 2, -1), value

    def slot_actions(runner, partner_params, observations, learner_action, k_partner, k_coin):
        """Who plays each slot this step: (actions [E, 2], trains [E, 2], partner state). Slot A is the learner;
        slot B is the learner in self-play envs and self-play episodes, else the partner; under mixed play each
        slot is the learner or the partner by a coin per step until the switch time, the learner after it (only
        post-switch transitions train)."""
        learner_plays = jnp.stack([jnp.ones(E, bool), ~kind_partner & ~kind_mixed], 1)
        if partner is None:
            return learner_action, learner_plays, runner.partner_state
        states = runner.env_state
        pobs = by_slot(observations[partner.obs], runner.seat)[:, 2 - partner_slots:]
        keys = jax.random.split(k_partner, E * partner_slots).reshape(E, partner_slots, -1)
        env_act = lambda i, s, o, k: drive.act(partner, partner.select(partner_params, i), s, o, k, shared=True)
        paction, partner_state = jax.vmap(env_act)(runner.partner_id, runner.partner_state, pobs, keys)
        paction = jnp.concatenate([learner_action[:, :2 - partner_slots], paction], 1)
        coin = jax.random.bernoulli(k_coin, 0.5, (E, 2))
        after_switch = states.timestep >= runner.switch
        mixed_learner = coin | after_switch[:, None]
        learner_plays = jnp.where(kind_mixed[:, None], mixed_learner, learner_plays)
        learner_plays = learner_plays.at[:, 1].set(learner_plays[:, 1] | (runner.self_play & ~kind_mixed))
        trains = jnp.where(kind_mixed[:, None], after_switch[:, None], learner_plays)
        return jnp.where(learner_plays, learner_action, paction), trains, partner_state

    def env_step(carry, _):
        runner, partner_params, bonus_params = carry
        key, k_act, k_partner, k_coin, k_env, k_ep = jax.random.split(runner.key, 6)
        states = runner.env_state
        observations = drive.Observations(env, states)
        context_state = reset_context(runner.context, runner.first)
        obs = learner_obs(observations[cfg.net.obs], runner.seat, context_state)
        hidden, logits, value = policy_step(runner.params, runner.hidden, obs, runner.first)
        learner_action = jax.random.categorical(k_act, logits)
        log_probs = jax.nn.log_softmax(logits)
        action, trains, partner_state = slot_actions(runner, partner_params, observations, learner_action,
                                                     k_partner, k_coin)

        joint = by_slot(action, runner.seat)  # slot order -> seat order (the swap is its own inverse)
        if context is not None:  # each slot watches the other's observation and action
            other_obs = by_slot(observations[context.obs], runner.seat)[:, ::-1]
            update = lambda state, o, a: context.update(context_params, state, o, a)
            context_state = per_slot(update)(context_state, other_obs, action[:, ::-1])
        next_states, _, info = jax.vmap(env.step_autoreset)(jax.random.split(k_env, E), states, joint)
        done = info["done"]
        team_sparse = info["sparse_reward"].sum(-1)
        shaped = by_slot(info["shaped_reward"], runner.seat)
        weight = shaping_weight(cfg, runner.env_steps) * kind_shaped
        reward = kind_sign[:, None] * (team_sparse[:, None] + weight[:, None] * shaped)
        if reward_bonus is not None:
            bonus = reward_bonus(bonus_params, obs.reshape(2 * E, *obs.shape[2:]), action.reshape(-1))
            reward = reward + bonus.reshape(E, 2)

        ep_return = runner.ep_return + team_sparse
        ep_shaped = runner.ep_shaped + shaped.sum(-1)
        transition = Transition(
            obs=obs, first=runner.first, hidden=runner.hidden, action=learner_action,
            log_prob=jnp.take_along_axis(log_probs, learner_action[..., None], -1)[..., 0],
            value=value, reward=reward, sparse=team_sparse, shaped=shaped, done=done, trains=trains,
            episode_return=jnp.where(done, ep_return, 0.0), episode_shaped=jnp.where(done, ep_shaped, 0.0),
            episode_partner=jnp.where(runner.self_play, -1, runner.partner_id))
        runner = new_episodes(k_ep, runner.replace(partner_state=partner_state), partner_params, done)
        runner = runner.replace(env_state=next_states, hidden=hidden, first=done, context=context_state,
                                ep_return=jnp.where(done, 0.0, ep_return), ep_shaped=jnp.where(done, 0.0, ep_shaped),
                                key=key, env_steps=runner.env_steps + E)
        return (runner, partner_params, bonus_params), transition

    # ----------------------------------------------------------------------------------- learning
    def unroll(params, hidden0, obs, first):
        """Logits and all value heads of sequences [L, N, ...] from their start state hidden0 [N, H]."""
        if not cfg.net.gru:
            L, N = first.shape
            _, logits, values = net.apply(params, hidden0.repeat(L, 0), obs.reshape(L * N, *obs.shape[2:]),
                                          first.reshape(-1))
            return logits.reshape(L, N, -1), values.reshape(L, N, -1)

        def body(h, x):
            o, f = x
            h, logits, values = net.apply(params, h, o, f)
            return h, (logits, values)
        _, (logits, values) = jax.lax.scan(body, hidden0, (obs, first))
        return logits, values

    def loss_fn(params, batch, value_stats):
        logits, values = unroll(params, batch["hidden0"], batch["obs"], batch["first"])
        return ppo_loss(cfg, logits, values, batch, value_stats)

    def rollout(runner, partner_params=None, bonus_params=None):
        """T steps of every env: (runner, Transition [T, E, ...])."""
        (runner, _, _), traj = jax.lax.scan(env_step, (runner, partner_params, bonus_params), None, T)
        return runner, traj

    def update(carry, _):
        runner, partner_params, bonus_params = carry
        runner, traj = rollout(runner, partner_params, bonus_params)
        obs_now = learner_obs(observe(env, cfg.net.obs, runner.env_state), runner.seat,
                              reset_context(runner.context, runner.first))
        _, _, last_value = policy_step(runner.params, runner.hidden, obs_now, runner.first)
        stats = runner.value_stats
        values = value_denorm(stats, traj.value)
        advantage, target = gae(values, traj.reward, traj.done.astype(jnp.float32), value_denorm(stats, last_value),
                                cfg.gamma, cfg.gae_lambda)
        if cfg.value_norm:
            stats = update_value_stats(stats, target, traj.trains)
        mask = traj.trains.astype(jnp.float32)  # [T, E, 2]
        explained = explained_variance(values, target, mask)
        advantage = normalise_per_kind(advantage, mask, kinds, len(scenario.kinds))

        L = cfg.chunk_len
        C = T // L

        def to_sequences(x):  # [T, E, 2, ...] -> [L, C * E * 2, ...]
            x = x.reshape(C, L, E * 2, *x.shape[3:])
            return jnp.swapaxes(x, 0, 1).reshape(L, C * E * 2, *x.shape[3:])

        batch = dict(obs=traj.obs, action=traj.action, log_prob=traj.log_prob,
                     value=traj.value, advantage=advantage, target=target, mask=mask,
                     weight=mask * kind_weight[None, :, None],
                     first=jnp.broadcast_to(traj.first[:, :, None], (T, E, 2)))
        batch = {k: to_sequences(v) for k, v in batch.items()}
        batch["hidden0"] = traj.hidden.reshape(C, L, E * 2, H)[:, 0].reshape(C * E * 2, H)
        batch["head"] = jnp.tile(jnp.repeat(kind_head, 2), C)
        num_seq = C * E * 2

        def epoch(carry, key):
            params, opt_state = carry
            order = permutation(key, num_seq).reshape(cfg.minibatches, -1)

            def minibatch(carry, idx):
                params, opt_state = carry
                mb = {k: (v[idx] if k in ("hidden0", "head") else v[:, idx]) for k, v in batch.items()}
                (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, mb, stats)
                updates, opt_state = optimizer.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), aux
            return jax.lax.scan(minibatch, (params, opt_state), order)

        key, k_epochs = jax.random.split(runner.key)
        (params, opt_state), losses = jax.lax.scan(epoch, (runner.params, runner.opt_state),
                                                   jax.random.split(k_epochs, cfg.epochs))
        runner = runner.replace(params=params, opt_state=opt_state, value_stats=stats, key=key,
                                update=runner.update + 1)
        metrics = {k: v.mean() for k, v in losses.items()}
        metrics["explained_variance"] = explained
        metrics.update(_episode_metrics(traj, kinds, len(scenario.kinds),
                                        partner.num_identities if partner is not None else 1))
        metrics["shaping_weight"] = shaping_weight(cfg, runner.env_steps)
        metrics["env_steps"] = runner.env_steps
        return (runner, partner_params, bonus_params), metrics

    def train(runner, partner_params=None, bonus_params=None):
        (runner, _, _), metrics = jax.lax.scan(update, (runner, partner_params, bonus_params), None,
                                               cfg.updates_per_call)
        return runner, metrics

    return Trainer(cfg, env, scenario, net, init, train, rollout)


def _expand(mask, x):
    """mask [E] broadcastable against x [E, ...]."""
    return mask.reshape(-1, *([1] * (x.ndim - 1)))


def _episode_metrics(traj: Transition, kinds, num_kinds, num_partners):
    """Sums and counts of the episodes that ended in this rollout, per env kind and per partner identity,
    so callers can average over any window of updates."""
    done = traj.done.astype(jnp.float32)                       # [T, E]
    of_kind = (kinds[None, :, None] == jnp.arange(num_kinds)).astype(jnp.float32)  # [1, E, K]
    ret = traj.episode_return[..., None]
    out = {"episodes": jnp.sum(done[..., None] * of_kind, (0, 1)),
           "return_sum": jnp.sum(ret * of_kind, (0, 1)),
           "shaped_sum": jnp.sum(traj.episode_shaped[..., None] * of_kind, (0, 1))}
    by_partner = (traj.episode_partner[..., None] == jnp.arange(num_partners)) * done[..., None]
    out["partner_episodes"] = jnp.sum(by_partner, (0, 1))
    out["partner_return_sum"] = jnp.sum(by_partner * ret, (0, 1))
    return out
