"""The driver around a Trainer: vmapped runs (split over this process's devices when it has several), live
progress, CSV metrics, parameter snapshots, atomic checkpoints after every jitted call, and bit-identical resume."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from rich.console import Console

from gamma_coop.artifacts import save_checkpoint
from gamma_coop.progress import track
from gamma_coop.rl.ppo import Trainer
from gamma_coop.training import ResumableRun


def summarise_call(metrics: dict, kind_names: list[str]) -> list[dict]:
    """Per run: mean sparse / shaped episode return (per env kind) over the episodes a call finished, and the
    mean losses. metrics arrays are [runs, updates, ...]."""
    m = jax.tree.map(np.asarray, metrics)
    rows = []
    for r in range(m["episodes"].shape[0]):
        episodes = m["episodes"][r].sum(0)
        returns = m["return_sum"][r].sum(0) / np.maximum(episodes, 1)
        row = {"env_steps": int(m["env_steps"][r, -1]), "episodes": int(episodes.sum()),
               "return": float(returns[0]), "shaped": float(m["shaped_sum"][r].sum(0)[0] / max(episodes[0], 1)),
               "shaping_weight": float(m["shaping_weight"][r, -1])}
        for k, name in enumerate(kind_names[1:], 1):
            row[f"return_{name}"] = float(returns[k])
        for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance"):
            row[key] = float(m[key][r].mean())
        pe = m["partner_episodes"][r].sum(0)
        row["partner_returns"] = (m["partner_return_sum"][r].sum(0) / np.maximum(pe, 1)).tolist()
        row["partner_episodes"] = pe.astype(int).tolist()
        rows.append(row)
    return rows


@dataclasses.dataclass
class RunResult:
    runner: object                 # the vmapped Runner after the last call
    history: list                  # per call: list (per run) of summarise_call rows
    snapshots: list[Path]          # files of stacked params, in call order (the first = the initial params)
    wall_s: float                  # this process's training time (compile included)
    resumed_from: int              # calls already done when this process started


def train_runs(trainer: Trainer, keys: jax.Array, run_dir: Path, config: dict, *, resume: bool = False,
               label: str = "train", partner_params=None,
               before_call: Optional[Callable] = None, snapshot_every: int = 0,
               console: Optional[Console] = None) -> RunResult:
    """Train len(keys) independent runs (vmapped) for trainer.cfg.num_calls calls.

    before_call(runner, call, history) -> (runner, partner_params, bonus_params) runs between calls (MEP's
    current population, CoMeDi's choice of partner, a Cooperator's partner schedule); history holds the
    summarise_call rows of the calls done. Snapshots of the params go to run_dir/snapshots every
    `snapshot_every` calls (0 = none), the initial params included.
    """
    cfg = trainer.cfg
    run_dir = Path(run_dir)
    kind_names = [k.name for k in trainer.scenario.kinds]
    train = over_devices(trainer.train, len(keys))
    run = ResumableRun(run_dir, config, resume=resume, what="training run", counter="call", csv_rows=_csv_rows,
                       scalars=call_scalars)
    runner, history, start_call = run.restore(init_runs(trainer, keys, partner_params))
    snap_dir = run_dir / "snapshots"
    if snapshot_every and start_call == 0:
        _snapshot(snap_dir, 0, runner.params)

    t0 = time.perf_counter()
    steps_per_call = cfg.steps_per_update * cfg.updates_per_call * len(keys)
    with track(label, cfg.num_calls, "calls", completed=start_call, console=console) as update:
        for call in range(start_call, cfg.num_calls):
            bonus_params = None
            if before_call is not None:
                runner, partner_params, bonus_params = before_call(runner, call, history)
            runner, metrics = train(runner, partner_params, bonus_params)
            rows = summarise_call(metrics, kind_names)
            history.append(rows)
            if snapshot_every and ((call + 1) % snapshot_every == 0 or call + 1 == cfg.num_calls):
                _snapshot(snap_dir, call + 1, runner.params)
            run.save(runner, history, call + 1)
            elapsed = time.perf_counter() - t0
            rate = (call + 1 - start_call) * steps_per_call / max(elapsed, 1e-9)
            returns = [r["return"] for r in rows]
            stats = (f"steps {rows[0]['env_steps']:,}  {rate:,.0f} steps/s  "
                     f"return {np.mean(returns):.1f} (max {np.max(returns):.1f})")
            update(stats)
    run.close()
    snapshots = sorted(snap_dir.glob("*.npz")) if snapshot_every else []
    return RunResult(runner, history, snapshots, time.perf_counter() - t0, start_call)


def device_split(runs: int, devices: int) -> tuple[int, int]:
    """(devices used, runs padded to a multiple of them) for `runs` runs on `devices` devices: as few runs per device
    as the devices allow, on as few devices as that takes (5 runs on 2 devices: 2, padded to 6; on 4: 3, to 6)."""
    per_device = -(-runs // devices)
    used = -(-runs // per_device)
    return used, used * per_device


def over_devices(fn: Callable, runs: int) -> Callable:
    """jit(vmap(fn)) over `runs` runs stacked on the first axis of fn's first argument (the others shared), with the
    runs split over this process's local devices when it has several (`GAMMA_HOST_DEVICES=N gamma ...` gives XLA:CPU
    N host devices: one program keeps 2 cores about 1.5 busy, two keep both busy). The runs are padded to a multiple
    of the devices used with copies of the last one, whose results are dropped: what each run computes is
    unchanged, but XLA's vmapped kernels then see other batch sizes, so results can differ from one device's in
    the last bits (as they do between 3 and 5 runs on one device)."""
    vmapped = jax.vmap(fn, in_axes=(0, None, None))
    used, padded = device_split(runs, jax.local_device_count())
    if used == 1:
        return jax.jit(vmapped)
    split = NamedSharding(Mesh(np.array(jax.local_devices()[:used]), ("runs",)), PartitionSpec("runs"))

    def on_devices(runner, *shared):
        runner = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], padded - runs, 0)]), runner)
        out = vmapped(jax.lax.with_sharding_constraint(runner, split), *shared)
        return jax.tree.map(lambda x: x[:runs], out)
    return jax.jit(on_devices)


def init_runs(trainer: Trainer, keys: jax.Array, partner_params=None):
    """Runners of independent runs, stacked on a leading axis. Initialised one key at a time: the vmapped
    init (orthogonal initialisers' QR decompositions, batched) wedges XLA:CPU's thread pool (jax 0.10)."""
    init = jax.jit(trainer.init)
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[init(k, partner_params) for k in keys])


def _snapshot(snap_dir: Path, call: int, params) -> None:
    save_checkpoint(snap_dir / f"{call:05d}.npz", params, {"call": call})


MAX_PARTNER_TAGS = 32  # a population's members get one curve each; a VAE's many latent partners get none
PPO_SCALARS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance",
               "shaping_weight")


def call_scalars(rows: list[dict]) -> list:
    """One call's summary rows as TensorBoard scalars, one TensorBoard run per seed (run0, run1, ...), at the env
    steps trained: episode returns (sparse, shaped, per env kind, per population partner that finished an
    episode, up to MAX_PARTNER_TAGS of them) and PPO's statistics."""
    out = []
    for r, row in enumerate(rows):
        run, step = f"run{r}", row["env_steps"]
        out += [(run, "episode/return_sparse", row["return"], step), (run, "episode/return_shaped", row["shaped"], step)]
        out += [(run, f"episode/{k}", v, step) for k, v in row.items() if k.startswith("return_")]
        out += [(run, f"ppo/{k}", row[k], step) for k in PPO_SCALARS]
        if len(row["partner_returns"]) <= MAX_PARTNER_TAGS:
            out += [(run, f"partners/return_with_{j}", ret, step)
                    for j, (ret, n) in enumerate(zip(row["partner_returns"], row["partner_episodes"])) if n]
    return out


def _csv_rows(history: list) -> list[dict]:
    return [{"call": call + 1, "run": run, **{k: v for k, v in row.items() if not isinstance(v, list)}}
            for call, rows in enumerate(history) for run, row in enumerate(rows)]
