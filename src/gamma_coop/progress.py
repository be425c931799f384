"""Live progress for long jobs: a rich bar with live statistics on a terminal, one plain line per step in logs."""

from __future__ import annotations

import contextlib
import time
from typing import Callable, Iterator, Optional

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


@contextlib.contextmanager
def track(label: str, total: int, unit: str, *, completed: int = 0, console: Optional[Console] = None,
          stats: str = "compiling") -> Iterator[Callable[[str], None]]:
    """Yields update(stats): one call per finished step (call, epoch, batch of episodes, ...)."""
    console = console or Console(stderr=True)
    t0, done = time.perf_counter(), completed
    with Progress(TextColumn(f"[bold]{label}"), BarColumn(), TextColumn(f"{{task.completed}}/{{task.total}} {unit}"),
                  TextColumn("{task.fields[stats]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console, transient=True) as progress:
        task = progress.add_task(label, total=total, completed=completed, stats=stats)

        def update(stats: str, advance: int = 1) -> None:
            nonlocal done
            done += advance
            progress.update(task, advance=advance, stats=stats)
            if not console.is_terminal:
                eta = (time.perf_counter() - t0) / max(done - completed, 1) * (total - done)
                console.print(f"{label}: {unit} {done}/{total}  {stats}  ETA {eta:.0f} s")

        yield update
