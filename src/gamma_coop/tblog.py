"""Live training curves for TensorBoard. Every run folder that keeps a metrics.csv also gets TensorBoard event
files, written as the run trains, so `tensorboard --logdir runs/gamma` shows a whole `gamma run` or grid while it
runs: one TensorBoard run per stage, and per seed where a stage trains several at once (subfolders run0, run1, ...).

Optional: without the `tensorboard` package (`pip install -e ".[tensorboard]"`) nothing is written and nothing
else changes. A resumed run adds a new event file beside the old ones (TensorBoard reads them together) and writes
only what it trains itself."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Iterable, Optional

Scalar = tuple[Optional[str], str, float, int]  # (seed subfolder or None, tag, value, step)


def available() -> bool:
    """Whether the `tensorboard` package is installed (then runs write event files)."""
    try:
        return importlib.util.find_spec("tensorboard") is not None
    except ValueError:  # a module set to None in sys.modules (tests simulate its absence so)
        return False


class EventLog:
    """TensorBoard event files under `folder`, one writer per seed subfolder, opened on first use."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._writers: dict[Optional[str], object] = {}
        self.enabled = available()

    def write(self, scalars: Iterable[Scalar]) -> None:
        """Add the scalars and flush them to disk, so TensorBoard sees them at once."""
        if not self.enabled:
            return
        touched = set()
        for run, tag, value, step in scalars:
            self._writer(run).add_scalar(tag, float(value), int(step))
            touched.add(run)
        for run in touched:
            self._writers[run].flush()

    def _writer(self, run: Optional[str]):
        if run not in self._writers:
            from tensorboard.summary import Writer  # ~0.3 s to import: only when a run writes
            self._writers[run] = Writer(str(self.folder if run is None else self.folder / run))
        return self._writers[run]

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()


def row_scalars(row: dict, step_key: str, prefix: str) -> list[Scalar]:
    """Every numeric column of one metrics row as `prefix/column`, at the step in `step_key`."""
    return [(None, f"{prefix}/{k}", v, row[step_key]) for k, v in row.items()
            if k != step_key and isinstance(v, (int, float)) and not isinstance(v, bool)]
