"""What one player sends and sees, described as gymnax does (`env.action_space()`, `env.observation_space()`),
so adapters (PettingZoo, Gymnasium) and networks read shapes from the game instead of hard-coding them."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Discrete:
    """Actions 0 .. n-1."""
    n: int

    def contains(self, x) -> bool:
        x = np.asarray(x)
        return bool(np.issubdtype(x.dtype, np.integer) and np.all((0 <= x) & (x < self.n)))


@dataclasses.dataclass(frozen=True)
class Box:
    """Arrays of `shape` and `dtype` with every value in [low, high]."""
    low: float
    high: float
    shape: tuple[int, ...]
    dtype: np.dtype

    def contains(self, x) -> bool:
        x = np.asarray(x)
        return x.shape == self.shape and x.dtype == self.dtype and bool(np.all((self.low <= x) & (x <= self.high)))
