"""`gamma bench ...`: speed and size, each printed beside its anchor measured in the same run (JaxMARL 0.2.0 and
overcooked_ai 1.1.0 for the env, JaxMARL's IPPO for training, the env alone for Cooperator training)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from gamma_coop.cli.common import (JSON_OUT, SEED, WRITABLE_FILE, console, err_console, fail, game, population,
                                   progress_bar, working, write_json)

app = typer.Typer(help="Benchmarks, printed beside their anchors in the same run.", no_args_is_help=True)


@app.callback()
def _allocator_line():
    # Timings depend on the memory allocator (GAMMA_ALLOCATOR, docs/benchmarks.md); ours and the anchors share it.
    from gamma_coop.allocator import in_use
    err_console.print(f"memory allocator: {in_use()}")


@app.command("env")
def benchgame(layouts: str = typer.Option("cramped_room,counter_circuit_o_1order", help="comma-separated"),
              batches: str = typer.Option("1,256,4096", help="comma-separated batch sizes"),
              steps: int = typer.Option(400, min=1, help="steps per timed scan"),
              repeats: int = typer.Option(3, min=1, help="timed runs; the best is reported"),
              modes: str = typer.Option("obs,dynamics", help="obs (with lossless observations), dynamics"),
              json_out: Optional[Path] = JSON_OUT):
    """Env steps/s: ours beside JaxMARL 0.2.0's Overcooked and overcooked_ai 1.1.0's Python env."""
    from gamma_coop.benchmarks import env_speed
    try:
        layout_list = [s for s in layouts.split(",") if s]
        batch_list = [int(b) for b in batches.split(",") if b]
        mode_list = [m for m in modes.split(",") if m]
    except ValueError:
        fail(f"--batches must be comma-separated integers, not {batches!r}")
    bad = [m for m in mode_list if m not in ("obs", "dynamics")]
    if bad or any(b < 1 for b in batch_list):
        fail(f"bad --modes {bad} or --batches {batch_list}")
    for name in layout_list:
        game(name, None)
    if not env_speed.jaxmarl_available():
        err_console.print("[yellow]jaxmarl not importable: pip install --no-deps jaxmarl==0.2.0 && "
                          "pip install 'gamma-coop[bench]' to compare against it[/]")
    jax_runs = len(layout_list) * len(mode_list) * len(batch_list) * (1 + env_speed.jaxmarl_available())
    total = jax_runs + len(layout_list) * env_speed.overcooked_ai_available()
    with progress_bar() as progress:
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
    write_json(json_out, [r.__dict__ for r in records])


@app.command("train")
def bench_train(layouts: str = typer.Option("cramped_room", help="comma-separated layouts"),
                target: float = typer.Option(200.0, help="mean sparse return to reach"),
                max_steps: int = typer.Option(3_000_000, min=1, help="give up after this many env steps"),
                seed: int = SEED,
                paper_net: bool = typer.Option(True, help="also time training steps/s with the paper's CNN + GRU"),
                json_out: Optional[Path] = JSON_OUT):
    """Self-play to a target return: wall time and env steps, ours (quick preset) beside JaxMARL's IPPO."""
    from gamma_coop.benchmarks import env_speed, train_speed
    layout_list = [s for s in layouts.split(",") if s]
    for name in layout_list:
        game(name, None)
        if name not in env_speed.JAXMARL_LAYOUT:
            fail(f"{name}: JaxMARL has no such layout; choose from {', '.join(env_speed.JAXMARL_LAYOUT)}")
    if not env_speed.jaxmarl_available():
        fail("jaxmarl is not importable: pip install --no-deps jaxmarl==0.2.0 && pip install 'gamma-coop[bench]'")
    records = []
    with progress_bar() as progress:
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
        ours, theirs = (next(r for r in records if r.layout == name and r.impl == impl)
                        for impl in ("gamma", "jaxmarl"))
        if ours.wall_s_to_200 and theirs.wall_s_to_200:
            console.print(f"{name}: gamma / jaxmarl wall time to {target:.0f} = "
                          f"[bold]{ours.wall_s_to_200 / theirs.wall_s_to_200:.2f}x[/] (target <= 0.4x)")
        else:
            console.print(f"{name}: ratio undefined, a run did not reach {target:.0f} within {max_steps:,} steps")
    if paper_sps is not None:
        console.print(f"paper network (CNN [32,64,32] + 64 + GRU 64, 8 envs x 400 steps, 15 epochs): "
                      f"{paper_sps:,.0f} training env steps/s")
    rows = [dict(r.__dict__) for r in records]
    if paper_sps is not None:  # beside, not instead of, the quick-preset number
        rows[0]["paper_net_steps_per_s"] = paper_sps
    write_json(json_out, rows)


@app.command("data")
def bench_data(layout: str = typer.Option("cramped_room", help="layout"),
               episodes: int = typer.Option(100_000, min=1, help="400-step episodes"),
               population_dir: Optional[Path] = typer.Option(None, "--population", help="play a population's "
                                                             "members instead of uniformly random players"),
               out: Path = typer.Option(Path("runs/bench_data.npz"), help="where the file is written",
                                         callback=WRITABLE_FILE),
               json_out: Optional[Path] = JSON_OUT):
    """The trajectory store at scale: size and save / load time of N episodes, beside the size of their
    lossless observations (what storing observations instead of replaying them would cost)."""
    from gamma_coop.benchmarks import data_speed
    agent = member_ids = None
    if population_dir is not None:
        pop = population(str(population_dir))
        layout = pop.layout
        agent, member_ids = pop.agent("all"), [m.id for m in pop.members]
    game(layout, None)
    with working(f"collecting, saving and loading {episodes:,} episodes"):
        r = data_speed.store_roundtrip(layout, episodes, out, agent, member_ids)
    table = Table("episodes", "file", "bytes / episode", "lossless obs instead", "ratio", "collect s", "save s",
                  "load s", "stack s", title=f"trajectory store, {layout} "
                  f"({'population ' + str(population_dir) if population_dir else 'uniformly random players'})")
    table.add_row(f"{r['episodes']:,}", f"{r['file_bytes'] / 1e6:.1f} MB", f"{r['bytes_per_episode']:.0f}",
                  f"{r['lossless_obs_bytes'] / 1e9:.1f} GB", f"1/{r['lossless_obs_bytes'] / r['file_bytes']:,.0f}",
                  f"{r['collect_s']:.1f}", f"{r['save_s']:.1f}", f"{r['load_s']:.1f}", f"{r['to_sequences_s']:.1f}")
    console.print(table)
    write_json(json_out, r)


@app.command("cooperator")
def bench_cooperator(layout: str = typer.Option("cramped_room", help="layout"),
                     presets: str = typer.Option("quick,paper", help="networks to time: quick, cpu (quick with a "
                                                                    "GRU 64), paper"),
                     partners: str = typer.Option("self-play,population,vae", help="partner kinds to time"),
                     paper_envs: Optional[int] = typer.Option(None, min=1, help="envs for the paper network",
                                                              show_default="4 on a CPU, the paper's 200 on a GPU"),
                     calls: int = typer.Option(1, min=1, help="timed PPO updates per measurement"),
                     seeds: int = typer.Option(1, min=1, help="seeds vmapped in one program, as a Cooperator "
                                                              "stage trains them (gamma run: the preset's seeds)"),
                     stage_steps: Optional[int] = typer.Option(None, min=1, help="env steps per seed of the "
                                                                                 "projected stage",
                                                               show_default="the preset's Cooperator budget"),
                     json_out: Optional[Path] = JSON_OUT):
    """Cooperator-training env steps/s (partner inference + PPO) beside the env alone on the same batch, the
    rollout's share of it, and the projected wall time of a Cooperator stage of that many seeds."""
    import jax

    from gamma_coop.benchmarks.cooperator_speed import PARTNERS, time_cooperator
    from gamma_coop.presets import PRESETS
    preset_list = [s for s in presets.split(",") if s]
    partner_list = [s for s in partners.split(",") if s]
    if set(preset_list) - set(PRESETS) or set(partner_list) - set(PARTNERS):
        fail(f"--presets from {', '.join(PRESETS)}; --partners from {', '.join(PARTNERS)}")
    game(layout, None)
    backend = jax.default_backend()
    envs = {"paper": paper_envs or (4 if backend == "cpu" else 200)}  # others: the preset's own
    records = []
    from gamma_coop.progress import track
    runs = len(preset_list) * len(partner_list)
    with track("cooperator training speed", runs, "runs", console=err_console) as update:
        for preset in preset_list:
            for partner in partner_list:
                records.append(time_cooperator(preset, partner, layout, envs.get(preset), calls, seeds, stage_steps))
                update(f"{preset} / {partner}: {records[-1].steps_per_s:,.0f} steps/s")
    table = Table("network", "partner", "seeds x envs x steps", "devices", "training steps/s", "env alone steps/s",
                  "training / env", "rollout share", "compile s", "projected stage",
                  title=f"Cooperator training on {layout} ({backend}; {calls} timed updates each)")
    for r in records:
        table.add_row(r.net, r.partner, f"{r.seeds} x {r.num_envs} x {r.num_steps}", str(r.devices),
                      f"{r.steps_per_s:,.0f}",
                      f"{r.env_steps_per_s:,.0f}", f"{r.ratio:.2g}", f"{r.rollout_share:.0%}", f"{r.compile_s:.1f}",
                      f"{r.stage_s:,.0f} s ({r.seeds} x {r.stage_steps:,} steps)")
    console.print(table)
    write_json(json_out, [{**dataclasses.asdict(r), "ratio": r.ratio, "backend": backend} for r in records])


@app.command("vae")
def bench_vae_cmd(layout: str = typer.Option("cramped_room", help="layout"),
                  presets: str = typer.Option("quick,paper", help="VAEs to time: quick (gamma run's), paper"),
                  repeats: int = typer.Option(3, min=1, help="timed runs; the best is reported"),
                  calls: int = typer.Option(4, min=1, help="training steps per timed run"),
                  json_out: Optional[Path] = JSON_OUT):
    """VAE training throughput (ELBO forward + backward + AdamW, player-steps/s) and the FLOPs it attains, beside
    a large matmul on the same CPU, and beside the per-step-scan network and replayed windows."""
    import jax

    from gamma_coop.benchmarks.vae_speed import bench_vae, matmul_reach, random_play
    from gamma_coop.presets import PRESETS, run_sizes, vae_config
    preset_list = [s for s in presets.split(",") if s]
    if set(preset_list) - set(PRESETS):
        fail(f"--presets from {', '.join(PRESETS)}")
    game(layout, None)
    seqs = random_play(layout)
    records = [matmul_reach(repeats)]
    epoch_steps = {}
    from gamma_coop.progress import track
    with track("VAE training speed", len(preset_list), "VAEs", console=err_console) as update:
        for preset in preset_list:
            cfg = vae_config(preset, layout, run_sizes(preset)["vae_width"])
            sizes = run_sizes(preset)
            # one epoch: the training share of the dataset, both players of every trajectory, 400 steps each
            epoch_steps[preset] = (1 - cfg.val_fraction) * sizes["dataset_episodes"] * 2 * 400
            records += bench_vae(preset, cfg, layout, seqs, repeats=repeats, calls=calls)
            update(f"{preset}: {records[-3].player_steps_per_s:,.0f} player-steps/s")
    reach = records[0].gflops
    table = Table("VAE", "variant", "batch x chunk", "player-steps/s", "MFLOP / player-step", "GFLOP/s",
                  "share of the matmul reach", "one epoch of gamma run's data", "compile s", "page faults / step",
                  title=f"VAE training on {layout} ({jax.default_backend()}); matmul reach {reach:.0f} GFLOP/s")
    for r in records[1:]:
        epoch = epoch_steps[r.preset] / r.player_steps_per_s
        table.add_row(r.preset, r.variant, f"{r.batch} x 100", f"{r.player_steps_per_s:,.0f}",
                      f"{r.mflop_per_player_step:.2f}", f"{r.gflops:.1f}", f"{r.gflops / reach:.0%}",
                      f"{epoch:,.0f} s", f"{r.compile_s:.1f}", f"{r.faults_per_step:,.0f}")
    console.print(table)
    write_json(json_out, [dataclasses.asdict(r) for r in records])
