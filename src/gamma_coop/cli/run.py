"""`gamma run`: the paper's whole experiment on one layout, every stage cached and resumable; `gamma grid`: the
same on several layouts, with one combined report."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from gamma_coop.cli.common import LAYOUT, MAX_STEPS, PRESET, SEED, check_preset, console, err_console, fail, game

VAE_SCHEDULE = typer.Option(None, help="band (ours: beta steered, served KL in [0.7, 1) x the target) | official "
                            "(beta 0.01 -> 1 linear, the best validation likelihood under the target)",
                            show_default="band quick, official paper")
GAMMA_SAMPLER = typer.Option("prior", help="X+GAMMA's z: prior (N(0, I), the paper's) | aggregate (N(mean, cov) of "
                             "the encoder means on the training chunks)")


def register(root: typer.Typer) -> None:
    root.command("run")(run_cmd)
    root.command("grid")(grid_cmd)
    root.command("replicate")(replicate_cmd)


def parse_methods(spec: str, named: dict[str, tuple[str, ...]]) -> tuple[str, ...]:
    """A comma-separated method list, or one of the `named` lists ('default', 'all', ...)."""
    return named.get(spec.strip()) or tuple(m.strip() for m in spec.split(",") if m.strip())


def run_cmd(layout: str = LAYOUT, preset: str = PRESET,
            methods: str = typer.Option("default", help="comma-separated, 'default' (FCP, FCP+GAMMA, PPO-BC, "
                                        "GAMMA-HA-DFT) or 'all'"),
            seeds: Optional[int] = typer.Option(None, min=1, help="Cooperator seeds per method (3 quick, 5 paper)"),
            seed: int = SEED, out: Path = typer.Option(Path("runs/gamma"), help="output directory"),
            resume: bool = typer.Option(False, "--resume", help="continue stages a killed run left unfinished"),
            cooperator_steps: Optional[int] = typer.Option(None, min=1, max=MAX_STEPS, help="env steps per Cooperator"),
            population_steps: Optional[int] = typer.Option(None, min=1, max=MAX_STEPS,
                                                           help="env steps per self-play run"),
            vae_epochs: Optional[int] = typer.Option(None, min=1, help="VAE epochs"),
            vae_schedule: Optional[str] = VAE_SCHEDULE, gamma_sampler: str = GAMMA_SAMPLER,
            mep_prioritised: bool = typer.Option(False, "--mep-prioritised", help="MEP's prioritised partner sampling"),
            ha_base: Optional[str] = typer.Option(None, help="the VAE GAMMA-HA fine-tunes: fcp | mep",
                                                  show_default="mep when the run trains MEP (the official scripts), "
                                                               "else fcp"),
            coverage: bool = typer.Option(True, help="measure the VAEs' novelty against held-out partners")):
    """The whole experiment on one layout: populations -> datasets -> VAE -> human fine-tuning -> Cooperators ->
    evaluation vs the human proxy and held-out agents -> OUT/report/report.html. Finished stages are kept."""
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.evaluation.report import results_markdown
    from gamma_coop.experiment import DEFAULT_METHODS, METHODS, PipelineError, RunConfig, run_experiment
    from gamma_coop.replicate import compile_summary
    check_preset(preset)
    game(layout)
    chosen = parse_methods(methods, {"default": DEFAULT_METHODS, "all": tuple(METHODS)})
    try:
        cfg = RunConfig.for_preset(preset, layout=layout, methods=chosen, seeds=seeds, seed=seed,
                                   cooperator_steps=cooperator_steps, population_steps=population_steps,
                                   vae_epochs=vae_epochs, vae_schedule=vae_schedule, gamma_sampler=gamma_sampler,
                                   mep_prioritised=mep_prioritised or None, ha_base=ha_base, coverage=coverage)
        results, report = run_experiment(cfg, out, resume=resume, console=err_console)
    except (PipelineError, CheckpointError, ValueError, FileNotFoundError) as err:
        fail(str(err))
    console.print(results_markdown(results))
    cached = results["cached_stages"]
    console.print(f"[bold]done in {results['wall_s']:.0f} s[/] ({len(results['stages'])} stages"
                  + (f", {len(cached)} kept from before" if cached else "") + f"): {report}")
    console.print(compile_summary([results]))  # a second base seed in the same XLA cache compiles little


def grid_cmd(layouts: str = typer.Option("all", help="'all' (the paper's six) or comma-separated names"),
             methods: str = typer.Option("grid", help="comma-separated, or 'grid' (FCP, FCP+GAMMA, MEP, MEP+GAMMA, "
                                         "CoMeDi, CoMeDi+GAMMA, PPO-BC, GAMMA-HA-DFT) or 'all'"),
             seeds: int = typer.Option(5, min=1, help="Cooperator seeds per method"),
             preset: str = PRESET, seed: int = SEED,
             out: Path = typer.Option(Path("runs/grid"), help="output directory (one folder per layout); with "
                                      "Ray, on a file system every worker sees"),
             resume: bool = typer.Option(False, "--resume", help="continue stages a killed run left unfinished"),
             backend: str = typer.Option("local", help="local (stages one after another in this process) | ray "
                                         "(every stage a Ray task; needs the [grid] extra)"),
             address: Optional[str] = typer.Option(None, help="Ray cluster: auto | ray://HOST:PORT",
                                                   show_default="start a local one"),
             cpus_per_stage: float = typer.Option(1.0, min=0.01, help="Ray: CPUs each stage reserves"),
             gpus_per_stage: Optional[float] = typer.Option(None, min=0.0, help="Ray: GPUs each stage reserves",
                                                            show_default="1 at the paper preset, else 0")):
    """The paper's simulated experiment on several layouts: each layout's `gamma run` stages (cached, resumable;
    OUT/LAYOUT is a `gamma run` folder), then OUT/report/report.html with every layout's tables, the normalised
    chart across layouts and on how many layouts each hypothesis holds.

    Examples: gamma grid --layouts cramped_room,coordination_ring --seeds 5 --out runs/grid --resume;
    gamma grid --preset paper --backend ray --address auto --out /shared/grid --resume"""
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.grid import GRID_METHODS, GridConfig, make_executor, parse_layouts, run_grid
    from gamma_coop.experiment import METHODS, PipelineError
    check_preset(preset)
    if backend not in ("local", "ray"):
        fail(f"--backend must be local or ray, not {backend!r}")
    chosen_layouts = parse_layouts(layouts)
    for layout in chosen_layouts:
        game(layout)
    chosen = parse_methods(methods, {"grid": GRID_METHODS, "all": tuple(METHODS)})
    try:
        cfg = GridConfig(layouts=chosen_layouts, methods=chosen, seeds=seeds, preset=preset, seed=seed)
        executor = make_executor(backend, err_console, address, cpus_per_stage,
                                 gpus_per_stage if gpus_per_stage is not None else float(preset == "paper"))
        grid, report = run_grid(cfg, out, resume=resume, console=err_console, executor=executor)
    except (PipelineError, CheckpointError, ValueError, FileNotFoundError) as err:
        fail(str(err))
    console.print(f"[bold]done in {grid['wall_s']:.0f} s[/] ({len(grid['layouts'])} layouts): {report}")


def replicate_cmd(layout: str = LAYOUT, preset: str = PRESET,
                  base_seeds: str = typer.Option("0-7", help="base seeds, as 0-7 or 0,2,5: each redraws the "
                                                 "populations, datasets, VAEs and Cooperators"),
                  methods: str = typer.Option("stage1", help="comma-separated, or 'stage1' (FCP, FCP+GAMMA, "
                                              "GAMMA-HA-DFT)"),
                  hypotheses: Optional[str] = typer.Option(None, help="A>B,..., as FCP+GAMMA>FCP,GAMMA-HA-DFT>FCP",
                                                           show_default="the paper's among the methods"),
                  seeds: Optional[int] = typer.Option(None, min=1, help="Cooperator seeds per base seed"),
                  out: Path = typer.Option(Path("runs/replicate"), help="output directory (OUT/baseB per base seed)"),
                  resume: bool = typer.Option(False, "--resume", help="continue stages a killed run left unfinished"),
                  cooperator_steps: Optional[int] = typer.Option(None, min=1, max=MAX_STEPS,
                                                                 help="env steps per Cooperator"),
                  vae_schedule: Optional[str] = VAE_SCHEDULE, gamma_sampler: str = GAMMA_SAMPLER,
                  coverage: bool = typer.Option(False, help="measure the VAEs' novelty in every base seed"),
                  backend: str = typer.Option("local", help="local (base seeds one after another) | ray"),
                  address: Optional[str] = typer.Option(None, help="Ray cluster: auto | ray://HOST:PORT",
                                                        show_default="start a local one")):
    """The experiment once per base seed (populations, datasets, VAEs and Cooperators redrawn; the human data and
    its BC models fixed), then OUT/report/report.md: per hypothesis and partner the difference d of the two
    methods' means per base seed, its bootstrap 95% CI, one-sided paired t (Holm) and Wilcoxon tests over base
    seeds, and the between- and within-base-seed variances. Finished stages are kept; the report is rewritten
    after each base seed."""
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.grid import make_executor
    from gamma_coop.experiment import PipelineError
    from gamma_coop.replicate import STAGE1_METHODS, ReplicationConfig, parse_base_seeds, parse_hypotheses, \
        run_replication
    check_preset(preset)
    game(layout)
    if backend not in ("local", "ray"):
        fail(f"--backend must be local or ray, not {backend!r}")
    try:
        chosen = parse_methods(methods, {"stage1": STAGE1_METHODS})
        cfg = ReplicationConfig(layout, parse_base_seeds(base_seeds), chosen,
                                parse_hypotheses(hypotheses) if hypotheses else (), preset, seeds,
                                {"cooperator_steps": cooperator_steps, "coverage": coverage, "vae_schedule": vae_schedule,
                                 "gamma_sampler": gamma_sampler})
        executor = make_executor(backend, err_console, address, 1.0, float(preset == "paper"))
        analysis, report = run_replication(cfg, out, resume=resume, console=err_console, executor=executor)
    except (PipelineError, CheckpointError, ValueError, FileNotFoundError) as err:
        fail(str(err))
    console.print(report.with_suffix(".md").read_text() if report.with_suffix(".md").exists() else str(report))
    console.print(f"[bold]done[/] ({len(cfg.base_seeds)} base seeds): {report}")
