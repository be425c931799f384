"""What every command module shares: the consoles, one way to fail, the common options, and the loaders that
turn a command-line argument into a library object or one clear error."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

# no emoji codes: ":x:" in a path or a layout name prints as written
console = Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160, emoji=False)
err_console = Console(stderr=True, soft_wrap=True, emoji=False)

def _writable(folder_of):
    """An option callback: refuse, while parsing and so before any work, an output that cannot be written."""
    def check(path: Optional[Path]) -> Optional[Path]:
        if path is not None:
            from gamma_coop.artifacts import CheckpointError, check_writable
            try:
                check_writable(folder_of(path))
            except CheckpointError as err:
                raise typer.BadParameter(str(err)) from None
        return path
    return check


WRITABLE_FILE = _writable(lambda path: path.parent)    # --out FILE: a new file can be made beside it
WRITABLE_FOLDER = _writable(lambda path: path)          # --out FOLDER
LAYOUT = typer.Option("cramped_room", help="layout name or .layout path")
PRESET = typer.Option("quick", help="quick (2-core CPU, minutes) | cpu (quick with the paper's population size, "
                                    "a recurrent Cooperator and 5M-step self-play on forced_coordination and "
                                    "counter_circuit_o_1order, hours) | paper (the paper's networks and sizes)")
SEED = typer.Option(0, help="random seed")
RESUME = typer.Option(False, "--resume", help="continue the run in --out from its last checkpoint")
MAX_STEPS = 10 ** 11  # env steps: beyond this a typo (the paper's longest run is 1e8)
STEPS = typer.Option(None, min=1, max=MAX_STEPS, help="env steps per run", show_default="the preset's")
DATA = typer.Option(..., help="trajectory file, or human:train / human:test (the 2019 trials)")
JSON_OUT = typer.Option(None, "--json", help="also write the records as JSON", callback=WRITABLE_FILE)


def fail(message: str) -> None:
    # escaped: a path or a value in the message may look like rich markup ("[/x]"), which must print as written
    err_console.print(f"[bold red]error:[/] {escape(str(message))}")
    raise typer.Exit(2)


def note_rounded_steps(ppo) -> None:
    """Training runs in whole jitted calls: say so when the steps asked for are not a whole number of them."""
    per_call = ppo.steps_per_update * ppo.updates_per_call
    if ppo.num_calls * per_call != ppo.total_steps:
        err_console.print(f"[yellow]note:[/] {ppo.total_steps:,} env steps become {ppo.num_calls * per_call:,} "
                          f"(training runs in whole calls of {per_call:,} steps)")


def progress_bar() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, transient=True)


@contextlib.contextmanager
def working(description: str):
    """A step of unknown length (a jitted rollout, compiled first: up to a minute): a spinner with the time on a
    terminal; in a log, a line when it starts and one when it ends."""
    start = time.perf_counter()
    if err_console.is_terminal:
        with progress_bar() as progress:
            progress.add_task(description, total=None)
            yield
    else:
        err_console.print(f"{description} ...")
        yield
        err_console.print(f"{description}: done in {time.perf_counter() - start:.0f} s")


def game(layout: str, dynamics: Optional[str] = None, horizon: int = 400):
    """The Overcooked game of a layout name or file, or a clear error."""
    from gamma_coop.overcooked import LayoutError, Overcooked
    try:
        return Overcooked(layout, dynamics=dynamics, horizon=horizon)
    except (LayoutError, ValueError) as err:
        fail(str(err))


def check_preset(preset: str) -> None:
    from gamma_coop import presets
    try:
        presets.check_preset(preset)
    except ValueError as err:
        fail(f"--{err}")  # the option's name before the library's message


def population(spec: str):
    """The population of 'DIR' (bare or population:...) or of a zoo agent (zoo:LAYOUT/METHOD), or a clear error."""
    from gamma_coop.sources import PartnerSource, SourceError
    try:
        return PartnerSource.parse(spec, bare="population").population()
    except SourceError as err:
        fail(str(err))


def agent(spec: str):
    """(Agent, the identity it plays) of a population or zoo source, through `sources.load` once: 'DIR' (bare or
    population:...) and zoo:LAYOUT/METHOD play their best final training member, 'DIR:MEMBER' that member,
    'DIR:heldout' its first held-out one."""
    from gamma_coop.sources import SourceError, load
    try:
        loaded = load(spec, default="all", bare="population")
        if loaded.population is None:
            raise SourceError(spec, "not a population directory (or zoo:LAYOUT/METHOD)")
    except SourceError as err:
        fail(str(err))
    best = loaded.population.members[loaded.population.best_member()].id
    return loaded, (loaded.identities.index(best) if best in loaded.identities else 0)  # else: the one named


def trajectories(spec: str, layout: Optional[str] = None, split: Optional[str] = None):
    """(trajectories, description) of a data spec (see gamma_coop.data.selection)."""
    from gamma_coop.data.selection import DataSelectionError, select_trajectories
    try:
        return select_trajectories(spec, layout, split)
    except DataSelectionError as err:
        fail(str(err))


def vae(path: Path):
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.generative.vae import load_vae
    try:
        return load_vae(path)
    except CheckpointError as err:
        fail(str(err))


def write_json(path: Optional[Path], records) -> None:
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(records, indent=1))
        console.print(f"wrote {path}")
