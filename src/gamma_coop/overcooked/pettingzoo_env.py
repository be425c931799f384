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

from gamma_coop.overcooked.state import ENCODINGS
from gamma_coop.overcooked.env import Overcooked


class OvercookedParallelEnv(ParallelEnv):
    metadata = {"name": "gamma_overcooked_v0", "render_modes": ["rgb_array", "ansi"]}

    def __init__(self, layout: str = "cramped_room", dynamics: str | None = None, horizon: int = 400,
                 obs: str = "lossless", render_mode: str | None = None, **env_kwargs):
        if obs not in ENCODINGS:
            raise ValueError(f"obs must be one of {', '.join(ENCODINGS)}, not {obs!r}")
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
        space = self.game.observation_space(self._obs_kind)
        return spaces.Box(space.low, space.high, space.shape, space.dtype)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return spaces.Discrete(self.game.action_space().n)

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
        if not self.game.action_space().contains(joint):
            raise ValueError(f"actions must be in 0..{self.game.action_space().n - 1}, got {joint.tolist()}")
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
