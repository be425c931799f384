"""One driver for resumable training, shared by PPO runs, the VAE and BC: a run lives in a folder, is
identified by the fingerprint of its configuration, refuses to overwrite a run it did not write, resumes one
it did (bit-identically: the whole state is checkpointed), and keeps its per-step metrics in metrics.csv and, with
the `tensorboard` package installed, in TensorBoard event files beside it (`gamma_coop.tblog`).

    run = ResumableRun(folder, config, resume=resume, what="VAE run", counter="epoch")
    state, history, start = run.restore(state)      # fresh: (state, [], 0)
    for step in range(start, steps):
        ...; history.append(row)
        run.save(state, history, step + 1)           # checkpoint.npz, then metrics.csv and the event files
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Callable, Optional

import jax

from gamma_coop.artifacts import (CheckpointError, atomic_write_csv, check_writable, config_changes, fingerprint,
                                  load_checkpoint, read_checkpoint, save_checkpoint)
from gamma_coop.tblog import EventLog, Scalar, row_scalars

CHECKPOINT = "checkpoint.npz"
METRICS = "metrics.csv"

# Ctrl-C asks every run to stop. The command line's handler raises KeyboardInterrupt at once, but Python drops an
# exception raised inside a garbage-collector callback (JAX registers one), so the handler sets this too and a run
# stops at its next checkpoint.
STOP = threading.Event()


class ResumableRun:
    def __init__(self, folder: Path, config: dict, *, resume: bool, what: str, counter: str,
                 csv_rows: Optional[Callable[[list], list[dict]]] = None,
                 scalars: Optional[Callable[[object], list[Scalar]]] = None, tag: str = "train"):
        """counter names what the run counts in its checkpoint ("call", "epoch"); csv_rows turns the history
        into CSV rows (default: the history itself, one row per step); scalars turns one history entry into
        TensorBoard scalars (default: its numeric columns as `tag/column`, at the step `counter`)."""
        self.folder, self.resume, self.what, self.counter = Path(folder), resume, what, counter
        self.fingerprint = fingerprint(config)
        self.config = json.loads(json.dumps(config, default=str))  # as the checkpoint will hold it
        self.csv_rows = csv_rows or (lambda history: history)
        self.scalars = scalars or (lambda entry: row_scalars(entry, counter, tag))
        self.events = EventLog(self.folder)
        self._logged = 0  # history entries already in the event files (a resumed run wrote its own before)

    @property
    def checkpoint(self) -> Path:
        return self.folder / CHECKPOINT

    def restore(self, state):
        """(state, history, steps done): the checkpoint's when this folder holds this run and --resume was
        given, else the fresh `state`. A checkpoint without --resume, or of another configuration (named by the
        options that differ), is refused; so is a folder that cannot hold the run's checkpoints."""
        check_writable(self.folder, sum(leaf.nbytes for leaf in jax.tree.leaves(state)))
        self.folder.mkdir(parents=True, exist_ok=True)
        if not self.checkpoint.exists():
            return state, [], 0
        if not self.resume:
            raise CheckpointError(f"{self.folder} holds an unfinished {self.what} ({CHECKPOINT}); pass --resume "
                                  f"to continue it or choose another output directory")
        meta = read_checkpoint(self.checkpoint)[0]
        changes = config_changes(meta["config"], self.config) if "config" in meta else []
        if meta.get("fingerprint") != self.fingerprint and changes:  # else: the fingerprints' own message
            raise CheckpointError(f"{self.folder} holds a {self.what} made with other options "
                                  f"({'; '.join(changes)}: checkpoint -> this run); resume it with the options it "
                                  f"was made with, or choose another output directory")
        state, meta = load_checkpoint(self.checkpoint, state, {"fingerprint": self.fingerprint})
        self._logged = len(meta["history"])
        return state, meta["history"], meta[self.counter]

    def save(self, state, history: list, done: int) -> None:
        save_checkpoint(self.checkpoint, state, {"fingerprint": self.fingerprint, "config": self.config,
                                                 self.counter: done, "history": history})
        atomic_write_csv(self.folder / METRICS, self.csv_rows(history))
        self.events.write(s for entry in history[self._logged:] for s in self.scalars(entry))
        self._logged = len(history)
        if STOP.is_set():  # a Ctrl-C whose KeyboardInterrupt was lost
            raise KeyboardInterrupt

    def close(self) -> None:
        """Close the event files (their writer threads); a later save opens new ones."""
        self.events.close()
