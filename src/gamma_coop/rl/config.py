"""`PPOConfig`: everything one PPO run decides (sizes, losses, the shaping horizon, the net)."""

from __future__ import annotations

import dataclasses

from gamma_coop.nets.policy import NetConfig


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 32
    num_steps: int = 400          # rollout steps per update (per env)
    total_steps: int = 2_000_000  # env steps over the whole run (each env step = 2 player transitions)
    epochs: int = 4
    minibatches: int = 4
    lr: float = 1e-3
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    value_loss: str = "clipped"   # "clipped" (PPO's) or "huber"
    huber_delta: float = 10.0
    value_norm: bool = False      # normalise value targets by running statistics (MAPPO's ValueNorm)
    max_grad_norm: float = 0.5
    shaping_horizon: int = 1_000_000  # shaped reward weight falls linearly from 1 to 0 over these env steps
    chunk_len: int = 1            # BPTT chunk for recurrent nets; must divide num_steps
    random_start: bool = True     # random start cells (overcooked_ai's random_start_pos)
    horizon: int = 400
    updates_per_call: int = 5     # updates per jitted `train` call (the progress / checkpoint granularity)
    net: NetConfig = NetConfig()

    def __post_init__(self):
        if self.value_loss not in ("clipped", "huber"):
            raise ValueError(f"value_loss must be 'clipped' or 'huber', not {self.value_loss!r}")
        if self.num_steps % self.chunk_len:
            raise ValueError(f"chunk_len {self.chunk_len} must divide num_steps {self.num_steps}")
        if self.net.gru == 0 and self.chunk_len != 1:
            raise ValueError("chunk_len > 1 only makes sense for a recurrent net")
        sequences = self.num_envs * 2 * self.num_steps // self.chunk_len
        if sequences % self.minibatches:
            raise ValueError(f"{sequences} training sequences do not split into {self.minibatches} minibatches")

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_calls(self) -> int:
        return max(1, -(-self.total_steps // (self.steps_per_update * self.updates_per_call)))

    @property
    def num_updates(self) -> int:
        return self.num_calls * self.updates_per_call

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PPOConfig":
        d = dict(d)
        d["net"] = NetConfig.from_dict(d["net"])
        return cls(**d)
