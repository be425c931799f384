"""A PettingZoo `ParallelEnv` over one game, numpy in and out, for code written against that API.

    env = OvercookedParallelEnv("cramped_room", obs="lossless")   # or obs="featurized"
    observations, infos = env.reset(seed=0)
    observations, rewards, terminations, truncations, infos = env.step({"agent_0": 5, "agent_1": 0})

Rewards are the sparse team reward for both agents; infos carry each agent's shaped reward and events.
Episodes end by truncation at the horizon.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from gamma_coop.overcooked.env import NUM_ACTIONS, Overcooked


class OvercookedParallelEnv(ParallelEnv):
    metadata = {"name": "gamma_overcooked_v0", "render_modes": ["rgb_array", "ansi"]}

    def __init__(self, layout: str = "cramped_room", dynamics: str | None = None, horizon: int = 400,
                 obs: str = "lossless", render_mode: str | None = None, **env_kwargs):
        if obs not in ("lossless", "featurized"):
            raise ValueError(f"obs must be 'lossless' or 'featurized', not {obs!r}")
        self.game = Overcooked(layout, dynamics=dynamics, horizon=horizon, **env_kwargs)
        self.possible_agents = ["agent_0", "agent_1"]
        self.agents = list(self.possible_agents)
        self.render_mode = render_mode
        self._obs_kind = obs
        self._step = jax.jit(self.game.step)
        self._observe = jax.jit(self.game.lossless_obs if obs == "lossless" else self.game.featurized_obs)
        self._reset = jax.jit(self.game.reset)
        self._key = jax.random.PRNGKey(0)
        self.state = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        if self._obs_kind == "lossless":
            high = np.iinfo(np.dtype(self.game.obs_dtype)).max
            return spaces.Box(0, high, (self.game.width, self.game.height, 26), np.dtype(self.game.obs_dtype))
        return spaces.Box(-np.inf, np.inf, (96,), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return spaces.Discrete(NUM_ACTIONS)

    def _observations(self):
        obs = np.asarray(self._observe(self.state))
        return {agent: obs[i] for i, agent in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        self._key, key = jax.random.split(self._key)
        self.state = self._reset(key)
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"no action for {sorted(missing)}")
        joint = np.array([int(actions[a]) for a in self.possible_agents], np.int32)
        if np.any((joint < 0) | (joint >= NUM_ACTIONS)):
            raise ValueError(f"actions must be in 0..{NUM_ACTIONS - 1}, got {joint.tolist()}")
        self._key, key = jax.random.split(self._key)
        self.state, reward, info = self._step(key, self.state, joint)
        done = bool(info["done"])
        shaped = np.asarray(info["shaped_reward"])
        events = {k: np.asarray(v) for k, v in info["events"].items()}
        observations = self._observations()
        rewards = {a: float(reward) for a in self.possible_agents}
        infos = {a: {"shaped_reward": float(shaped[i]), "events": {k: int(v[i]) for k, v in events.items()}}
                 for i, a in enumerate(self.possible_agents)}
        terminations = {a: False for a in self.possible_agents}
        truncations = {a: done for a in self.possible_agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        from gamma_coop.overcooked.render import render_rgb, render_text
        if self.render_mode == "ansi":
            return render_text(self.game, self.state)
        if self.render_mode == "rgb_array":
            return render_rgb(self.game, self.state)
        return None

    def close(self):
        pass
