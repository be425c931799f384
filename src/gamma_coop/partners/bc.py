"""Behaviour cloning (Carroll et al. 2019): an MLP (64, 64) on one player's featurized observation trained with
cross-entropy on recorded actions; a validation split of whole sequences; early stopping on validation loss.

A BC model is saved as a one-member population (method "bc"), so everything that takes a population --
`gamma eval`, Cooperator training, the study app -- takes a BC model too. When it plays it samples its policy
and applies the BC agents' unstuck rule (see `policy_partner`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gamma_coop.artifacts import MANIFEST, CheckpointError, atomic_write_bytes
from gamma_coop.data.selection import select_trajectories
from gamma_coop.data.sequences import Replayer, Sequences, covering_windows, second_half, to_sequences
from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners.population import Member, load_population, save_population
from gamma_coop.partners.rollout import evaluate_pair
from gamma_coop.progress import track
from gamma_coop.shuffle import permutation
from gamma_coop.training import ResumableRun


@dataclasses.dataclass(frozen=True)
class BCConfig:
    hidden: tuple[int, ...] = (64, 64)
    obs: str = "featurized"
    lr: float = 1e-3
    batch: int = 64
    max_epochs: int = 100
    patience: int = 10          # epochs without a better validation loss before stopping
    val_fraction: float = 0.15  # of the (trajectory, player) sequences
    unstuck_steps: int = 3      # the play-time rule; 0 = plain sampling
    seed: int = 0

    @property
    def net(self) -> NetConfig:
        return NetConfig(torso="mlp", obs=self.obs, hidden=tuple(self.hidden), activation="relu")


@dataclasses.dataclass
class BCResult:
    params: object
    history: list[dict]       # per epoch: train_loss, val_loss, val_accuracy
    best_epoch: int
    val_loss: float
    val_accuracy: float
    train_steps: int
    val_steps: int


def bc_samples(seqs: Sequences, encoding: str, rows=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every step of both players of `rows`: (obs [S, ...], actions [S], sequence id [S] = 2 row + player)."""
    windows = covering_windows(seqs, 100, rows)
    obs, actions, mask = Replayer(seqs, encoding, 100).materialize(windows)
    sequence = np.repeat(2 * windows[:, 0] + windows[:, 1], mask.shape[1]).reshape(mask.shape)
    return obs[mask], actions[mask].astype(np.int32), sequence[mask]


def split_sequences(sequence_ids: np.ndarray, val_fraction: float, rng: np.random.Generator) -> np.ndarray:
    """A validation mask over samples: a random val_fraction of the sequences (at least one)."""
    ids = np.unique(sequence_ids)
    if len(ids) < 2:
        raise ValueError("behaviour cloning needs at least two sequences (one for validation)")
    val = rng.choice(ids, max(1, int(round(val_fraction * len(ids)))), replace=False)
    return np.isin(sequence_ids, val)


def train_bc(obs: np.ndarray, actions: np.ndarray, is_val: np.ndarray, cfg: BCConfig, progress=None,
             run: Optional[ResumableRun] = None) -> BCResult:
    """Early-stopped training; `run` checkpoints every epoch (and resumes a run it finds)."""
    net = PolicyNet(cfg.net)
    key = jax.random.PRNGKey(cfg.seed)
    params = net.init(key, jnp.zeros((1, 1)), jnp.asarray(obs[:1]), jnp.ones(1, bool))
    opt = optax.adam(cfg.lr)
    train_x, train_y = jnp.asarray(obs[~is_val]), jnp.asarray(actions[~is_val])
    val_x, val_y = jnp.asarray(obs[is_val]), jnp.asarray(actions[is_val])
    batch = min(cfg.batch, len(train_y))
    n_batches = len(train_y) // batch

    def logits_of(params, x):
        return net.apply(params, jnp.zeros((x.shape[0], 1)), x, jnp.zeros(x.shape[0], bool))[1]

    def loss_fn(params, x, y):
        return optax.softmax_cross_entropy_with_integer_labels(logits_of(params, x), y).mean()

    @jax.jit
    def epoch(params, opt_state, key):
        order = permutation(key, len(train_y))[:n_batches * batch].reshape(n_batches, batch)

        def step(carry, idx):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(loss_fn)(params, train_x[idx], train_y[idx])
            updates, opt_state = opt.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = jax.lax.scan(step, (params, opt_state), order)
        logits = logits_of(params, val_x)
        val_loss = optax.softmax_cross_entropy_with_integer_labels(logits, val_y).mean()
        return params, opt_state, losses.mean(), val_loss, (logits.argmax(-1) == val_y).mean()

    state, history, start = {"params": params, "opt_state": opt.init(params), "best": params}, [], 0
    if run is not None:
        state, history, start = run.restore(state)
    best_epoch = int(np.argmin([h["val_loss"] for h in history])) if history else -1
    best_loss = history[best_epoch]["val_loss"] if history else np.inf
    stopped = bool(history) and len(history) - 1 - best_epoch >= cfg.patience  # a resumed run that had stopped
    for e in range(start, cfg.max_epochs if not stopped else start):
        state["params"], state["opt_state"], train_loss, val_loss, val_acc = epoch(
            state["params"], state["opt_state"], jax.random.fold_in(key, e))
        history.append({"epoch": e, "train_loss": float(train_loss), "val_loss": float(val_loss),
                        "val_accuracy": float(val_acc)})
        if float(val_loss) < best_loss:
            state["best"], best_loss, best_epoch = state["params"], float(val_loss), e
        if run is not None:
            run.save(state, history, e + 1)
        if progress:
            progress(history[-1])
        if e - best_epoch >= cfg.patience:
            break
    return BCResult(state["best"], history, best_epoch, best_loss, history[best_epoch]["val_accuracy"],
                    int(len(train_y)), int(len(val_y)))


def fit_bc(trajectories, source: str, out: Path, *, seed: int = 0, max_epochs: int = 100, unstuck_steps: int = 3,
           resume: bool = False, console=None) -> BCResult:
    """Train BC on trajectories (both players' sequences, a validation split of them) and save it to `out`
    (refused where `out` holds another artifact or an unfinished run, unless `resume`). Raises ValueError when
    the data cannot be split."""
    out = Path(out)
    if (out / MANIFEST).exists() and not resume:
        raise CheckpointError(f"{out} already holds an artifact ({MANIFEST}); choose another directory")
    seqs = to_sequences(trajectories)
    if (note := seqs.absent_note(source)) and console is not None:
        console.print(note)
    cfg = BCConfig(max_epochs=max_epochs, unstuck_steps=unstuck_steps, seed=seed)
    obs, actions, sequence = bc_samples(seqs, cfg.obs)
    try:
        is_val = split_sequences(sequence, cfg.val_fraction, np.random.default_rng(seed))
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None
    run = ResumableRun(out, {"config": dataclasses.asdict(cfg), "data": seqs.fingerprint(source)}, resume=resume,
                       what="BC run", counter="epoch", tag="bc")
    with track(f"bc {seqs.env.layout.name}", cfg.max_epochs, "epochs", console=console) as update:
        result = train_bc(obs, actions, is_val, cfg, run=run,
                          progress=lambda h: update(f"val loss {h['val_loss']:.3f} acc {h['val_accuracy']:.3f}"))
    run.close()
    save_bc(out, result, cfg, seqs, source)
    return result


def save_bc(path: Path, result: BCResult, cfg: BCConfig, seqs: Sequences, source: str) -> Path:
    env = seqs.env
    member = Member(id="bc", run=0, checkpoint="final", env_steps=0, train_return=float("nan"))
    return save_population(
        path, method="bc", layout=env.layout.name, dynamics=env.dynamics, horizon=env.horizon, net=cfg.net,
        members=[member], params=jax.tree.map(lambda p: p[None], result.params), config=dataclasses.asdict(cfg),
        extra={"unstuck_steps": cfg.unstuck_steps, "data": source, "trajectories": len(seqs),
               "absent_steps_left_out": seqs.absent_steps,
               "bc": {"best_epoch": result.best_epoch, "epochs": len(result.history), "val_loss": result.val_loss,
                      "val_accuracy": result.val_accuracy, "train_steps": result.train_steps,
                      "val_steps": result.val_steps}})


def bc_accuracy(net: NetConfig, params, replay: Replayer, windows: np.ndarray, *, second_half_only: bool = False,
                batch: int = 256) -> float:
    """Per-step accuracy of the policy's most likely action on the windows' steps (or their second halves,
    to compare with the VAE's online accuracy on the same steps)."""
    module = PolicyNet(net)
    correct = total = 0
    for i in range(0, len(windows), batch):
        obs, actions, mask = replay(windows[i:i + batch])
        if second_half_only:
            mask = second_half(mask)
        flat = obs.reshape(-1, *obs.shape[2:])
        logits = module.apply(params, jnp.zeros((flat.shape[0], 1)), flat, jnp.zeros(flat.shape[0], bool))[1]
        hits = (logits.argmax(-1).reshape(actions.shape) == actions) & mask
        correct, total = correct + int(hits.sum()), total + int(mask.sum())
    return correct / max(total, 1)


# Published BC + human-proxy returns over 400 steps (Carroll et al. 2019; the GAMMA issue tracker's summary).
PUBLISHED_BC_PROXY = {"cramped_room": (81, 93), "asymmetric_advantages": (69, 109), "coordination_ring": (45, 47),
                      "forced_coordination": (22, 25), "counter_circuit_o_1order": (27, 28)}


def fit_human_proxies(layouts: list[str], out: Path, *, episodes: int = 50, seed: int = 0, resume: bool = False,
                      console=None) -> dict:
    """bc_train (the 2019 human train split: a training partner) and bc_test (the test split: the held-out human
    proxy) per layout in out/LAYOUT/bc_{train,test}, and the return of the two paired over 400 steps, beside the
    published range. Returns {layout: record}; writes out/bc_human.json."""
    records = {}
    for layout in layouts:
        accuracy = {}
        for split in ("train", "test"):
            trajectories, source = select_trajectories(f"human:{split}", layout)
            accuracy[split] = fit_bc(trajectories, source, Path(out) / layout / f"bc_{split}", seed=seed,
                                     resume=resume, console=console).val_accuracy
        a, b = (load_population(Path(out) / layout / f"bc_{s}") for s in ("train", "test"))
        env = Overcooked(a.layout, a.dynamics, horizon=400)
        pair = evaluate_pair(env, a.agent(), b.agent(), episodes, jax.random.PRNGKey(seed))
        records[a.layout] = {"bc_train_val_accuracy": accuracy["train"], "bc_test_val_accuracy": accuracy["test"],
                             "pair_mean": pair.mean, "pair_se": pair.se, "episodes": 2 * episodes,
                             "published": PUBLISHED_BC_PROXY.get(a.layout)}
    atomic_write_bytes(Path(out) / "bc_human.json", json.dumps(records, indent=1).encode())
    return records
