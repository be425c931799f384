"""The `gamma` command."""

from __future__ import annotations

import dataclasses
import json
import os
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
train_app = typer.Typer(help="Train partners: populations (self-play, FCP, MEP, CoMeDi), BC models, the VAE.",
                        no_args_is_help=True)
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


def compilation_cache_dir(environ) -> Optional[Path]:
    """Where `gamma` keeps compiled XLA programs between runs; None when JAX's own variables decide (a directory
    in JAX_COMPILATION_CACHE_DIR, or JAX_ENABLE_COMPILATION_CACHE=false to compile afresh every time)."""
    if "JAX_COMPILATION_CACHE_DIR" in environ or environ.get("JAX_ENABLE_COMPILATION_CACHE", "").lower() in (
            "0", "false"):
        return None
    return Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gamma-coop" / "xla"


@app.callback()
def _keep_compiled_programs(ctx: typer.Context):
    # Every command compiles its rollouts and trainers again on each run (tens of seconds here). XLA's persistent
    # cache keys on the program, so results are unchanged. Not for benchmarks: they report compile times.
    # Set in the environment, which JAX reads when first imported: commands that never use JAX do not import it.
    path = compilation_cache_dir(os.environ)
    if path is not None and ctx.invoked_subcommand != "bench":
        os.environ["JAX_COMPILATION_CACHE_DIR"] = str(path)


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

    from gamma_coop.evaluation.play import episode_gif
    ret = episode_gif(env, agent_a, agent_b, ia, ib, path, jax.random.PRNGKey(seed + 1))
    console.print(f"wrote {path}: one episode, return {ret:.0f}")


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


# ------------------------------------------------------------------- partner models: data, BC, the VAE
vae_app = typer.Typer(help="The GAMMA VAE: human-adaptive fine-tuning, evaluation, VAE partners, latent space.",
                      no_args_is_help=True)
app.add_typer(vae_app, name="vae")
_DATA = typer.Option(..., help="trajectory file, or human:train / human:test (the 2019 trials)")

# Published BC + human-proxy returns over 400 steps (Carroll et al. 2019; the GAMMA issue tracker's summary).
PUBLISHED_BC_PROXY = {"cramped_room": (81, 93), "asymmetric_advantages": (69, 109), "coordination_ring": (45, 47),
                      "forced_coordination": (22, 25), "counter_circuit_o_1order": (27, 28)}


def _load_data(spec: str, layout: Optional[str] = None, split: Optional[str] = None):
    """(trajectories of one layout, description) from a data spec; exits with one message when unusable."""
    from gamma_coop.data import TrajectoryFileError, load_trajectories
    from gamma_coop.data import human
    try:
        if spec.startswith("human:"):
            part = spec.partition(":")[2]
            if part not in human.SPLITS:
                _fail(f"{spec}: the human data has splits {', '.join(human.SPLITS)}")
            trajectories = human.human_trajectories(part, layout)
        else:
            trajectories = load_trajectories(spec)
    except (FileNotFoundError, TrajectoryFileError, human.HumanDataError) as err:
        _fail(str(err))
    if layout is not None:
        trajectories = [t for t in trajectories if t.layout == layout or t.meta.get("data_layout") == layout]
    if split is not None:
        trajectories = [t for t in trajectories if t.meta.get("split") == split]
    else:  # held-out members' games are evaluation data: never trained on unless asked for by name
        trajectories = [t for t in trajectories if t.meta.get("split") != "heldout"]
    layouts_found = sorted({t.layout for t in trajectories})
    if not trajectories:
        _fail(f"{spec}: no trajectories" + (f" of layout {layout}" if layout else "")
              + (f" in split {split!r}" if split else ""))
    if len(layouts_found) > 1:
        _fail(f"{spec} holds several layouts ({', '.join(layouts_found)}); pick one with --layout")
    return trajectories, spec + (f" (split {split})" if split else "")


def _sequences(trajectories):
    from gamma_coop.data.sequences import to_sequences
    return to_sequences(trajectories)


@data_app.command("collect")
def data_collect(population: Path = typer.Option(..., help="population directory"),
                 episodes: int = typer.Option(400, min=1, help="episodes among the training members"),
                 heldout_episodes: Optional[int] = typer.Option(None, min=0, help="episodes among the held-out "
                                                                "members (default: a quarter of --episodes)"),
                 out: Path = typer.Option(..., help="trajectory file to write (.npz)"),
                 force: bool = typer.Option(False, help="overwrite --out if it exists"),
                 seed: int = _SEED):
    """Joint trajectories of a population: every ordered pair of members (self-pairs too), stochastic actions.
    Held-out members play among themselves for the validation / test split (meta split = heldout)."""
    from gamma_coop.data import save_trajectories
    from gamma_coop.data.collect import collect_population
    if out.exists() and not force:
        _fail(f"{out} exists; pass --force to overwrite it or choose another file")
    pop, _ = _load_agent(str(population))
    env = _env(pop.layout, pop.dynamics, pop.horizon)
    start = time.perf_counter()
    trajectories, rows = collect_population(pop, env, episodes, episodes // 4 if heldout_episodes is None
                                            else heldout_episodes, seed, console=err_console)
    save_trajectories(out, trajectories, extra={"population": str(pop.path), "method": pop.method})
    table = Table("split", "members", "episodes", "mean return", title=f"{out}: {pop.method} on {pop.layout}")
    for split, m, n, r in rows:
        table.add_row(split, str(m), str(n), f"{r:.1f}")
    console.print(table)
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]: {out} ({out.stat().st_size / 1e6:.2f} MB, "
                  f"{sum(len(t) for t in trajectories):,} steps)")


def _train_bc(trajectories, source: str, out: Path, seed: int, max_epochs: int, unstuck_steps: int):
    from gamma_coop.partners.bc import fit_bc
    try:
        return fit_bc(trajectories, source, out, seed=seed, max_epochs=max_epochs, unstuck_steps=unstuck_steps,
                      console=err_console)
    except ValueError as err:
        _fail(str(err))


@train_app.command("bc")
def train_bc_cmd(data: str = _DATA, layout: Optional[str] = typer.Option(None, help="only this layout's trajectories"),
                 split: Optional[str] = typer.Option(None, help="only trajectories whose meta split is this "
                                                     "(default: all but the held-out split)"),
                 out: Path = typer.Option(Path("runs/bc"), help="output directory (a one-member population)"),
                 max_epochs: int = typer.Option(100, min=1), seed: int = _SEED,
                 unstuck_steps: int = typer.Option(3, min=0, help="play-time unstuck rule (0 = off)")):
    """Behaviour cloning on any trajectory data: MLP (64, 64) on featurized observations, early stopping."""
    trajectories, source = _load_data(data, layout, split)
    start = time.perf_counter()
    r = _train_bc(trajectories, source, out, seed, max_epochs, unstuck_steps)
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]: {out}  ({len(trajectories)} trajectories, "
                  f"{r.train_steps:,} train / {r.val_steps:,} validation steps; best epoch {r.best_epoch + 1} of "
                  f"{len(r.history)}: validation loss {r.val_loss:.3f}, accuracy {r.val_accuracy:.3f})")


@train_app.command("bc-human")
def train_bc_human(layouts: str = typer.Option(",".join(PUBLISHED_BC_PROXY), help="comma-separated layouts"),
                   out: Path = typer.Option(Path("runs/bc"), help="writes OUT/LAYOUT/bc_train and bc_test"),
                   episodes: int = typer.Option(50, min=2, help="evaluation episodes per seat order"),
                   seed: int = _SEED):
    """bc_train (the human train split: a training partner) and bc_test (the test split: the held-out human
    proxy) for each layout, and the return of the two paired over 400 steps."""
    import jax

    from gamma_coop.evaluation import Agent, evaluate_pair
    from gamma_coop.populations.artifact import load_population
    start = time.perf_counter()
    table = Table("layout", "bc_train val acc", "bc_test val acc", "bc_train + bc_test (400 steps)", "published",
                  title="behaviour cloning on the 2019 human data")
    records = {}
    for layout in [s for s in layouts.split(",") if s]:
        accs = []
        for split in ("train", "test"):
            trajectories, source = _load_data(f"human:{split}", layout)
            accs.append(_train_bc(trajectories, source, out / layout / f"bc_{split}", seed, 100, 3).val_accuracy)
        a, b = (load_population(out / layout / f"bc_{s}") for s in ("train", "test"))
        env = _env(a.layout, a.dynamics, 400)
        pair = evaluate_pair(env, Agent(*a.partner()), Agent(*b.partner()), episodes, jax.random.PRNGKey(seed))
        lo, hi = PUBLISHED_BC_PROXY.get(a.layout, (None, None))
        table.add_row(a.layout, f"{accs[0]:.3f}", f"{accs[1]:.3f}", f"{pair.mean:.1f} +- {pair.se:.1f}",
                      f"{lo}-{hi}" if lo is not None else "-")
        records[a.layout] = {"bc_train_val_accuracy": accs[0], "bc_test_val_accuracy": accs[1],
                             "pair_mean": pair.mean, "pair_se": pair.se, "episodes": 2 * episodes}
    console.print(table)
    (out / "bc_human.json").write_text(json.dumps(records, indent=1))
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]; wrote {out / 'bc_human.json'}")


def _vae_summary(vae, wall_s: float) -> None:
    table = Table("KL target", "epoch", "val ll/step", "val KL", "val accuracy",
                  title=f"VAE on {vae.layout}: the model kept for each KL target (served: {vae.manifest['kl_target']})")
    for row in vae.manifest["selection"]:
        if row["epoch"] is None:
            table.add_row(str(row["kl_target"]), "-", "-", "-", "-")
        else:
            table.add_row(str(row["kl_target"]), str(row["epoch"] + 1), f"{row['ll']:.3f}", f"{row['kl']:.1f}",
                          f"{row['accuracy']:.3f}")
    console.print(table)
    console.print(f"[bold]done in {wall_s:.0f} s[/]: {vae.path}  (per-epoch metrics: {vae.path / 'metrics.csv'})")


@train_app.command("vae")
def train_vae_cmd(data: str = _DATA, layout: Optional[str] = typer.Option(None, help="only this layout's trajectories"),
                  split: Optional[str] = typer.Option(None, help="only trajectories whose meta split is this "
                                                      "(default: all but the held-out split)"),
                  out: Path = typer.Option(Path("runs/vae"), help="output directory"), preset: str = _PRESET,
                  epochs: Optional[int] = typer.Option(None, min=1, help="default: the preset's"),
                  kl_target: Optional[float] = typer.Option(None, help="the KL target whose model is served (32)"),
                  beta_end: Optional[float] = typer.Option(None, min=0.0, help="the KL weight reached at the last "
                                                           "epoch (annealed from 0.01; default 1)"),
                  seed: int = _SEED, resume: bool = _RESUME):
    """Train the GAMMA VAE (ELBO, beta 0.01 -> 1, KL-target model selection) on joint trajectories."""
    from gamma_coop.generative.presets import vae_config
    from gamma_coop.generative.vae import train_vae
    from gamma_coop.rl.checkpoint import CheckpointError
    _check_preset(preset)
    trajectories, source = _load_data(data, layout, split)
    try:
        cfg = vae_config(preset, trajectories[0].layout, epochs=epochs, kl_target=kl_target, beta_end=beta_end,
                         seed=seed)
        vae = train_vae(_sequences(trajectories), cfg, out, source=source, resume=resume, console=err_console,
                        extra={"data_selection": {"spec": data, "layout": layout, "split": split}})
    except (CheckpointError, ValueError) as err:
        _fail(str(err))
    _vae_summary(vae, vae.manifest["wall_s"])


def _load_vae_or_fail(path: Path):
    from gamma_coop.generative.vae import load_vae
    from gamma_coop.rl.checkpoint import CheckpointError
    try:
        return load_vae(path)
    except CheckpointError as err:
        _fail(str(err))


@vae_app.command("finetune")
def vae_finetune(vae: Path = typer.Option(..., help="VAE directory"),
                 human_data: str = typer.Option("human:train", help="human trajectory file, or human:train"),
                 mode: str = typer.Option(..., help="dft (decoder only) | fft (encoder + decoder, larger beta)"),
                 out: Path = typer.Option(..., help="output directory"),
                 beta: float = typer.Option(2.0, min=0.0, help="KL weight while fine-tuning (matters for fft)"),
                 epochs: int = typer.Option(30, min=1), seed: int = _SEED, resume: bool = _RESUME):
    """GAMMA-HA: fine-tune on human data; adds the samplers N(z_bar, I) and N(z_bar, diag var)."""
    from gamma_coop.generative.adapt import MODES, finetune
    from gamma_coop.rl.checkpoint import CheckpointError
    if mode not in MODES:
        _fail(f"--mode must be one of {', '.join(MODES)}, not {mode!r}")
    base = _load_vae_or_fail(vae)
    trajectories, source = _load_data(human_data, base.layout)
    try:
        tuned = finetune(base, _sequences(trajectories), mode, out, source=source, beta=beta, epochs=epochs,
                         seed=seed, resume=resume, console=err_console)
    except (CheckpointError, ValueError) as err:
        _fail(str(err))
    _vae_summary(tuned, tuned.manifest["wall_s"])
    import numpy as np
    z_bar = np.asarray(tuned.manifest["samplers"]["human"]["mean"])
    console.print(f"z_bar from {tuned.manifest['human_latents']} human chunks: |z_bar| = {np.linalg.norm(z_bar):.2f}; "
                  f"samplers: prior, human (N(z_bar, I)), human_diag")


@vae_app.command("eval")
def vae_eval(vae: Path = typer.Option(..., help="VAE directory"),
             data: Optional[str] = typer.Option(None, help="trajectory file or human:train / human:test"),
             split: Optional[str] = typer.Option("heldout", help="meta split to evaluate on ('' = all but "
                                                 "the held-out split)"),
             validation: bool = typer.Option(False, help="evaluate on the trajectories the VAE held back for "
                                             "validation (its training data's split; ignores --data / --split)"),
             bc: Optional[Path] = typer.Option(None, help="a BC model to compare per-step accuracy with"),
             samplers: str = typer.Option("", help="also the per-step log-likelihood of the data under z ~ these "
                                          "samplers (comma-separated: prior, human, human_diag)"),
             samples: int = typer.Option(32, min=1, help="z samples per chunk for the sampler likelihoods"),
             seed: int = _SEED):
    """How well the VAE predicts held-out behaviour: ELBO terms, action accuracy (posterior, online, prior z),
    beside a BC model; optionally the data's likelihood under latent samplers (GAMMA-HA's z_bar)."""
    import jax

    from gamma_coop.data.sequences import Replayer, covering_windows
    from gamma_coop.generative.adapt import marginal_log_likelihood
    from gamma_coop.generative.vae import ACCURACY_MODES, action_accuracy, evaluate
    from gamma_coop.partners.bc import bc_accuracy
    model = _load_vae_or_fail(vae)
    if validation:
        chosen = model.manifest.get("data_selection")
        if chosen is None:
            _fail(f"{vae}: its manifest does not say which data it was trained on")
        trajectories, source = _load_data(chosen["spec"], chosen["layout"], chosen["split"])
        rows = model.manifest["data"]["val_rows"]
        trajectories, source = [trajectories[i] for i in rows], f"{source}, the VAE's validation trajectories"
    elif data is None:
        _fail("give --data (or --validation)")
    else:
        trajectories, source = _load_data(data, model.layout, split or None)
    seqs = _sequences(trajectories)
    chunk = int(model.manifest["config"]["chunk"])
    windows = covering_windows(seqs, chunk)
    replay = Replayer(seqs, model.net.obs, chunk)
    key = jax.random.PRNGKey(seed)
    metrics = evaluate(model.net, model.params, replay, windows, key)
    table = Table("model", "z", "scored steps", "accuracy", title=f"{vae} on {source} ({len(seqs)} trajectories, "
                  f"ELBO terms: ll/step {metrics['ll']:.3f}, KL/chunk {metrics['kl']:.1f})")
    record = {"data": source, "trajectories": len(seqs), **{f"vae_{k}": v for k, v in metrics.items()}}
    for mode in ACCURACY_MODES:
        acc = action_accuracy(model.net, model.params, replay, windows, mode)
        record[f"vae_accuracy_{mode}"] = acc
        table.add_row("VAE", {"posterior": "mean of q(z | chunk)", "online": "mean of q(z | first half)",
                              "prior": "0"}[mode], "second halves" if mode == "online" else "all", f"{acc:.3f}")
    if bc is not None:
        pop, _ = _load_agent(str(bc))
        params = jax.tree.map(lambda p: p[0], pop.params)
        for half in (False, True):
            acc = bc_accuracy(pop.net, params, Replayer(seqs, pop.net.obs, chunk), windows,
                              second_half_only=half)
            record[f"bc_accuracy{'_second_half' if half else ''}"] = acc
            table.add_row(f"BC {bc}", "-", "second halves" if half else "all", f"{acc:.3f}")
    console.print(table)
    for name in [s for s in samplers.split(",") if s]:
        try:
            sampler = model.sampler(name)
        except ValueError as err:
            _fail(str(err))
        ll = marginal_log_likelihood(model, seqs, sampler, samples=samples, key=key)
        record[f"marginal_ll_{name}"] = ll
        console.print(f"log-likelihood per step of {source} under z ~ {name}: {ll:.4f} ({samples} samples per chunk)")
    console.print_json(json.dumps(record))


@vae_app.command("play")
def vae_play(vae: Path = typer.Option(..., help="VAE directory"),
             population: Path = typer.Option(..., help="population whose training members the VAE partners meet"),
             sampler: str = typer.Option("prior", help="latent sampler: prior | human | human_diag"),
             episodes: int = typer.Option(8, min=2, help="episodes per member and seat (and per member pair)"),
             temperature: float = typer.Option(1.0, min=1e-3), seed: int = _SEED):
    """Are VAE partners competent and diverse? Their returns with the population's members beside the members'
    own cross-play, and the spread of their behaviour (per-episode event counts) beside the members'."""
    import jax
    import numpy as np

    from gamma_coop.data.collect import pair_schedule
    from gamma_coop.evaluation import Agent, play
    from gamma_coop.evaluation.diversity import behaviour_spread
    from gamma_coop.generative.partner import vae_agent
    model = _load_vae_or_fail(vae)
    pop, _ = _load_agent(str(population))
    if (pop.layout, pop.dynamics) != (model.layout, model.dynamics):
        _fail(f"the VAE plays {model.layout}/{model.dynamics}, the population {pop.layout}/{pop.dynamics}")
    env = _env(pop.layout, pop.dynamics, pop.horizon)
    members = Agent(*pop.partner("train"))
    m = members.partner.num_identities
    try:
        partner = Agent(*vae_agent(model, (sampler,), temperature))
    except ValueError as err:
        _fail(str(err))
    key = jax.random.PRNGKey(seed)
    pairs = pair_schedule(m, m * m * episodes, np.random.default_rng(seed))  # every ordered pair `episodes` times
    xp_returns, xp_events, _ = play(env, members, members, pairs, jax.random.fold_in(key, 1))
    ids = np.repeat(np.arange(m), episodes)
    r0, e0, _ = play(env, partner, members, np.stack([np.zeros_like(ids), ids], 1), jax.random.fold_in(key, 2))
    r1, e1, _ = play(env, members, partner, np.stack([ids, np.zeros_like(ids)], 1), jax.random.fold_in(key, 3))
    vae_returns = np.concatenate([r0, r1])
    vae_events = np.concatenate([e0[:, 0], e1[:, 1]])
    member_events = np.concatenate([xp_events[:, 0], xp_events[:, 1]])
    spread_vae, spread_pop = behaviour_spread(vae_events), behaviour_spread(member_events)
    from gamma_coop.evaluation.play import mean_se
    mean, se = mean_se(vae_returns)
    table = Table("partner", "return with the members", "behaviour spread",
                  title=f"VAE partners (z ~ {sampler}, temperature {temperature}) with {m} training members of "
                        f"{pop.path} on {pop.layout}")
    table.add_row("members (cross-play, all ordered pairs)", f"{xp_returns.mean():.1f}", f"{spread_pop:.2f}")
    table.add_row(f"VAE, a new z every episode ({len(vae_returns)} episodes)", f"{mean:.1f} +- {se:.1f}",
                  f"{spread_vae:.2f}")
    console.print(table)
    ratio = mean / xp_returns.mean() if xp_returns.mean() > 0 else float("nan")
    console.print(f"competence: VAE / population cross-play = {ratio:.2f}; diversity: VAE / population spread = "
                  f"{spread_vae / max(spread_pop, 1e-9):.2f}")


@vae_app.command("latent-plot")
def vae_latent_plot(vae: Path = typer.Option(..., help="VAE directory"),
                    data: str = typer.Option(..., help="population trajectory file (gamma data collect)"),
                    human_data: str = typer.Option("human:train,human:test", help="comma-separated human data"),
                    population: Optional[Path] = typer.Option(None, help="population to pair VAE partners with "
                                                              "(default: the one named in --data)"),
                    samplers: str = typer.Option("prior", help="VAE samplers to draw partners from, comma-separated"),
                    per_source: int = typer.Option(40, min=2, help="chunks per member / human split / sampler"),
                    out: Path = typer.Option(Path("runs/latent.png"), help="PNG to write"), seed: int = _SEED):
    """t-SNE of encoder means: population members, humans, and VAE-sampled partners (the paper's Figure 1)."""
    from gamma_coop.generative.latent import latent_picture
    model = _load_vae_or_fail(vae)
    trajectories, _ = _load_data(data, model.layout, None)
    humans = {spec: _load_data(spec, model.layout)[0] for spec in human_data.split(",") if spec}
    pop, _ = _load_agent(str(population or trajectories[0].meta["source"].partition(":")[2]))
    try:
        png, groups = latent_picture(model, trajectories, humans, pop, [(model, s) for s in samplers.split(",") if s],
                                     out, per_source=per_source, seed=seed)
    except ValueError as err:
        _fail(str(err))
    console.print(f"wrote {png}: {len(groups)} chunks from " + ", ".join(
        f"{g} ({groups.count(g)})" for g in dict.fromkeys(groups)))


@bench_app.command("data")
def bench_data(layout: str = typer.Option("cramped_room", help="layout"),
               episodes: int = typer.Option(100_000, min=1, help="400-step episodes"),
               population: Optional[Path] = typer.Option(None, help="play a population's members instead of "
                                                         "uniformly random players"),
               out: Path = typer.Option(Path("runs/bench_data.npz"), help="where the file is written"),
               json_out: Optional[Path] = typer.Option(None, "--json", help="write the record")):
    """The trajectory store at scale: size and save / load time of N episodes, beside the size of their
    lossless observations (what storing observations instead of replaying them would cost)."""
    from gamma_coop.benchmarks import data_speed
    from gamma_coop.evaluation import Agent
    agent = member_ids = None
    if population is not None:
        pop, _ = _load_agent(str(population))
        layout = pop.layout
        agent, member_ids = Agent(*pop.partner("all")), [m.id for m in pop.members]
    _env(layout, None)
    with _progress() as progress:
        progress.add_task(f"collecting, saving and loading {episodes:,} episodes", total=None)
        r = data_speed.store_roundtrip(layout, episodes, out, agent, member_ids)
    table = Table("episodes", "file", "bytes / episode", "lossless obs instead", "ratio", "collect s", "save s",
                  "load s", "stack s", title=f"trajectory store, {layout} "
                  f"({'population ' + str(population) if population else 'uniformly random players'})")
    table.add_row(f"{r['episodes']:,}", f"{r['file_bytes'] / 1e6:.1f} MB", f"{r['bytes_per_episode']:.0f}",
                  f"{r['lossless_obs_bytes'] / 1e9:.1f} GB", f"1/{r['lossless_obs_bytes'] / r['file_bytes']:,.0f}",
                  f"{r['collect_s']:.1f}", f"{r['save_s']:.1f}", f"{r['load_s']:.1f}", f"{r['to_sequences_s']:.1f}")
    console.print(table)
    if json_out:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(r, indent=1))


# ------------------------------------------------------------------- Cooperators and the whole experiment
@train_app.command("cooperator")
def train_cooperator_cmd(partners: str = typer.Option(..., help="population:DIR (its training members, or a BC "
                                                      "model) or vae:DIR[:SAMPLER] (prior, human, human_diag)"),
                         layout: str = _LAYOUT, preset: str = _PRESET, seed: int = _SEED,
                         seeds: int = typer.Option(1, min=1, help="independent Cooperators, trained together"),
                         steps: Optional[int] = _STEPS,
                         envs: Optional[int] = typer.Option(None, min=1, help="parallel envs (default: the "
                                                            "preset's; the paper's 200 need a GPU)"),
                         out: Path = typer.Option(Path("runs/cooperator"), help="output directory"),
                         resume: bool = _RESUME,
                         warmup_steps: int = typer.Option(0, min=0, help="self-play warm-up annealed to the partners "
                                                          "over these env steps (PPO-BC)"),
                         prioritised: bool = typer.Option(False, help="MEP's prioritised partner sampling"),
                         zcond_vae: Optional[Path] = typer.Option(None, help="z-conditioned: the VAE whose encoder "
                                                                  "infers the partner's z online"),
                         name: str = typer.Option("cooperator", help="the name results are reported under")):
    """A Cooperator: PPO against a partner source, a partner and seat drawn per episode; one member per seed."""
    from gamma_coop.cooperator.train import CooperatorJob, PartnerSource, train_cooperator
    from gamma_coop.populations.presets import cooperator_config
    from gamma_coop.rl.checkpoint import CheckpointError
    _check_preset(preset)
    _env(layout, None)
    try:
        PartnerSource.parse(partners)
        ppo = cooperator_config(preset, layout)
        ppo = dataclasses.replace(ppo, total_steps=steps or ppo.total_steps, num_envs=envs or ppo.num_envs)
        job = CooperatorJob(name, layout, partners, ppo, seeds=seeds, seed=seed, warmup_steps=warmup_steps,
                            prioritised=prioritised, context_vae=str(zcond_vae) if zcond_vae else None)
        start = time.perf_counter()
        pop, result = train_cooperator(job, out, resume=resume, console=err_console)
    except (CheckpointError, ValueError, FileNotFoundError) as err:
        _fail(str(err))
    last = result.history[-1]
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]: {out} ({seeds} seeds, "
                  f"{last[0]['env_steps']:,} env steps each; training return "
                  + ", ".join(f"{r['return']:.1f}" for r in last) + f"); evaluate: gamma eval --a {out} --b DIR")


@app.command("run")
def run_cmd(layout: str = _LAYOUT, preset: str = _PRESET,
            methods: str = typer.Option("default", help="comma-separated, 'default' (FCP, FCP+GAMMA, PPO-BC, "
                                        "GAMMA-HA-DFT) or 'all'"),
            seeds: Optional[int] = typer.Option(None, min=1, help="Cooperator seeds per method (3 quick, 5 paper)"),
            seed: int = _SEED, out: Path = typer.Option(Path("runs/gamma"), help="output directory"),
            resume: bool = typer.Option(False, help="continue stages a killed run left unfinished"),
            cooperator_steps: Optional[int] = typer.Option(None, min=1, help="env steps per Cooperator"),
            population_steps: Optional[int] = typer.Option(None, min=1, help="env steps per self-play run"),
            vae_epochs: Optional[int] = typer.Option(None, min=1, help="VAE epochs"),
            mep_prioritised: bool = typer.Option(False, help="MEP's prioritised partner sampling")):
    """The whole experiment on one layout: populations -> datasets -> VAE -> human fine-tuning -> Cooperators ->
    evaluation vs the human proxy and held-out agents -> OUT/report/report.html. Finished stages are kept."""
    from gamma_coop.evaluation.report import results_markdown, write_report
    from gamma_coop.pipeline import DEFAULT_METHODS, METHODS, PipelineError, RunConfig, run_pipeline
    from gamma_coop.rl.checkpoint import CheckpointError, atomic_write_bytes
    _check_preset(preset)
    _env(layout, None)
    chosen = {"default": DEFAULT_METHODS, "all": tuple(METHODS)}.get(methods)
    chosen = chosen or tuple(m.strip() for m in methods.split(",") if m.strip())
    start = time.perf_counter()
    try:
        cfg = RunConfig.for_preset(preset, layout=layout, methods=chosen, seeds=seeds, seed=seed,
                                   cooperator_steps=cooperator_steps, population_steps=population_steps,
                                   vae_epochs=vae_epochs, mep_prioritised=mep_prioritised or None)
        results = run_pipeline(cfg, out, resume=resume, console=err_console)
    except (PipelineError, CheckpointError, ValueError, FileNotFoundError) as err:
        _fail(str(err))
    results["wall_s"] = time.perf_counter() - start
    atomic_write_bytes(out / "results.json", json.dumps(results, indent=1).encode())
    report = write_report(results, out / "report")
    console.print(results_markdown(results))
    cached = results["cached_stages"]
    console.print(f"[bold]done in {results['wall_s']:.0f} s[/] ({len(results['stages'])} stages"
                  + (f", {len(cached)} kept from before" if cached else "") + f"): {report}")


@bench_app.command("cooperator")
def bench_cooperator(layout: str = typer.Option("cramped_room", help="layout"),
                     presets: str = typer.Option("quick,paper", help="networks to time: quick, paper"),
                     partners: str = typer.Option("self-play,population,vae", help="partner kinds to time"),
                     paper_envs: Optional[int] = typer.Option(None, min=1, help="envs for the paper network "
                                                              "(default: 4 on a CPU, the paper's 200 on a GPU)"),
                     calls: int = typer.Option(1, min=1, help="timed PPO updates per measurement"),
                     json_out: Optional[Path] = typer.Option(None, "--json", help="write the records")):
    """Cooperator-training env steps/s (partner inference + PPO) beside the env alone on the same batch."""
    import jax

    from gamma_coop.benchmarks.cooperator_speed import PARTNERS, time_cooperator
    from gamma_coop.populations.presets import PRESETS
    preset_list = [s for s in presets.split(",") if s]
    partner_list = [s for s in partners.split(",") if s]
    if set(preset_list) - set(PRESETS) or set(partner_list) - set(PARTNERS):
        _fail(f"--presets from {', '.join(PRESETS)}; --partners from {', '.join(PARTNERS)}")
    _env(layout, None)
    backend = jax.default_backend()
    envs = {"quick": None, "paper": paper_envs or (4 if backend == "cpu" else 200)}
    records = []
    from gamma_coop.progress import track
    runs = len(preset_list) * len(partner_list)
    with track("cooperator training speed", runs, "runs", console=err_console) as update:
        for preset in preset_list:
            for partner in partner_list:
                records.append(time_cooperator(preset, partner, layout, envs[preset], calls))
                update(f"{preset} / {partner}: {records[-1].steps_per_s:,.0f} steps/s")
    table = Table("network", "partner", "envs x steps", "training steps/s", "env alone steps/s", "training / env",
                  "compile s", title=f"Cooperator training on {layout} ({backend}; {calls} timed updates each)")
    for r in records:
        table.add_row(r.net, r.partner, f"{r.num_envs} x {r.num_steps}", f"{r.steps_per_s:,.0f}",
                      f"{r.env_steps_per_s:,.0f}", f"{r.ratio:.2g}", f"{r.compile_s:.1f}")
    console.print(table)
    if json_out:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps([{**dataclasses.asdict(r), "ratio": r.ratio, "backend": backend}
                                        for r in records], indent=1))
        console.print(f"wrote {json_out}")
