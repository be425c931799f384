"""The stage builders of `gamma run`: each submits one stage (its configuration, what it reads, how to build it)
and returns where its artifact will be."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import jax
import numpy as np

from gamma_coop.artifacts import atomic_write_bytes, method_slug
from gamma_coop.experiment.config import RunConfig
from gamma_coop.experiment.methods import Method
from gamma_coop.experiment.stages import StageId, Stages, stage_seed
from gamma_coop.presets import MEP_ENTROPY_ALPHA, comedi_config, cooperator_config, selfplay_config, vae_config
from gamma_coop.sources import PartnerSource, population_agent

if TYPE_CHECKING:
    from gamma_coop.experiment.plan import Plan


def population_stage(stages: Stages, cfg: RunConfig, out: Path, method: str) -> Path:
    from gamma_coop.populations.comedi import ComediJob, train_comedi
    from gamma_coop.populations.selfplay import PopulationJob, train_population
    if method == "comedi":
        ppo = cfg.sized(comedi_config(cfg.preset, cfg.layout, cfg.population_steps))
        job = ComediJob(cfg.layout, ppo, stage_seed(cfg.seed, "population-comedi"), cfg.comedi_conventions,
                        cfg.comedi_heldout)
        build = lambda path, resume, console: train_comedi(job, path, resume=resume, console=console)
    else:
        runs, heldout = (cfg.fcp_seeds, cfg.heldout) if method == "fcp" else (cfg.mep_members, cfg.mep_heldout)
        ppo = cfg.sized(selfplay_config(cfg.preset, cfg.layout, cfg.population_steps))
        job = PopulationJob(method, cfg.layout, ppo, stage_seed(cfg.seed, f"population-{method}"), runs, heldout,
                            ("init", "mid", "final"),
                            entropy_alpha=MEP_ENTROPY_ALPHA if method == "mep" else 0.0)
        build = lambda path, resume, console: train_population(job, path, resume=resume, console=console)
    return stages.run(StageId("population", method), out / "populations" / method, job.to_dict(), build)


def bc_stages(stages: Stages, cfg: RunConfig, out: Path, splits: tuple[str, ...]) -> dict[str, Path]:
    from gamma_coop.data import human
    from gamma_coop.partners.bc import fit_bc
    dirs = {}
    for split in splits:
        seed = stage_seed(cfg.proxy_seed, f"bc-{split}")

        def build(path, resume, console, split=split, seed=seed):
            fit_bc(human.human_trajectories(split, cfg.layout), f"human:{split}", path, seed=seed,
                   max_epochs=cfg.bc_epochs, console=console)
        config = {"layout": cfg.layout, "split": split, "seed": seed, "epochs": cfg.bc_epochs}
        dirs[split] = stages.run(StageId("bc", split), out / "bc" / f"bc_{split}", config, build, resumable=False)
    return dirs


def dataset_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, pop_dir: Path) -> Path:
    from gamma_coop.partners.population import load_population
    from gamma_coop.populations.dataset import write_population_dataset
    seed = stage_seed(cfg.seed, f"dataset-{source}")

    def build(path, resume, console):
        path.mkdir(parents=True)
        write_population_dataset(load_population(pop_dir), path / "trajectories.npz", cfg.dataset_episodes,
                                 cfg.dataset_episodes // 4, seed, console=console)

    config = {"population": stages.fp(StageId("population", source)), "episodes": cfg.dataset_episodes, "seed": seed}
    return stages.run(StageId("dataset", source), out / "data" / source, config, build, resumable=False,
                      deps=(StageId("population", source),)) / "trajectories.npz"


def vae_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, data: Optional[Path]) -> Path:
    from gamma_coop.data import human, load_trajectories
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.vae import train_vae
    vae_cfg = vae_config(cfg.preset, cfg.layout, cfg.vae_width, epochs=cfg.vae_epochs, schedule=cfg.vae_schedule,
                         seed=stage_seed(cfg.seed, f"vae-{source}"), population=source)

    def build(path, resume, console):
        if data is None:
            trajectories, spec = human.human_trajectories("train", cfg.layout), "human:train"
        else:
            trajectories = [t for t in load_trajectories(data) if t.meta.get("split") != "heldout"]
            spec = str(data)
        train_vae(to_sequences(trajectories), vae_cfg, path, source=spec, resume=resume, console=console)

    upstream = stages.fp(StageId("dataset", source)) if data is not None else "human:train"
    return stages.run(StageId("vae", source), out / "vae" / source, {"vae": vae_cfg.to_dict(), "data": upstream},
                      build, deps=(StageId("dataset", source),) if data is not None else ())


def finetune_stage(stages: Stages, cfg: RunConfig, out: Path, mode: str, base: str, base_dir: Path) -> Path:
    from gamma_coop.data import human
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.adapt import finetune
    from gamma_coop.generative.vae import load_vae
    seed = stage_seed(cfg.seed, f"vae-{base}-{mode}")

    def build(path, resume, console):
        finetune(load_vae(base_dir), to_sequences(human.human_trajectories("train", cfg.layout)), mode, path,
                 source="human:train", epochs=cfg.finetune_epochs, seed=seed, resume=resume, console=console)

    config = {"base": stages.fp(StageId("vae", base)), "mode": mode, "epochs": cfg.finetune_epochs, "seed": seed}
    return stages.run(StageId("vae", f"{base}-{mode}"), out / "vae" / f"{base}-{mode}", config, build,
                      deps=(StageId("vae", base),))


def coverage_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, vae_dir: Path, pop_dir: Path,
                    has_human: bool) -> Path:
    from gamma_coop.data import human
    from gamma_coop.evaluation.coverage import measure_coverage
    from gamma_coop.generative.vae import load_vae
    from gamma_coop.partners.population import load_population
    path = out / "coverage" / f"{source}.json"
    seed = stage_seed(cfg.seed, f"coverage-{source}")

    def build(path, resume, console):
        humans = human.human_trajectories("test", cfg.layout) if has_human else None
        result = measure_coverage(load_vae(vae_dir), load_population(pop_dir), humans,
                                  episodes=cfg.coverage_episodes, seed=seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, json.dumps(result).encode())

    config = {"vae": stages.fp(StageId("vae", source)), "population": stages.fp(StageId("population", source)),
              "humans": "human:test" if has_human else None, "episodes": cfg.coverage_episodes, "seed": seed}
    return stages.run(StageId("coverage", source), path, config, build, resumable=False,
                      deps=(StageId("vae", source), StageId("population", source)))


def cooperator_stage(stages: Stages, cfg: RunConfig, out: Path, name: str, spec: Method, pop_dirs: dict,
                      bc_dirs: dict, vae_dirs: dict, vae_stages: dict, base: str) -> Path:
    from gamma_coop.cooperator.train import CooperatorJob, train_cooperator
    ppo = cfg.sized(cooperator_config(cfg.preset, cfg.layout, cfg.cooperator_steps))
    kind, which = spec.source
    upstream = {"members": StageId("population", which), "bc": StageId("bc", "train"),
                "vae": vae_stages.get(which)}[kind]
    if kind == "members":
        source = PartnerSource("population", str(pop_dirs[which]))
    elif kind == "bc":
        source = PartnerSource("population", str(bc_dirs["train"]))
    else:
        source = PartnerSource("vae", str(vae_dirs[which]), "human" if which.startswith("ha-") else cfg.gamma_sampler)
    job = CooperatorJob(name, cfg.layout, source, ppo, seeds=cfg.seeds, seed=stage_seed(cfg.seed, "cooperator"),
                        warmup_steps=(cfg.warmup_steps if cfg.warmup_steps is not None else ppo.total_steps // 5)
                        if kind == "bc" else 0,
                        prioritised=cfg.mep_prioritised and which == "mep",
                        snapshots=cfg.curve_points,
                        context_vae=str(vae_dirs[which]) if spec.family == "zcond" else None)
    build = lambda path, resume, console: train_cooperator(job, path, resume=resume, console=console)
    return stages.run(StageId.of_method("cooperator", name), out / "cooperators" / method_slug(name),
                      {"job": job.to_dict(), "partners": stages.fp(upstream)}, build, deps=(upstream,))


def evaluation_stage(stages: Stages, cfg: RunConfig, name: str, coop: Path, evaluators: dict) -> Path:
    from gamma_coop.evaluation.cooperators import EVALUATION, evaluate_cooperator
    from gamma_coop.partners.population import load_population
    path = coop / EVALUATION
    seed = stage_seed(cfg.seed, "evaluation")

    def build(path, resume, console):
        partners = {k: load_population(d).agent(which) for k, (d, which, _) in evaluators.items()}
        result = evaluate_cooperator(coop, partners, episodes=cfg.eval_episodes, curve_episodes=cfg.curve_episodes,
                                     seed=seed, console=console)
        atomic_write_bytes(path, json.dumps(result).encode())

    cooperator = StageId.of_method("cooperator", name)
    config = {"cooperator": stages.fp(cooperator), "episodes": cfg.eval_episodes,
              "curve_episodes": cfg.curve_episodes, "seed": seed,
              "evaluators": {k: [str(d), w] for k, (d, w, _) in evaluators.items()}}
    deps = (cooperator, *(reads for _, _, reads in evaluators.values()))
    return stages.run(StageId.of_method("evaluation", name), path, config, build, resumable=False, deps=deps)


def figures_stage(plan: Plan, results: dict) -> dict:
    """The latent picture of the FCP VAE and a GIF of the best Cooperator (by its final score with the human
    proxy, or the held-out agents without one) with that partner."""
    from gamma_coop.data import human
    from gamma_coop.partners.rollout import episode_gif
    from gamma_coop.generative.latent import latent_picture, selfplay_episodes
    from gamma_coop.generative.vae import load_vae
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.partners.population import load_population
    partner = "bc_test" if "bc_test" in results["partners"] else "heldout"
    judged = [m for m, r in results["methods"].items() if not (partner == results["proxy"] and r["exploits_proxy"])]
    best = max(judged or results["methods"], key=lambda m: np.mean(results["methods"][m]["final"][partner]))
    best_seed = int(np.argmax(results["methods"][best]["final"][partner]))
    stages, cfg, vae_dirs, bc_dirs, fcp_dir = plan.stages, plan.cfg, plan.vae_dirs, plan.bc_dirs, plan.pop_dirs["fcp"]
    figures = stages.out / "figures"
    seed = stage_seed(cfg.seed, "figures")

    def build(path, resume, console):
        path.mkdir(parents=True, exist_ok=True)
        if "fcp" in vae_dirs:
            vae = load_vae(vae_dirs["fcp"])
            partners = [(vae, "prior")]
            groups = {}
            if bc_dirs:
                groups = {f"human:{s}": human.human_trajectories(s, cfg.layout) for s in ("train", "test")}
                groups["BC proxy (bc_test) self-play"] = selfplay_episodes(load_population(bc_dirs["test"]), "all",
                                                                           40, seed)
            if results.get("human_adaptation_base") == "fcp" and "ha-dft" in vae_dirs:
                # the human-biased partners: the fine-tuned decoder, z ~ N(z_bar, I)
                partners.append((load_vae(vae_dirs["ha-dft"]), "human"))
            population = load_population(fcp_dir)
            latent_picture(vae, selfplay_episodes(population, "train", 8, seed), groups, population, partners,
                           path / "latent.png", seed=seed)
        coop = load_population(Path(results["methods"][best]["path"]))
        other_dir, which = (bc_dirs["test"], "all") if partner == "bc_test" else (fcp_dir, "heldout")
        env = Overcooked(coop.layout, coop.dynamics, horizon=coop.horizon)
        episode_gif(env, population_agent(coop), load_population(other_dir).agent(which),
                    best_seed, 0, path / "best_cooperator.gif", jax.random.PRNGKey(seed))

    config = {"best": best, "seed": best_seed, "partner": partner,
              "inputs": sorted(r["fingerprint"] for r in stages.records.values())}
    stages.run(StageId("figures"), figures, config, build, resumable=False, derived=True, deps=tuple(stages.records))
    return {"latent": str(figures / "latent.png") if "fcp" in vae_dirs else None,
            "gif": str(figures / "best_cooperator.gif"), "gif_caption": f"{best} (seed {best_seed}) with {partner}"}
