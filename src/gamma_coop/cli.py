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
train_app = typer.Typer(help="Train partner populations: self-play, FCP, MEP, CoMeDi.", no_args_is_help=True)
eval_app = typer.Typer(help="Evaluate agents: a pair (both seats), or a population's cross-play matrix.")
app.add_typer(bench_app, name="bench")
app.add_typer(train_app, name="train")
app.add_typer(eval_app, name="eval")
from gamma_coop.study.cli import bench_study, play, study_app  # noqa: E402  (imports only typer and rich)
app.add_typer(study_app, name="study")
app.command("play")(play)
bench_app.command("study")(bench_study)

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


# ------------------------------------------------------------------------------------------- training
_LAYOUT = typer.Option("cramped_room", help="layout name or .layout path")
_PRESET = typer.Option("quick", help="quick (2-core CPU, minutes) | paper (the paper's networks and sizes)")
_SEED = typer.Option(0, help="random seed")
_RESUME = typer.Option(False, help="continue the run in --out from its last checkpoint")
_STEPS = typer.Option(None, min=1, help="env steps per run (default: the preset's)")


def _check_preset(preset: str) -> None:
    from gamma_coop.populations.presets import PRESETS
    if preset not in PRESETS:
        _fail(f"--preset must be one of {', '.join(PRESETS)}, not {preset!r}")


def _population_summary(pop, wall_s: float) -> None:
    table = Table("member", "checkpoint", "env steps", "self-play return", "held out",
                  title=f"{pop.method} population on {pop.layout} ({pop.dynamics} dynamics): {pop.path}")
    for m in pop.members:
        table.add_row(m.id, m.checkpoint, f"{m.env_steps:,}", f"{m.train_return:.1f}", "yes" if m.heldout else "")
    console.print(table)
    console.print(f"[bold]done in {wall_s:.0f} s[/]; load it with gamma_coop.populations.load_population"
                  f"({str(pop.path)!r}); cross-play: gamma eval crossplay {pop.path}")


def _train_population(method: str, layout: str, preset: str, seed: int, out: Path, resume: bool, runs: int,
                      heldout: int, steps: Optional[int], alpha: float = 0.0) -> None:
    from gamma_coop.populations.selfplay import PopulationJob, train_population
    from gamma_coop.rl.checkpoint import CheckpointError
    _check_preset(preset)
    _env(layout, None)
    checkpoints = ("init", "mid", "final") if method == "fcp" else ("final",)
    job = PopulationJob(method, layout, preset, seed, runs, heldout, checkpoints, steps, alpha)
    start = time.perf_counter()
    try:
        pop, _ = train_population(job, out, resume=resume, console=err_console)
    except (CheckpointError, ValueError) as err:
        _fail(str(err))
    _population_summary(pop, time.perf_counter() - start)


@train_app.command("selfplay")
def train_selfplay(layout: str = _LAYOUT, preset: str = _PRESET, seed: int = _SEED,
                   out: Path = typer.Option(Path("runs/selfplay"), help="output directory"), resume: bool = _RESUME,
                   seeds: int = typer.Option(1, min=1, help="independent seeds, trained together"),
                   steps: Optional[int] = _STEPS):
    """Self-play PPO (both seats one policy); the final policy of each seed becomes a member."""
    _train_population("selfplay", layout, preset, seed, out, resume, seeds, 0, steps)


@train_app.command("fcp")
def train_fcp(layout: str = _LAYOUT, preset: str = _PRESET, seed: int = _SEED,
              out: Path = typer.Option(Path("runs/fcp"), help="output directory"), resume: bool = _RESUME,
              seeds: Optional[int] = typer.Option(None, min=2, help="seeds (default: 5 quick, 10 paper)"),
              heldout: Optional[int] = typer.Option(None, min=0, help="seeds held out as evaluation partners "
                                                    "(default: 1 quick, 2 paper)"),
              steps: Optional[int] = _STEPS):
    """FCP: self-play seeds, each kept at init / mid / final; some seeds held out for evaluation."""
    quick = preset == "quick"
    _train_population("fcp", layout, preset, seed, out, resume, seeds or (5 if quick else 10),
                      heldout if heldout is not None else (1 if quick else 2), steps)


@train_app.command("mep")
def train_mep(layout: str = _LAYOUT, preset: str = _PRESET, seed: int = _SEED,
              out: Path = typer.Option(Path("runs/mep"), help="output directory"), resume: bool = _RESUME,
              members: Optional[int] = typer.Option(None, min=2, help="members (default: 4 quick, 8 paper)"),
              alpha: float = typer.Option(0.01, min=0.0, help="population-entropy bonus weight"),
              steps: Optional[int] = _STEPS):
    """MEP stage 1: members trained together with the population-entropy bonus."""
    _train_population("mep", layout, preset, seed, out, resume, members or (4 if preset == "quick" else 8), 0,
                      steps, alpha)


@train_app.command("comedi")
def train_comedi_cmd(layout: str = _LAYOUT, preset: str = _PRESET, seed: int = _SEED,
                     out: Path = typer.Option(Path("runs/comedi"), help="output directory"), resume: bool = _RESUME,
                     conventions: Optional[int] = typer.Option(None, min=1,
                                                               help="conventions (default: 4 quick, 8 paper)"),
                     steps: Optional[int] = typer.Option(None, min=1, help="env steps per convention"),
                     xp_weight: float = typer.Option(0.25, help="weight of the cross-play minimisation"),
                     mp_weight: float = typer.Option(1.0, help="weight of the mixed-play term")):
    """CoMeDi: conventions one after another, each unlike the earlier ones but able to finish mixed play."""
    from gamma_coop.populations.comedi import ComediJob, train_comedi
    from gamma_coop.rl.checkpoint import CheckpointError
    _check_preset(preset)
    _env(layout, None)
    job = ComediJob(layout, preset, seed, conventions or (4 if preset == "quick" else 8), steps, xp_weight, mp_weight)
    start = time.perf_counter()
    try:
        pop = train_comedi(job, out, resume=resume, console=err_console)
    except (CheckpointError, ValueError) as err:
        _fail(str(err))
    _population_summary(pop, time.perf_counter() - start)


# ------------------------------------------------------------------------------------------ evaluation
def _load_agent(spec: str):
    """'DIR' (the member with the best self-play return) or 'DIR:MEMBER_ID' -> (population, member index)."""
    from gamma_coop.populations.artifact import load_population
    from gamma_coop.rl.checkpoint import CheckpointError
    path, _, member = spec.partition(":") if not Path(spec).exists() else (spec, "", "")
    try:
        pop = load_population(Path(path))
    except CheckpointError as err:
        _fail(str(err))
    ids = [m.id for m in pop.members]
    if member:
        if member not in ids:
            _fail(f"{path}: no member {member!r}; members are {', '.join(ids)}")
        return pop, ids.index(member)
    finals = [i for i, m in enumerate(pop.members) if m.checkpoint == "final" and not m.heldout] or list(range(len(ids)))
    return pop, max(finals, key=lambda i: pop.members[i].train_return)


@eval_app.callback(invoke_without_command=True)
def eval_pair(ctx: typer.Context,
              a: Optional[str] = typer.Option(None, help="population dir, or DIR:MEMBER_ID"),
              b: Optional[str] = typer.Option(None, help="population dir, or DIR:MEMBER_ID"),
              episodes: int = typer.Option(50, min=2, help="episodes per seat order"),
              gif: Optional[Path] = typer.Option(None, help="also write a GIF of one episode (a in seat 0)"),
              seed: int = _SEED):
    """Pair agent A with agent B in both seat orders: mean +- standard error of the sparse return."""
    if ctx.invoked_subcommand is not None:
        return
    if a is None or b is None:
        _fail("give --a and --b (population dirs or DIR:MEMBER_ID), or a subcommand: gamma eval crossplay DIR")
    import jax

    from gamma_coop.evaluation import Agent, evaluate_pair
    pop_a, ia = _load_agent(a)
    pop_b, ib = _load_agent(b)
    if pop_a.layout != pop_b.layout or pop_a.dynamics != pop_b.dynamics:
        _fail(f"the agents were trained on different games: {pop_a.layout}/{pop_a.dynamics} vs "
              f"{pop_b.layout}/{pop_b.dynamics}")
    env = _env(pop_a.layout, pop_a.dynamics, pop_a.horizon)
    agent_a, agent_b = (Agent(*pop.partner()) for pop in (pop_a, pop_b))
    result = evaluate_pair(env, agent_a, agent_b, episodes, jax.random.PRNGKey(seed), ia, ib)
    name_a, name_b = f"{pop_a.path}:{pop_a.members[ia].id}", f"{pop_b.path}:{pop_b.members[ib].id}"
    console.print(f"{name_a} + {name_b} on {env.layout.name}: {result.mean:.1f} +- {result.se:.1f} "
                  f"(a in seat 0: {result.by_seat[0]:.1f}, seat 1: {result.by_seat[1]:.1f}; "
                  f"{2 * episodes} episodes)")
    if gif:
        _episode_gif(env, agent_a, agent_b, ia, ib, gif, seed)


def _episode_gif(env, agent_a, agent_b, ia: int, ib: int, path: Path, seed: int) -> None:
    import jax
    import numpy as np

    from gamma_coop.evaluation import play
    from gamma_coop.overcooked.render import write_gif
    returns, _, (states, _) = play(env, agent_a, agent_b, np.array([[ia, ib]]), jax.random.PRNGKey(seed + 1),
                                   record=True)
    host = jax.tree.map(np.asarray, states)
    frames = [jax.tree.map(lambda x, t=t: x[t, 0], host) for t in range(env.horizon)]
    write_gif(env, frames, path)
    console.print(f"wrote {path}: one episode, return {returns[0]:.0f}")


@eval_app.command("crossplay")
def eval_crossplay(population: Path = typer.Argument(..., help="population directory"),
                   episodes: int = typer.Option(8, min=2, help="episodes per ordered pair"),
                   out: Optional[Path] = typer.Option(None, help="folder for crossplay.png / .json "
                                                      "(default: the population directory)"),
                   seed: int = _SEED):
    """Every ordered pair of members: the cross-play matrix as a table, a heat-map PNG and JSON."""
    import jax
    import numpy as np

    from gamma_coop.evaluation import Agent, crossplay
    from gamma_coop.evaluation.diversity import crossplay_gap, tomato_share
    from gamma_coop.evaluation.plots import crossplay_heatmap
    pop, _ = _load_agent(str(population))
    env = _env(pop.layout, pop.dynamics, pop.horizon)
    labels = [m.id + ("*" if m.heldout else "") for m in pop.members]
    with _progress() as progress:
        progress.add_task(f"cross-play of {len(labels)} members ({len(labels) ** 2 * episodes} episodes)", total=None)
        mean, se, events = crossplay(env, Agent(*pop.partner()), len(labels), episodes, jax.random.PRNGKey(seed))
    table = Table("seat 0 \\ seat 1", *labels, title=f"cross-play, {pop.method} on {pop.layout} "
                  f"(mean sparse return, {episodes} episodes per pair; * held out)")
    for i, label in enumerate(labels):
        table.add_row(label, *[f"{x:.0f}" for x in mean[i]])
    console.print(table)
    finals = [i for i, m in enumerate(pop.members) if m.checkpoint == "final"]
    gap = crossplay_gap(mean[np.ix_(finals, finals)])
    share = tomato_share(events)
    out = out or pop.path
    png = crossplay_heatmap(mean, labels, out / "crossplay.png", f"{pop.method} {pop.layout}: cross-play")
    record = {"members": labels, "mean": mean.tolist(), "se": se.tolist(), "episodes": episodes,
              "crossplay_gap_final": gap, "tomato_share": [None if np.isnan(x) else float(x) for x in share]}
    (out / "crossplay.json").write_text(json.dumps(record, indent=1))
    console.print(f"cross-play gap of the final members (1 - cross-play / self-play): {gap:.2f}")
    if np.nanmax(np.nan_to_num(share, nan=0.0)) > 0:
        kinds = ["tomato" if x > 0.5 else "onion" for x in np.nan_to_num(share, nan=0.0)]
        console.print("soup per member (self-play pottings): " + ", ".join(f"{l}={k}" for l, k in zip(labels, kinds)))
    console.print(f"wrote {png} and {out / 'crossplay.json'}")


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


@bench_app.command("train")
def bench_train(layouts: str = typer.Option("cramped_room", help="comma-separated layouts"),
                target: float = typer.Option(200.0, help="mean sparse return to reach"),
                max_steps: int = typer.Option(3_000_000, min=1, help="give up after this many env steps"),
                seed: int = _SEED,
                paper_net: bool = typer.Option(True, help="also time training steps/s with the paper's CNN + GRU"),
                json_out: Optional[Path] = typer.Option(None, "--json", help="write one record per (impl, layout)")):
    """Self-play to a target return: wall time and env steps, ours (quick preset) beside JaxMARL's IPPO."""
    from gamma_coop.benchmarks import env_speed, train_speed
    layout_list = [s for s in layouts.split(",") if s]
    for name in layout_list:
        _env(name, None)
        if name not in env_speed.JAXMARL_LAYOUT:
            _fail(f"{name}: JaxMARL has no such layout; choose from {', '.join(env_speed.JAXMARL_LAYOUT)}")
    if not env_speed.jaxmarl_available():
        _fail("jaxmarl is not importable: pip install --no-deps jaxmarl==0.2.0 && pip install 'gamma-coop[bench]'")
    records = []
    with _progress() as progress:
        task = progress.add_task("training to the target", total=2 * len(layout_list) + paper_net)
        for name in layout_list:
            records.append(train_speed.gamma_selfplay(name, target, max_steps, seed=seed))
            progress.advance(task)
            records.append(train_speed.jaxmarl_ippo(name, target, max_steps, seed=seed))
            progress.advance(task)
        paper_sps = train_speed.paper_network_steps_per_s(layout_list[0]) if paper_net else None
        progress.advance(task)
    table = Table("layout", "impl", f"wall s to {target:.0f}", "steps to target", "compile s", "train steps/s",
                  "last return", title="self-play to a target return (wall time includes compilation)")
    for r in records:
        table.add_row(r.layout, r.impl, f"{r.wall_s_to_200:.1f}" if r.wall_s_to_200 else "not reached",
                      f"{r.steps_to_200:,}" if r.steps_to_200 else "-", f"{r.compile_s:.1f}",
                      f"{r.steps_per_s:,.0f}", f"{r.final_return:.1f}")
    console.print(table)
    for name in layout_list:
        ours, theirs = (next(r for r in records if r.layout == name and r.impl == impl) for impl in ("gamma", "jaxmarl"))
        if ours.wall_s_to_200 and theirs.wall_s_to_200:
            console.print(f"{name}: gamma / jaxmarl wall time to {target:.0f} = "
                          f"[bold]{ours.wall_s_to_200 / theirs.wall_s_to_200:.2f}x[/] (target <= 0.5x)")
        else:
            console.print(f"{name}: ratio undefined, a run did not reach {target:.0f} within {max_steps:,} steps")
    if paper_sps is not None:
        console.print(f"paper network (CNN [32,64,32] + 64 + GRU 64, 8 envs x 400 steps, 15 epochs): "
                      f"{paper_sps:,.0f} training env steps/s")
    if json_out:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        rows = [dict(r.__dict__) for r in records]
        if paper_sps is not None:  # beside, not instead of, the quick-preset number
            rows[0]["paper_net_steps_per_s"] = paper_sps
        json_out.write_text(json.dumps(rows, indent=1))
        console.print(f"wrote {json_out}")


def main():  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
