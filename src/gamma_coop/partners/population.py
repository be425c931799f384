"""Population artifacts: a directory with every member's parameters (stacked, one checkpoint file) and a
manifest (method, layout, dynamics, members, checkpoint kinds, training returns, config, code version).
`load_population(dir).agent(which)` gives its members as an Agent."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.artifacts import (CheckpointError, code_version, load_checkpoint, read_manifest, save_checkpoint,
                                  write_manifest)
from gamma_coop.nets.policy import NetConfig, PolicyNet, with_context
from gamma_coop.overcooked import example_obs
from gamma_coop.partners.agent import Agent
from gamma_coop.partners.base import Partner, policy_partner

PARAMS = "params.npz"
SELECTIONS = ("all", "train", "heldout")


@dataclasses.dataclass(frozen=True)
class Member:
    id: str              # e.g. "seed3-mid"
    run: int             # index of the training run (seed / convention) it comes from
    checkpoint: str      # "init" | "mid" | "final"
    env_steps: int       # env steps of its run when it was saved
    train_return: float  # its self-play return when selected
    heldout: bool = False  # kept out of training pools: an evaluation partner


@dataclasses.dataclass
class Population:
    path: Path
    method: str
    layout: str
    dynamics: str
    horizon: int
    net: NetConfig
    members: list[Member]
    params: object                # stacked [M, ...]
    manifest: dict

    def indices(self, which: str = "all") -> np.ndarray:
        """Member indices of a selection: all, train (not held out), heldout, or one member's id."""
        ids = [m.id for m in self.members]
        if which in ids:
            return np.asarray([ids.index(which)], np.int64)
        if which not in SELECTIONS:
            raise ValueError(f"{self.path}: no member {which!r}; choose {', '.join(SELECTIONS)} or a member "
                             f"({', '.join(ids)})")
        keep = [i for i, m in enumerate(self.members)
                if which == "all" or (m.heldout if which == "heldout" else not m.heldout)]
        return np.asarray(keep, np.int64)

    def best_member(self) -> int:
        """The training member with the best self-play return among the final ones (any member if none is)."""
        finals = [i for i, m in enumerate(self.members) if m.checkpoint == "final" and not m.heldout]
        return max(finals or range(len(self.members)), key=lambda i: self.members[i].train_return)

    @property
    def context(self) -> dict | None:
        """A z-conditioned Cooperator's context (the VAE whose encoder infers its partner's z), else None; such a
        population plays through `gamma_coop.sources`, which can load that VAE."""
        return self.manifest.get("context")

    def select(self, which: str = "all", params=None):
        """The chosen members' params (identities 0..k-1 in manifest order); `params` replaces the members' final
        params (a training snapshot, for learning curves)."""
        idx = self.indices(which)
        if len(idx) == 0:
            raise ValueError(f"{self.path}: the population has no {which} members")
        return jax.tree.map(lambda p: p[jnp.asarray(idx)], self.params if params is None else params)

    def agent(self, which: str = "all", greedy: bool = False, params=None) -> Agent:
        """The chosen members as an Agent (see `select`)."""
        if self.context is not None:
            raise ValueError(f"{self.path}: a z-conditioned Cooperator; load it with gamma_coop.sources")
        params = self.select(which, params)
        # named by method, not by path: equal members of different artifacts share one Partner, hence one
        # compiled rollout (the pipeline evaluates a dozen Cooperators in one process)
        partner = policy_partner(self.net, len(jax.tree.leaves(params)[0]), greedy, name=self.method,
                                 unstuck_steps=int(self.manifest.get("unstuck_steps", 0)))
        return self.as_agent(partner, params, which)

    def as_agent(self, partner: Partner, params, which: str = "all") -> Agent:
        """The chosen members played by `partner` with `params` (a z-conditioned Cooperator's come from
        `gamma_coop.sources`)."""
        ids = tuple(self.members[i].id for i in self.indices(which))
        return Agent(partner, params, ids, self.layout, self.dynamics, self.horizon,
                     {"method": self.method, "members": list(ids)}, population=self)


def save_population(path: Path, *, method: str, layout: str, dynamics: str, horizon: int, net: NetConfig,
                    members: list[Member], params, config: dict, extra: dict | None = None,
                    compress: bool = False, half: bool = False) -> Path:
    """Write params first, then the manifest (atomically): a directory with a manifest is complete. half: store
    the float32 parameters as float16 (the zoo's, where that changes no action); they load as float32 again."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    if half:
        params = jax.tree.map(lambda p: np.asarray(p, np.float16) if np.asarray(p).dtype == np.float32 else p, params)
    save_checkpoint(path / PARAMS, params, {"members": len(members)}, compress=compress)
    manifest = {"format": "gamma-population-v1", "method": method, "layout": layout, "dynamics": dynamics,
                "horizon": horizon, "net": dataclasses.asdict(net), "members": [dataclasses.asdict(m) for m in members],
                "config": config, "code_version": code_version(), "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
                **({"stored_as": "float16"} if half else {}), **(extra or {})}
    write_manifest(path, manifest)
    return path


def load_population(path: Path) -> Population:
    path = Path(path)
    manifest, (net, members) = read_manifest(path, "population", lambda m: (
        NetConfig.from_dict(m["net"]), [Member(**x) for x in m["members"]]))
    # A template of the right structure: one member's params, stacked.
    obs = example_obs(manifest["layout"], net.obs)
    if "context" in manifest:
        obs = with_context(obs, jnp.zeros(int(manifest["context"]["size"])))
    template = PolicyNet(net).init(jax.random.PRNGKey(0), jnp.zeros((1, net.hidden_size)), obs[None],
                                   jnp.ones(1, bool))
    half = manifest.get("stored_as") == "float16"
    template = jax.tree.map(lambda p: jnp.zeros((len(members), *p.shape), jnp.float16 if half else p.dtype), template)
    params, meta = load_checkpoint(path / PARAMS, template, finite=True)
    if half:  # played in float32, as trained: only the stored values are rounded
        params = jax.tree.map(lambda p: p.astype(jnp.float32), params)
    if meta.get("members") != len(members):
        raise CheckpointError(f"{path}: params hold {meta.get('members')} members, the manifest lists {len(members)}")
    return Population(path, manifest["method"], manifest["layout"], manifest["dynamics"], int(manifest["horizon"]),
                      net, members, params, manifest)
