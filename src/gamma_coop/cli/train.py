"""`gamma train ...`: populations (self-play, FCP, MEP, CoMeDi), BC models, the VAE and Cooperators."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from gamma_coop.cli.common import (DATA, LAYOUT, MAX_STEPS, PRESET, RESUME, SEED, STEPS, check_preset, console,
                                   err_console, fail, game, note_rounded_steps, trajectories)

app = typer.Typer(help="Train partners: populations (self-play, FCP, MEP, CoMeDi), BC models, the VAE, Cooperators.",
                  no_args_is_help=True)


def _population_summary(pop, wall_s: float) -> None:
    table = Table("member", "checkpoint", "env steps", "self-play return", "held out",
                  title=f"{pop.method} population on {pop.layout} ({pop.dynamics} dynamics): {pop.path}")
    for m in pop.members:
        table.add_row(m.id, m.checkpoint, f"{m.env_steps:,}", f"{m.train_return:.1f}", "yes" if m.heldout else "")
    console.print(table)
    console.print(f"[bold]done in {wall_s:.0f} s[/]; load it with gamma_coop.partners.population.load_population"
                  f"({str(pop.path)!r}); cross-play: gamma eval crossplay {pop.path}")


def _train(train, job, out: Path, resume: bool):
    """Run a population trainer; a refused or broken run is one error line."""
    from gamma_coop.artifacts import CheckpointError
    note_rounded_steps(job.ppo)
    start = time.perf_counter()
    try:
        pop = train(job, out, resume=resume, console=err_console)
    except (CheckpointError, ValueError) as err:
        fail(str(err))
    _population_summary(pop[0] if isinstance(pop, tuple) else pop, time.perf_counter() - start)


def _population(method: str, layout: str, preset: str, seed: int, out: Path, resume: bool, runs: int,
                heldout: int, steps: Optional[int], alpha: float = 0.0) -> None:
    from gamma_coop.populations.selfplay import PopulationJob, train_population
    from gamma_coop.presets import selfplay_config
    check_preset(preset)
    game(layout)
    checkpoints = ("init", "mid", "final") if method in ("fcp", "mep") else ("final",)
    job = PopulationJob(method, layout, selfplay_config(preset, layout, steps), seed, runs, heldout, checkpoints,
                        entropy_alpha=alpha)
    _train(train_population, job, out, resume)


def _size(preset: str, name: str) -> int:
    from gamma_coop.presets import population_sizes
    check_preset(preset)
    return population_sizes(preset)[name]


@app.command("selfplay")
def train_selfplay(layout: str = LAYOUT, preset: str = PRESET, seed: int = SEED,
                   out: Path = typer.Option(Path("runs/selfplay"), help="output directory"), resume: bool = RESUME,
                   seeds: int = typer.Option(1, min=1, help="independent seeds, trained together"),
                   steps: Optional[int] = STEPS):
    """Self-play PPO (both seats one policy); the final policy of each seed becomes a member."""
    _population("selfplay", layout, preset, seed, out, resume, seeds, 0, steps)


@app.command("fcp")
def train_fcp(layout: str = LAYOUT, preset: str = PRESET, seed: int = SEED,
              out: Path = typer.Option(Path("runs/fcp"), help="output directory"), resume: bool = RESUME,
              seeds: Optional[int] = typer.Option(None, min=2, help="seeds",
                                                  show_default="the preset's, 4 quick, 10 paper"),
              heldout: Optional[int] = typer.Option(None, min=0, help="seeds held out as evaluation partners",
                                                    show_default="1 quick, 2 paper"),
              steps: Optional[int] = STEPS):
    """FCP: self-play seeds, each kept at init / mid / final; some seeds held out for evaluation."""
    _population("fcp", layout, preset, seed, out, resume, seeds or _size(preset, "fcp_seeds"),
                heldout if heldout is not None else _size(preset, "heldout"), steps)


@app.command("mep")
def train_mep(layout: str = LAYOUT, preset: str = PRESET, seed: int = SEED,
              members: Optional[int] = typer.Option(None, min=2, help="members", show_default="4 quick, 10 paper"),
              heldout: Optional[int] = typer.Option(None, min=0, help="members held out as evaluation partners",
                                                    show_default="1 quick, 2 paper"),
              alpha: Optional[float] = typer.Option(None, min=0.0, help="population-entropy bonus weight",
                                                    show_default="the paper's 0.01"),
              steps: Optional[int] = STEPS, out: Path = typer.Option(Path("runs/mep"), help="output directory"),
              resume: bool = RESUME):
    """MEP stage 1: members trained together with the population-entropy bonus, each kept at init / mid / final;
    some members held out for evaluation."""
    from gamma_coop.presets import MEP_ENTROPY_ALPHA
    _population("mep", layout, preset, seed, out, resume, members or _size(preset, "mep_members"),
                heldout if heldout is not None else _size(preset, "mep_heldout"), steps,
                MEP_ENTROPY_ALPHA if alpha is None else alpha)


@app.command("comedi")
def train_comedi_cmd(layout: str = LAYOUT, preset: str = PRESET, seed: int = SEED,
                     out: Path = typer.Option(Path("runs/comedi"), help="output directory"), resume: bool = RESUME,
                     conventions: Optional[int] = typer.Option(None, min=1,
                                                               help="conventions", show_default="4 quick, 10 paper"),
                     heldout: Optional[int] = typer.Option(None, min=0, help="the last conventions, held out as "
                                                           "evaluation partners", show_default="1 quick, 2 paper"),
                     steps: Optional[int] = typer.Option(None, min=1, max=MAX_STEPS, help="env steps per convention"),
                     xp_weight: float = typer.Option(0.25, help="weight of the cross-play minimisation"),
                     mp_weight: float = typer.Option(1.0, help="weight of the mixed-play term")):
    """CoMeDi: conventions one after another, each unlike the earlier ones but able to finish mixed play."""
    from gamma_coop.populations.comedi import ComediJob, train_comedi
    from gamma_coop.presets import comedi_config
    check_preset(preset)
    game(layout)
    job = ComediJob(layout, comedi_config(preset, layout, steps), seed,
                    conventions or _size(preset, "comedi_conventions"),
                    heldout if heldout is not None else _size(preset, "comedi_heldout"), xp_weight, mp_weight)
    _train(train_comedi, job, out, resume)


def _fit_bc(fit, *args, **kwargs):
    from gamma_coop.artifacts import CheckpointError
    try:
        return fit(*args, console=err_console, **kwargs)
    except (CheckpointError, ValueError) as err:
        fail(str(err))


@app.command("bc")
def train_bc_cmd(data: str = DATA, layout: Optional[str] = typer.Option(None, help="only this layout's trajectories"),
                 split: Optional[str] = typer.Option(None, help="only trajectories whose meta split is this",
                                                     show_default="all but the held-out split"),
                 out: Path = typer.Option(Path("runs/bc"), help="output directory (a one-member population)"),
                 max_epochs: int = typer.Option(100, min=1), seed: int = SEED,
                 unstuck_steps: int = typer.Option(3, min=0, help="play-time unstuck rule (0 = off)"),
                 resume: bool = RESUME):
    """Behaviour cloning on any trajectory data: MLP (64, 64) on featurized observations, early stopping."""
    from gamma_coop.partners.bc import fit_bc
    chosen, source = trajectories(data, layout, split)
    start = time.perf_counter()
    r = _fit_bc(fit_bc, chosen, source, out, seed=seed, max_epochs=max_epochs, unstuck_steps=unstuck_steps,
                resume=resume)
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]: {out}  ({len(chosen)} trajectories, "
                  f"{r.train_steps:,} train / {r.val_steps:,} validation steps; best epoch {r.best_epoch + 1} of "
                  f"{len(r.history)}: validation loss {r.val_loss:.3f}, accuracy {r.val_accuracy:.3f})")


@app.command("bc-human")
def train_bc_human(layouts: str = typer.Option("", help="comma-separated layouts",
                                               show_default="the five classic layouts of the 2019 data"),
                   out: Path = typer.Option(Path("runs/bc"), help="writes OUT/LAYOUT/bc_train and bc_test"),
                   episodes: int = typer.Option(50, min=2, help="evaluation episodes per seat order"),
                   seed: int = SEED, resume: bool = RESUME):
    """bc_train (the human train split: a training partner) and bc_test (the test split: the held-out human
    proxy) for each layout, and the return of the two paired over 400 steps."""
    from gamma_coop.partners.bc import PUBLISHED_BC_PROXY, fit_human_proxies
    start = time.perf_counter()
    records = _fit_bc(fit_human_proxies, [s for s in layouts.split(",") if s] or list(PUBLISHED_BC_PROXY), out,
                      episodes=episodes, seed=seed, resume=resume)
    table = Table("layout", "bc_train val acc", "bc_test val acc", "bc_train + bc_test (400 steps)", "published",
                  title="behaviour cloning on the 2019 human data")
    for layout, r in records.items():
        table.add_row(layout, f"{r['bc_train_val_accuracy']:.3f}", f"{r['bc_test_val_accuracy']:.3f}",
                      f"{r['pair_mean']:.1f} +- {r['pair_se']:.1f}",
                      "-" if r["published"] is None else "{}-{}".format(*r["published"]))
    console.print(table)
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]; wrote {out / 'bc_human.json'}")


def vae_summary(vae, wall_s: float) -> None:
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


@app.command("vae")
def train_vae_cmd(data: str = DATA, layout: Optional[str] = typer.Option(None, help="only this layout's trajectories"),
                  split: Optional[str] = typer.Option(None, help="only trajectories whose meta split is this",
                                                      show_default="all but the held-out split"),
                  out: Path = typer.Option(Path("runs/vae"), help="output directory"), preset: str = PRESET,
                  epochs: Optional[int] = typer.Option(None, min=1, help="training epochs",
                                                       show_default="the preset's"),
                  kl_target: Optional[float] = typer.Option(None, help="the KL target whose model is served",
                                                            show_default="32; 7 for forced_coordination's CoMeDi "
                                                                         "data, as the paper"),
                  schedule: str = typer.Option("band", help="band (ours): beta by --beta-schedule, the served "
                                               "model's validation KL in [0.7, 1) x the target; official: beta "
                                               "0.01 -> --beta-end linearly, the best validation likelihood of "
                                               "the epochs under the target"),
                  beta_schedule: Optional[str] = typer.Option(None, help="band's beta: kl: steered to bring "
                                                              "validation KL to the target; linear: 0.01 -> "
                                                              "--beta-end over the epochs",
                                                              show_default="kl; linear with --schedule official"),
                  beta_end: Optional[float] = typer.Option(None, min=0.0, help="the largest KL weight (default 1)"),
                  seed: int = SEED, resume: bool = RESUME):
    """Train the GAMMA VAE (ELBO; beta from 0.01, steered towards the KL target or, --schedule official, linear;
    KL-target model selection) on joint trajectories."""
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.vae import SCHEDULES, train_vae
    from gamma_coop.presets import vae_config
    check_preset(preset)
    if schedule not in SCHEDULES:
        fail(f"--schedule must be one of {', '.join(SCHEDULES)}, not {schedule!r}")
    if schedule == "official" and beta_schedule not in (None, "linear"):
        fail(f"--beta-schedule {beta_schedule} does not go with --schedule official, whose beta is linear")
    chosen, source = trajectories(data, layout, split)
    populations = {t.meta.get("method") for t in chosen}  # the data's population (gamma data collect records it)
    try:
        cfg = vae_config(preset, chosen[0].layout, population=populations.pop() if len(populations) == 1 else None,
                         epochs=epochs, kl_target=kl_target, beta_end=beta_end, seed=seed,
                         beta_schedule=beta_schedule, schedule=schedule)
        vae = train_vae(to_sequences(chosen), cfg, out, source=source, resume=resume, console=err_console,
                        extra={"data_selection": {"spec": data, "layout": layout, "split": split}})
    except (CheckpointError, ValueError) as err:
        fail(str(err))
    vae_summary(vae, vae.manifest["wall_s"])


@app.command("cooperator")
def train_cooperator_cmd(partners: str = typer.Option(..., help="population:DIR (its training members, or a BC "
                                                      "model), zoo:LAYOUT/METHOD or vae:DIR[:SAMPLER] (prior, "
                                                      "aggregate, human, human_diag)"),
                         layout: str = LAYOUT, preset: str = PRESET, seed: int = SEED,
                         seeds: int = typer.Option(1, min=1, help="independent Cooperators, trained together"),
                         steps: Optional[int] = STEPS,
                         envs: Optional[int] = typer.Option(None, min=1, show_default="the preset's",
                                                            help="parallel envs (the paper's 200 need a GPU)"),
                         out: Path = typer.Option(Path("runs/cooperator"), help="output directory"),
                         resume: bool = RESUME,
                         warmup_steps: int = typer.Option(0, min=0, help="self-play warm-up annealed to the partners "
                                                          "over these env steps (PPO-BC)"),
                         prioritised: bool = typer.Option(False, "--prioritised",
                                                          help="MEP's prioritised partner sampling"),
                         zcond_vae: Optional[Path] = typer.Option(None, help="z-conditioned: the VAE whose encoder "
                                                                  "infers the partner's z online"),
                         name: str = typer.Option("cooperator", help="the name results are reported under")):
    """A Cooperator: PPO against a partner source, a partner and seat drawn per episode; one member per seed."""
    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.cooperator.train import CooperatorJob, train_cooperator
    from gamma_coop.presets import cooperator_config
    from gamma_coop.sources import PartnerSource
    check_preset(preset)
    game(layout)
    try:
        ppo = cooperator_config(preset, layout, steps)
        ppo = dataclasses.replace(ppo, num_envs=envs or ppo.num_envs)
        job = CooperatorJob(name, layout, PartnerSource.parse(partners), ppo, seeds=seeds, seed=seed,
                            warmup_steps=warmup_steps, prioritised=prioritised,
                            context_vae=str(zcond_vae) if zcond_vae else None)
        note_rounded_steps(ppo)
        start = time.perf_counter()
        pop, result = train_cooperator(job, out, resume=resume, console=err_console)
    except (CheckpointError, ValueError, FileNotFoundError) as err:
        fail(str(err))
    last = result.history[-1]
    console.print(f"[bold]done in {time.perf_counter() - start:.0f} s[/]: {out} ({seeds} seeds, "
                  f"{last[0]['env_steps']:,} env steps each; training return "
                  + ", ".join(f"{r['return']:.1f}" for r in last) + f"); evaluate: gamma eval --a {out} --b DIR")
