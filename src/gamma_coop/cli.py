"""The `gamma` command."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

app = typer.Typer(help="GAMMA: learning to cooperate with humans using generative agents.", no_args_is_help=True,
                  pretty_exceptions_enable=False)
data_app = typer.Typer(help="Trajectory data: the 2019 human trials and trajectory files.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks, printed beside their anchors in the same run.", no_args_is_help=True)
app.add_typer(data_app, name="data")
app.add_typer(bench_app, name="bench")

console = Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160)
err_console = Console(stderr=True, soft_wrap=True)


def _fail(message: str) -> None:
    err_console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(2)


def _progress() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, transient=True)


def _env(layout: str, dynamics: Optional[str], horizon: int = 400):
    from gamma_coop.overcooked import LayoutError, Overcooked
    try:
        return Overcooked(layout, dynamics=dynamics, horizon=horizon)
    except (LayoutError, ValueError) as err:
        _fail(str(err))


@app.command()
def layouts():
    """List the shipped layouts (any .layout file can also be passed by path)."""
    from gamma_coop.overcooked import layout_names, load_layout
    from gamma_coop.overcooked.layouts import ALIASES, PAPER_LAYOUTS
    table = Table("layout", "size", "players", "default dynamics")
    for name in layout_names():
        layout = load_layout(name)
        table.add_row(name, f"{layout.width}x{layout.height}", str(layout.num_players),
                      "old" if name in PAPER_LAYOUTS else "new")
    console.print(table)
    console.print("aliases: " + ", ".join(f"{a} -> {b}" for a, b in ALIASES.items()))


def _verify_human() -> bool:
    from gamma_coop.data import human
    try:
        with _progress() as progress:
            task = progress.add_task("replaying human trials", total=76)
            result = human.verify(progress=lambda done, total: progress.update(task, completed=done, total=total))
    except (FileNotFoundError, human.HumanDataError) as err:
        _fail(str(err))
    matched, total, trials_matched, trials_total, problems = result
    for line in problems:
        err_console.print(f"[yellow]mismatch:[/] {line}")
    print(f"transitions: {matched}/{total} matched")
    print(f"trials: {trials_matched}/{trials_total} matched")
    return matched == total and trials_matched == trials_total


@data_app.command("verify-human")
def verify_human():
    """Replay all 76 trials of the 2019 human data under the old dynamics; compare every recorded state."""
    if not _verify_human():
        raise typer.Exit(1)


@data_app.command("convert-human")
def convert_human(out: Path = typer.Option(Path("data"), help="folder for human_train.npz and human_test.npz")):
    """Convert the 2019 human data into our trajectory store (one file per split)."""
    from gamma_coop.data import human, load_trajectories
    try:
        paths = human.convert(out)
    except (FileNotFoundError, human.HumanDataError) as err:
        _fail(str(err))
    for path in paths:
        trajectories = load_trajectories(path)
        steps = sum(len(t) for t in trajectories)
        console.print(f"{path}: {len(trajectories)} trials, {steps} steps, {path.stat().st_size / 1e6:.2f} MB")


@data_app.command("info")
def data_info(path: Path):
    """Summarise a trajectory file."""
    from gamma_coop.data import TrajectoryFileError, load_trajectories
    try:
        trajectories = load_trajectories(path)
    except TrajectoryFileError as err:
        _fail(str(err))
    table = Table("layout", "dynamics", "source", "split", "trajectories", "steps", "return (mean)")
    groups: dict[tuple, list] = {}
    for t in trajectories:
        groups.setdefault((t.layout, t.dynamics, t.meta.get("source", "?"), t.meta.get("split", "-")), []).append(t)
    for key, group in groups.items():
        returns = [float(t.rewards.sum()) for t in group]
        table.add_row(*key, str(len(group)), str(sum(len(t) for t in group)), f"{sum(returns) / len(returns):.1f}")
    console.print(table)


@app.command()
def render(layout: str = typer.Option("cramped_room", help="layout name or .layout path"),
           out: Path = typer.Option(Path("episode.gif"), help="GIF to write"),
           trajectory: Optional[Path] = typer.Option(None, help="trajectory file to replay instead of random play"),
           index: int = typer.Option(0, help="which trajectory of the file"),
           steps: int = typer.Option(400, min=1, help="steps to show"),
           dynamics: Optional[str] = typer.Option(None, help="old | new (default: old on the paper's layouts)"),
           seed: int = 0, text: bool = typer.Option(False, help="also print the last state as text")):
    """Write a GIF of an episode: a stored trajectory, or two uniformly random players."""
    import jax
    import numpy as np

    from gamma_coop.data import TrajectoryFileError, load_trajectories, replay_states
    from gamma_coop.overcooked.render import render_text, write_gif
    if trajectory is not None:
        try:
            trajectories = load_trajectories(trajectory)
        except TrajectoryFileError as err:
            _fail(str(err))
        if not 0 <= index < len(trajectories):
            _fail(f"--index {index}: the file holds {len(trajectories)} trajectories")
        t = trajectories[index]
        env = _env(t.layout, t.dynamics)
        start, actions = t.start, t.actions[:steps]
    else:
        env = _env(layout, dynamics)
        start = env.reset(jax.random.PRNGKey(seed))
        actions = np.random.default_rng(seed).integers(0, 6, size=(steps, 2))
    states, rewards, _ = replay_states(env, start, actions)
    host = jax.tree.map(np.asarray, states)
    frames = [start] + [jax.tree.map(lambda a, i=i: a[i], host) for i in range(len(actions))]
    write_gif(env, frames, out)
    if text:
        console.print(render_text(env, frames[-1]), markup=False, highlight=False)
    console.print(f"wrote {out}: {len(frames)} frames of {env.layout.name} ({env.dynamics} dynamics), "
                  f"return {float(np.asarray(rewards).sum()):.0f}")


@app.command()
def demo(out: Path = typer.Option(Path("out"), help="folder for the demo GIF")):
    """The small default job: verify the 2019 human data, then render a GIF of a human trial."""
    start = time.perf_counter()
    ok = _verify_human()
    from gamma_coop.data import human
    out.mkdir(parents=True, exist_ok=True)
    converted = human.convert(out / "data")
    render(layout="cramped_room", out=out / "human_trial.gif", trajectory=converted[0], index=0, steps=400,
           dynamics=None, seed=0, text=True)
    console.print(f"[bold]demo done in {time.perf_counter() - start:.0f} s[/]: human data "
                  f"{'verified' if ok else 'MISMATCHED'}; trajectories in {out / 'data'}; GIF {out / 'human_trial.gif'}")
    if not ok:
        raise typer.Exit(1)


@bench_app.command("env")
def bench_env(layouts: str = typer.Option("cramped_room,counter_circuit_o_1order", help="comma-separated"),
              batches: str = typer.Option("1,256,4096", help="comma-separated batch sizes"),
              steps: int = typer.Option(400, min=1, help="steps per timed scan"),
              repeats: int = typer.Option(3, min=1, help="timed runs; the best is reported"),
              modes: str = typer.Option("obs,dynamics", help="obs (with lossless observations), dynamics"),
              json_out: Optional[Path] = typer.Option(None, "--json", help="write one record per measurement")):
    """Env steps/s: ours beside JaxMARL 0.2.0's Overcooked and overcooked_ai 1.1.0's Python env."""
    from gamma_coop.benchmarks import env_speed
    try:
        layout_list = [s for s in layouts.split(",") if s]
        batch_list = [int(b) for b in batches.split(",") if b]
        mode_list = [m for m in modes.split(",") if m]
    except ValueError:
        _fail(f"--batches must be comma-separated integers, not {batches!r}")
    bad = [m for m in mode_list if m not in ("obs", "dynamics")]
    if bad or any(b < 1 for b in batch_list):
        _fail(f"bad --modes {bad} or --batches {batch_list}")
    for name in layout_list:
        _env(name, None)
    if not env_speed.jaxmarl_available():
        err_console.print("[yellow]jaxmarl not importable: pip install --no-deps jaxmarl==0.2.0 && "
                          "pip install 'gamma-coop[bench]' to compare against it[/]")
    jax_runs = len(layout_list) * len(mode_list) * len(batch_list) * (1 + env_speed.jaxmarl_available())
    total = jax_runs + len(layout_list) * env_speed.overcooked_ai_available()
    with _progress() as progress:
        task = progress.add_task("benchmarking", total=total)
        records = env_speed.run_benchmark(layout_list, batch_list, steps=steps, repeats=repeats,
                                          modes=mode_list, on_record=lambda r: progress.advance(task))
    by_key = {(r.impl, r.layout, r.batch, r.mode): r for r in records}
    table = Table("layout", "mode", "batch", "gamma", "jaxmarl", "gamma/jaxmarl", "overcooked_ai",
                  "gamma/overcooked_ai", "compile s gamma/jaxmarl",
                  title=f"env steps per second ({steps}-step scans, best of {repeats}; overcooked_ai: batch 1)")
    for layout_name in layout_list:
        oai = by_key.get(("overcooked_ai", layout_name, 1, "obs"))
        for mode in mode_list:
            for batch in batch_list:
                ours = by_key[("gamma", layout_name, batch, mode)]
                theirs = by_key.get(("jaxmarl", layout_name, batch, mode))
                oai_here = oai if (batch == 1 and mode == "obs") else None
                table.add_row(layout_name, mode, str(batch), f"{ours.steps_per_s:,.0f}",
                              f"{theirs.steps_per_s:,.0f}" if theirs else "-",
                              f"{ours.steps_per_s / theirs.steps_per_s:.2f}x" if theirs else "-",
                              f"{oai_here.steps_per_s:,.0f}" if oai_here else "-",
                              f"{ours.steps_per_s / oai_here.steps_per_s:.1f}x" if oai_here else "-",
                              f"{ours.compile_s:.1f} / {theirs.compile_s:.1f}" if theirs else f"{ours.compile_s:.1f}")
    console.print(table)
    if json_out:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps([r.__dict__ for r in records], indent=1))
        console.print(f"wrote {json_out}")


def main():  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
