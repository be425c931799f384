"""`gamma layouts | render | demo` and `gamma data ...`: the game's layouts, episodes as GIFs, the 2019 human
trials and trajectory files."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from gamma_coop.cli.common import (SEED, WRITABLE_FILE, WRITABLE_FOLDER, console, err_console, fail, game, population,
                                   progress_bar, working)

app = typer.Typer(help="Trajectory data: the 2019 human trials and trajectory files.", no_args_is_help=True)


def register(root: typer.Typer) -> None:
    """The root-level commands of this module."""
    root.command()(layouts)
    root.command()(render)
    root.command()(demo)


def layouts():
    """List the shipped layouts (any .layout file can also be passed by path)."""
    from gamma_coop.overcooked import layout_names, load_layout
    from gamma_coop.overcooked.layouts import ALIASES
    table = Table("layout", "size", "players", "default dynamics")
    for name in layout_names():
        layout = load_layout(name)
        table.add_row(name, f"{layout.width}x{layout.height}", str(layout.num_players),
                      layout.default_dynamics)
    console.print(table)
    console.print("aliases: " + ", ".join(f"{a} -> {b}" for a, b in ALIASES.items()))


def render(layout: str = typer.Option("cramped_room", help="layout name or .layout path"),
           out: Path = typer.Option(Path("episode.gif"), help="GIF to write", callback=WRITABLE_FILE),
           trajectory: Optional[Path] = typer.Option(None, help="trajectory file to replay instead of random play"),
           index: int = typer.Option(0, help="which trajectory of the file"),
           steps: int = typer.Option(400, min=1, help="steps to show"),
           dynamics: Optional[str] = typer.Option(None, help="old | new", show_default="old on the paper's layouts"),
           seed: int = 0, text: bool = typer.Option(False, "--text", help="also print the last state as text")):
    """Write a GIF of an episode: a stored trajectory, or two uniformly random players."""
    from gamma_coop.data import TrajectoryFileError, load_trajectories
    from gamma_coop.data.store import replay_frames
    from gamma_coop.overcooked.render import render_text, write_gif
    start = actions = None
    if trajectory is not None:
        try:
            trajectories = load_trajectories(trajectory)
        except TrajectoryFileError as err:
            fail(str(err))
        if not 0 <= index < len(trajectories):
            fail(f"--index {index}: the file holds {len(trajectories)} trajectories")
        t = trajectories[index]
        env = game(t.layout, t.dynamics)
        start, actions = t.start, t.actions[:steps]
    else:
        env = game(layout, dynamics)
    with working(f"rendering {steps} steps of {env.layout.name}"):
        frames, ret = replay_frames(env, start, actions, steps, seed)
        write_gif(env, frames, out)
    if text:
        console.print(render_text(env, frames[-1]), markup=False, highlight=False)
    console.print(f"wrote {out}: {len(frames)} frames of {env.layout.name} ({env.dynamics} dynamics), return {ret:.0f}")


def demo(out: Path = typer.Option(Path("out"), help="folder for the demo GIF", callback=WRITABLE_FOLDER)):
    """Verify the 2019 human data, then render a GIF of a human trial."""
    start = time.perf_counter()
    ok = _verify_human()
    from gamma_coop.data import human
    out.mkdir(parents=True, exist_ok=True)
    converted = human.convert(out / "data")
    render(layout="cramped_room", out=out / "human_trial.gif", trajectory=converted[0], index=0, steps=400,
           dynamics=None, seed=0, text=True)
    console.print(f"[bold]demo done in {time.perf_counter() - start:.0f} s[/]: human data "
                  f"{'verified' if ok else 'MISMATCHED'}; trajectories in {out / 'data'}; "
                  f"GIF {out / 'human_trial.gif'}")
    if not ok:
        raise typer.Exit(1)


def _verify_human() -> bool:
    from gamma_coop.data import human
    try:
        with progress_bar() as progress:
            task = progress.add_task("replaying human trials", total=76)
            result = human.verify(progress=lambda done, total: progress.update(task, completed=done, total=total))
    except (FileNotFoundError, human.HumanDataError) as err:
        fail(str(err))
    matched, total, trials_matched, trials_total, problems = result
    for line in problems:
        err_console.print(f"[yellow]mismatch:[/] {line}")
    print(f"transitions: {matched}/{total} matched")
    print(f"trials: {trials_matched}/{trials_total} matched")
    return matched == total and trials_matched == trials_total


@app.command("verify-human")
def verify_human():
    """Replay all 76 trials of the 2019 human data under the old dynamics; compare every recorded state."""
    if not _verify_human():
        raise typer.Exit(1)


@app.command("convert-human")
def convert_human(out: Path = typer.Option(Path("data"), help="folder for human_train.npz and human_test.npz",
                                           callback=WRITABLE_FOLDER)):
    """Convert the 2019 human data into our trajectory store (one file per split)."""
    from gamma_coop.data import human, load_trajectories
    try:
        paths = human.convert(out)
    except (FileNotFoundError, human.HumanDataError) as err:
        fail(str(err))
    for path in paths:
        trajectories = load_trajectories(path)
        steps = sum(len(t) for t in trajectories)
        console.print(f"{path}: {len(trajectories)} trials, {steps} steps, {path.stat().st_size / 1e6:.2f} MB")


@app.command("info")
def data_info(path: Path):
    """Summarise a trajectory file."""
    from gamma_coop.data import TrajectoryFileError, load_trajectories
    try:
        trajectories = load_trajectories(path)
    except TrajectoryFileError as err:
        fail(str(err))
    table = Table("layout", "dynamics", "source", "split", "trajectories", "steps", "return (mean)")
    groups: dict[tuple, list] = {}
    for t in trajectories:
        groups.setdefault((t.layout, t.dynamics, t.meta.get("source", "?"), t.meta.get("split", "-")), []).append(t)
    for key, group in groups.items():
        returns = [float(t.rewards.sum()) for t in group]
        table.add_row(*key, str(len(group)), str(sum(len(t) for t in group)), f"{sum(returns) / len(returns):.1f}")
    console.print(table)


@app.command("collect")
def data_collect(population_dir: Path = typer.Option(..., "--population", help="population directory"),
                 episodes: int = typer.Option(400, min=1, help="episodes among the training members"),
                 heldout_episodes: Optional[int] = typer.Option(None, min=0, help="episodes among the held-out "
                                                                "members", show_default="a quarter of --episodes"),
                 out: Path = typer.Option(..., help="trajectory file to write (.npz)", callback=WRITABLE_FILE),
                 force: bool = typer.Option(False, "--force", help="overwrite --out if it exists"),
                 seed: int = SEED):
    """Joint trajectories of a population: every ordered pair of members (self-pairs too), stochastic actions.
    Held-out members play among themselves for the validation / test split (meta split = heldout)."""
    from gamma_coop.populations.dataset import write_population_dataset
    if out.exists() and not force:
        fail(f"{out} exists; pass --force to overwrite it or choose another file")
    pop = population(str(population_dir))
    start = time.perf_counter()
    trajectories, rows = write_population_dataset(pop, out, episodes, episodes // 4 if heldout_episodes is None
                                                  else heldout_episodes, seed, console=err_console)
    table = Table("split", "members", "episodes", "mean return", title=f"{out}: {pop.method} on {pop.layout}")
    for split, m, n, r in rows:
        table.add_row(split, str(m), str(n), f"{r:.1f}")
    console.print(table)
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]: {out} ({out.stat().st_size / 1e6:.2f} MB, "
                  f"{sum(len(t) for t in trajectories):,} steps)")
