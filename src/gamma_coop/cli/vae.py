"""`gamma vae ...`: GAMMA-HA fine-tuning, how well the VAE predicts behaviour, its partners with a population,
and the latent-space picture."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from gamma_coop.cli.common import (JSON_OUT, RESUME, SEED, WRITABLE_FILE, console, err_console, fail, population,
                                   trajectories, vae, write_json)
from gamma_coop.cli.train import vae_summary

app = typer.Typer(help="The GAMMA VAE: human-adaptive fine-tuning, evaluation, VAE partners, latent space.",
                  no_args_is_help=True)


@app.command("finetune")
def vae_finetune(vae_dir: Path = typer.Option(..., "--vae", help="VAE directory"),
                 human_data: str = typer.Option("human:train", help="human trajectory file, or human:train"),
                 mode: str = typer.Option(..., help="dft (decoder only) | fft (encoder + decoder, larger beta)"),
                 out: Path = typer.Option(..., help="output directory"),
                 beta: float = typer.Option(2.0, min=0.0, help="KL weight while fine-tuning (matters for fft)"),
                 epochs: int = typer.Option(30, min=1), seed: int = SEED, resume: bool = RESUME):
    """GAMMA-HA: fine-tune on human data; adds the samplers N(z_bar, I) and N(z_bar, diag var)."""
    import numpy as np

    from gamma_coop.artifacts import CheckpointError
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.adapt import MODES, finetune
    if mode not in MODES:
        fail(f"--mode must be one of {', '.join(MODES)}, not {mode!r}")
    base = vae(vae_dir)
    chosen, source = trajectories(human_data, base.layout)
    try:
        tuned = finetune(base, to_sequences(chosen), mode, out, source=source, beta=beta, epochs=epochs, seed=seed,
                         resume=resume, console=err_console)
    except (CheckpointError, ValueError) as err:
        fail(str(err))
    vae_summary(tuned, tuned.manifest["wall_s"])
    z_bar = np.asarray(tuned.manifest["samplers"]["human"]["mean"])
    console.print(f"z_bar from {tuned.manifest['human_latents']} human chunks: |z_bar| = {np.linalg.norm(z_bar):.2f}; "
                  f"samplers: prior, human (N(z_bar, I)), human_diag")


@app.command("eval")
def vae_eval(vae_dir: Path = typer.Option(..., "--vae", help="VAE directory"),
             data: Optional[str] = typer.Option(None, help="trajectory file or human:train / human:test"),
             split: Optional[str] = typer.Option("heldout", help="meta split to evaluate on ('' = all but "
                                                 "the held-out split)"),
             validation: bool = typer.Option(False, "--validation", help="evaluate on the trajectories the VAE held "
                                             "back for validation (its training data's split; ignores --data / "
                                             "--split)"),
             bc: Optional[Path] = typer.Option(None, help="a BC model to compare per-step accuracy with"),
             samplers: str = typer.Option("", help="also the per-step log-likelihood of the data under z ~ these "
                                          "samplers (comma-separated: prior, aggregate, human, human_diag)"),
             samples: int = typer.Option(32, min=1, help="z samples per chunk for the sampler likelihoods"),
             seed: int = SEED):
    """How well the VAE predicts held-out behaviour: ELBO terms, action accuracy (posterior, online, prior z),
    beside a BC model; optionally the data's likelihood under latent samplers (GAMMA-HA's z_bar)."""
    from gamma_coop.evaluation.vae_checks import vae_accuracy
    model = vae(vae_dir)
    if validation:
        chosen = model.manifest.get("data_selection")
        if chosen is None:
            fail(f"{vae_dir}: its manifest does not say which data it was trained on")
        selected, source = trajectories(chosen["spec"], chosen["layout"], chosen["split"])
        selected = [selected[i] for i in model.manifest["data"]["val_rows"]]
        source = f"{source}, the VAE's validation trajectories"
    elif data is None:
        fail("give --data (or --validation)")
    else:
        selected, source = trajectories(data, model.layout, split or None)
    try:
        r = vae_accuracy(model, selected, source, population(str(bc)) if bc else None,
                         tuple(s for s in samplers.split(",") if s), samples, seed)
    except ValueError as err:
        fail(str(err))
    table = Table("model", "z", "scored steps", "accuracy", title=f"{vae_dir} on {source} ({r['trajectories']} "
                  f"trajectories, ELBO terms: ll/step {r['vae_ll']:.3f}, KL/chunk {r['vae_kl']:.1f})")
    for mode, z in (("posterior", "mean of q(z | chunk)"), ("online", "mean of q(z | first half)"), ("prior", "0")):
        table.add_row("VAE", z, "second halves" if mode == "online" else "all", f"{r[f'vae_accuracy_{mode}']:.3f}")
    if bc is not None:
        for key, steps in (("bc_accuracy", "all"), ("bc_accuracy_second_half", "second halves")):
            table.add_row(f"BC {bc}", "-", steps, f"{r[key]:.3f}")
    console.print(table)
    for key in [k for k in r if k.startswith("marginal_ll_")]:
        console.print(f"log-likelihood per step of {source} under z ~ {key.removeprefix('marginal_ll_')}: "
                      f"{r[key]:.4f} ({samples} samples per chunk)")
    console.print_json(json.dumps(r))


@app.command("play")
def vae_play(vae_dir: Path = typer.Option(..., "--vae", help="VAE directory"),
             population_dir: Path = typer.Option(..., "--population",
                                                 help="population whose training members the VAE partners meet"),
             sampler: str = typer.Option("prior", help="latent sampler: prior | aggregate | human | human_diag"),
             episodes: int = typer.Option(8, min=2, help="episodes per member and seat (and per member pair)"),
             temperature: float = typer.Option(1.0, min=1e-3), seed: int = SEED):
    """Are VAE partners competent? Their returns with the population's members beside the members' own cross-play
    (whether they reach behaviour the members do not: `gamma vae coverage`)."""
    from gamma_coop.evaluation.vae_checks import vae_with_population
    model = vae(vae_dir)
    pop = population(str(population_dir))
    try:
        r = vae_with_population(model, pop, sampler, episodes, temperature, seed)
    except ValueError as err:
        fail(str(err))
    table = Table("partner", "return with the members",
                  title=f"VAE partners (z ~ {sampler}, temperature {temperature}) with {r['members']} training "
                        f"members of {pop.path} on {pop.layout}")
    table.add_row("members (cross-play, all ordered pairs)", f"{r['member_return']:.1f}")
    table.add_row(f"VAE, a new z every episode ({r['vae_episodes']} episodes)",
                  f"{r['vae_return']:.1f} +- {r['vae_return_se']:.1f}")
    console.print(table)
    ratio = r["vae_return"] / r["member_return"] if r["member_return"] > 0 else float("nan")
    console.print(f"competence: VAE / population cross-play = {ratio:.2f}")


@app.command("coverage")
def vae_coverage(vae_dir: Path = typer.Option(..., "--vae", help="VAE directory"),
                 population_dir: Path = typer.Option(..., "--population",
                                                     help="the population the VAE was trained on (with held-out "
                                                          "members)"),
                 human: Optional[str] = typer.Option(None, help="human reference data too, e.g. human:test"),
                 episodes: int = typer.Option(200, min=10, help="episodes per set"),
                 seed: int = SEED, json_out: Optional[Path] = JSON_OUT):
    """Novelty: do VAE partners cover behaviour of partners the VAE never saw (held-out members, humans) better
    than the training population does? k-NN recall / precision, nearest-neighbour distance, likelihood."""
    from gamma_coop.evaluation.coverage import measure_coverage
    model = vae(vae_dir)
    pop = population(str(population_dir))
    humans = trajectories(human, model.layout)[0] if human else None
    try:
        result = measure_coverage(model, pop, humans, episodes=episodes, seed=seed)
    except ValueError as err:
        fail(str(err))
    console.print(coverage_table(result, f"{model.layout}: VAE {vae_dir} vs population {pop.path}"))
    write_json(json_out, result)


def coverage_table(result: dict, title: str) -> Table:
    from gamma_coop.evaluation.coverage import TABLE_HEADERS, table_rows
    table = Table(*TABLE_HEADERS, title=title)
    for cells, _ in table_rows(result):
        table.add_row(*cells)
    return table


@app.command("latent-plot")
def vae_latent_plot(vae_dir: Path = typer.Option(..., "--vae", help="VAE directory"),
                    data: str = typer.Option(..., help="population trajectory file (gamma data collect)"),
                    human_data: str = typer.Option("human:train,human:test", help="comma-separated human data"),
                    population_dir: Optional[Path] = typer.Option(None, "--population", help="population to pair "
                                                                  "VAE partners with",
                                                                  show_default="the one in --data"),
                    samplers: str = typer.Option("prior", help="VAE samplers to draw partners from, comma-separated"),
                    per_source: int = typer.Option(40, min=2, help="chunks per member / human split / sampler"),
                    out: Path = typer.Option(Path("runs/latent.png"), help="PNG to write", callback=WRITABLE_FILE),
                    seed: int = SEED):
    """t-SNE of encoder means: population members, humans, and VAE-sampled partners (the paper's Figure 1)."""
    from gamma_coop.generative.latent import latent_picture
    model = vae(vae_dir)
    selected, _ = trajectories(data, model.layout, None)
    humans = {spec: trajectories(spec, model.layout)[0] for spec in human_data.split(",") if spec}
    pop = population(str(population_dir or selected[0].meta["source"].partition(":")[2]))
    try:
        png, groups = latent_picture(model, selected, humans, pop, [(model, s) for s in samplers.split(",") if s],
                                     out, per_source=per_source, seed=seed)
    except ValueError as err:
        fail(str(err))
    console.print(f"wrote {png}: {len(groups)} chunks from " + ", ".join(
        f"{g} ({groups.count(g)})" for g in dict.fromkeys(groups)))
