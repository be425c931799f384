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
    """Yields update(stats): one call per finished step (call, epoch, batch of episodes, ...). The ETA of the log
    lines counts from the end of the first step, so the compilation it holds is not taken for the pace."""
    console = console or Console(stderr=True)
    done, first = completed, None  # first: (time, steps done) when the first step of this process ended
    with Progress(TextColumn(f"[bold]{label}"), BarColumn(), TextColumn(f"{{task.completed}}/{{task.total}} {unit}"),
                  TextColumn("{task.fields[stats]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console, transient=True) as progress:
        task = progress.add_task(label, total=total, completed=completed, stats=stats)

        def update(stats: str, advance: int = 1) -> None:
            nonlocal done, first
            done += advance
            progress.update(task, advance=advance, stats=stats)  # rich's own estimate also skips the first step
            if not console.is_terminal:
                now = time.perf_counter()
                if first is None:
                    first, eta = (now, done), "after the next step"
                else:
                    eta = f"{(now - first[0]) / (done - first[1]) * (total - done):.0f} s"
                console.print(f"{label}: {unit} {done}/{total}  {stats}  ETA {eta}")

        yield update
