"""`gamma run`: the paper's experiment on one layout, end to end, each stage cached.

    populations (FCP always: its held-out seeds are evaluation partners; MEP, CoMeDi when a method needs them)
    -> BC models of the human train / test splits (bc_train: PPO-BC's partner; bc_test: the human proxy)
    -> datasets of the populations -> VAEs (per population; one on human data for PPO-BC+GAMMA)
    -> GAMMA-HA fine-tuning of the FCP VAE (DFT, FFT) -> Cooperators -> evaluation -> report.

Every stage writes its artifact under OUT and then a record OUT/stages/NAME.json holding the fingerprint of its
configuration and of the stages it read. A rerun skips a stage whose record matches; a stage whose record is
missing but whose folder exists was interrupted and continues from its last checkpoint with `--resume`
(populations, VAEs and Cooperators checkpoint after every jitted call / epoch; the short stages start over).
A stage whose configuration changed is refused rather than silently overwritten.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path
from typing import Callable, Optional

import jax
import numpy as np
from rich.console import Console

from gamma_coop.artifacts import atomic_write_bytes, fingerprint
from gamma_coop.presets import (MEP_ENTROPY_ALPHA, comedi_config, cooperator_config, run_sizes, selfplay_config,
                                vae_config)
from gamma_coop.sources import PartnerSource, population_partner


@dataclasses.dataclass(frozen=True)
class Method:
    family: str                 # "baseline" | "gamma" | "gamma-ha" | "zcond" (the report's grouping)
    partners: str               # "population:fcp|mep|comedi", "bc", "vae:fcp|mep|comedi|human|fcp-dft|fcp-fft"
    base: Optional[str] = None  # X of "X+GAMMA": the hypothesis X+GAMMA > X

    @property
    def source(self) -> tuple[str, str]:
        """("population" | "bc" | "vae", which): "population:mep" -> ("population", "mep")."""
        kind, _, which = self.partners.partition(":")
        return kind, which

    @property
    def population(self) -> Optional[str]:
        """The population whose members (or whose dataset's VAE) it trains with; None for human-data partners."""
        kind, which = self.source
        return None if kind == "bc" or which == "human" else vae_origin(which)[0]

    @property
    def needs_human(self) -> bool:
        return self.partners in ("bc", "vae:human", "vae:fcp-dft", "vae:fcp-fft")


def vae_origin(which: str) -> tuple[str, Optional[str]]:
    """A VAE's training data and its fine-tuning on human data, if any: "fcp-dft" -> ("fcp", "dft")."""
    source, _, mode = which.partition("-")
    return source, mode or None


METHODS = {
    "FCP": Method("baseline", "population:fcp"),
    "MEP": Method("baseline", "population:mep"),
    "CoMeDi": Method("baseline", "population:comedi"),
    "PPO-BC": Method("baseline", "bc"),
    "FCP+GAMMA": Method("gamma", "vae:fcp", "FCP"),
    "MEP+GAMMA": Method("gamma", "vae:mep", "MEP"),
    "CoMeDi+GAMMA": Method("gamma", "vae:comedi", "CoMeDi"),
    "PPO-BC+GAMMA": Method("gamma", "vae:human", "PPO-BC"),
    "GAMMA-HA-DFT": Method("gamma-ha", "vae:fcp-dft"),
    "GAMMA-HA-FFT": Method("gamma-ha", "vae:fcp-fft"),
    "FCP+GAMMA-Z": Method("zcond", "vae:fcp"),  # z-conditioned Cooperator, trained with FCP+GAMMA's partners
}
DEFAULT_METHODS = ("FCP", "FCP+GAMMA", "PPO-BC", "GAMMA-HA-DFT")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything `gamma run` decides. `for_preset` fills the sizes (`gamma_coop.presets.run_sizes`); any field
    can be overridden."""
    seeds: int                           # Cooperator seeds per method
    fcp_seeds: int                       # the last `heldout` of them are evaluation partners
    heldout: int
    mep_members: int
    comedi_conventions: int
    population_steps: Optional[int]      # per self-play run (None: the preset's)
    dataset_episodes: int                # among the training members (plus a quarter among the held-out ones)
    vae_epochs: Optional[int]            # None: the preset's
    vae_width: Optional[int]             # quick VAE's dense / GRU width (None: the preset's)
    finetune_epochs: int
    eval_episodes: int                   # per seat, per seed, per evaluation partner (final parameters)
    curve_points: int
    layout: str = "cramped_room"
    preset: str = "quick"
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0
    bc_epochs: int = 100                 # at most (early stopping)
    cooperator_steps: Optional[int] = None  # None: the preset's
    warmup_steps: Optional[int] = None   # PPO-BC's self-play warm-up (None: a fifth of the Cooperator's steps)
    mep_prioritised: bool = False        # MEP's prioritised partner sampling (else uniform, as most reimplementations)
    curve_episodes: int = 8              # the same at each learning-curve point

    @classmethod
    def for_preset(cls, preset: str, **overrides) -> "RunConfig":
        sizes = run_sizes(preset)
        sizes.update({k: v for k, v in overrides.items() if v is not None})
        cfg = cls(preset=preset, **sizes)
        unknown = [m for m in cfg.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {', '.join(unknown)}; choose from {', '.join(METHODS)}")
        return cfg


class PipelineError(Exception):
    """A stage cannot run as asked (changed configuration, unfinished stage without --resume, missing data)."""


class Stages:
    """Runs stages once: record OUT/stages/NAME.json after a stage's artifact is complete."""

    def __init__(self, out: Path, resume: bool, console: Console):
        self.out, self.resume, self.console = out, resume, console
        self.records: dict[str, dict] = {}
        self.count = 0

    def run(self, name: str, path: Path, config: dict, build: Callable[[Path, bool], None],
            resumable: bool = True, derived: bool = False) -> Path:
        """derived: a cheap product of other stages (the figures), rebuilt when they change instead of refused."""
        record_path = self.out / "stages" / f"{name}.json"
        fp = fingerprint(config)
        self.count += 1
        if record_path.exists():
            record = json.loads(record_path.read_text())
            if record["fingerprint"] != fp and derived:
                record_path.unlink()
                shutil.rmtree(path, ignore_errors=True)
            elif record["fingerprint"] != fp:
                raise PipelineError(f"stage {name}: {path} was made with another configuration; use another --out "
                                    f"or delete {path} and {record_path}")
            else:
                self.console.print(f"[dim]({self.count}) {name}: done before ({record['wall_s']:.0f} s), kept[/]")
                self.records[name] = {**record, "cached": True}
                return path
        resume = False
        if path.exists() and derived:
            shutil.rmtree(path)
        elif path.exists():
            if not self.resume:
                raise PipelineError(f"stage {name}: {path} holds an unfinished run; pass --resume to continue it")
            resume = resumable
            if not resumable:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
        self.console.rule(f"({self.count}) {name}")
        start = time.perf_counter()
        build(path, resume)
        record = {"fingerprint": fp, "path": str(path), "wall_s": time.perf_counter() - start, "config": config}
        record_path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(record_path, json.dumps(record, indent=1, default=str).encode())
        self.records[name] = {**record, "cached": False}
        return path

    def fp(self, name: str) -> str:
        return self.records[name]["fingerprint"]


def run_experiment(cfg: RunConfig, out: Path, resume: bool = False,
                   console: Optional[Console] = None) -> tuple[dict, Path]:
    """`gamma run`: every stage, then OUT/results.json and the report; returns (results, report.html)."""
    from gamma_coop.evaluation.report import write_report
    start = time.perf_counter()
    results = run_pipeline(cfg, out, resume=resume, console=console)
    results["wall_s"] = time.perf_counter() - start
    atomic_write_bytes(Path(out) / "results.json", json.dumps(results, indent=1).encode())
    return results, write_report(results, Path(out) / "report")


def run_pipeline(cfg: RunConfig, out: Path, resume: bool = False, console: Optional[Console] = None) -> dict:
    """Run (or finish) every stage; returns the results document the report is made from."""
    console = console or Console(stderr=True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stages = Stages(out, resume, console)
    methods = {m: METHODS[m] for m in cfg.methods}
    has_human = _has_human_data(cfg.layout)
    if not has_human:
        dropped = [m for m, spec in methods.items() if spec.needs_human]
        if dropped:
            console.print(f"[yellow]{cfg.layout} has no 2019 human data: leaving out {', '.join(dropped)} and the "
                          f"human proxy[/]")
        methods = {m: spec for m, spec in methods.items() if not spec.needs_human}
    if not methods:
        raise PipelineError("no method left to run")

    populations = {"fcp"} | {s.population for s in methods.values() if s.population}
    pop_dirs = {p: _population_stage(stages, cfg, out, p) for p in sorted(populations)}
    bc_dirs = _bc_stages(stages, cfg, out) if has_human else {}
    needed_vaes = {which for kind, which in (s.source for s in methods.values()) if kind == "vae"}
    vae_dirs = {}
    for source in sorted({vae_origin(v)[0] for v in needed_vaes}):
        data = (_dataset_stage(stages, cfg, out, source, pop_dirs[source]) if source != "human" else None)
        vae_dirs[source] = _vae_stage(stages, cfg, out, source, data)
    for mode in ("dft", "fft"):
        if f"fcp-{mode}" in needed_vaes:
            vae_dirs[f"fcp-{mode}"] = _finetune_stage(stages, cfg, out, mode, vae_dirs["fcp"])

    evaluators = {"heldout": (pop_dirs["fcp"], "heldout"), **({"bc_test": (bc_dirs["test"], "all")} if has_human
                                                              else {})}
    results = {"layout": cfg.layout, "preset": cfg.preset, "seeds": cfg.seeds, "partners": list(evaluators),
               "methods": {}, "config": dataclasses.asdict(cfg)}
    for name, spec in methods.items():
        coop = _cooperator_stage(stages, cfg, out, name, spec, pop_dirs, bc_dirs, vae_dirs)
        evaluation = _evaluation_stage(stages, cfg, out, name, coop, evaluators)
        results["methods"][name] = {"family": spec.family, "base": spec.base if spec.base in methods else None,
                                    "final": evaluation["final"], "curve": evaluation["curve"],
                                    "train_s": stages.records[f"cooperator-{_slug(name)}"]["wall_s"],
                                    "path": str(coop)}
    results["figures"] = _figures_stage(stages, cfg, out, results, pop_dirs["fcp"], vae_dirs, bc_dirs)
    results["stages"] = {name: r["wall_s"] for name, r in stages.records.items()}
    results["cached_stages"] = [name for name, r in stages.records.items() if r["cached"]]
    return results


# ------------------------------------------------------------------------------------------------ stages
def _slug(name: str) -> str:
    return name.lower().replace("+", "-")


def _has_human_data(layout: str) -> bool:
    from gamma_coop.data import human
    try:
        return bool(human.human_trajectories("train", layout))
    except (FileNotFoundError, ModuleNotFoundError, human.HumanDataError):
        return False


def _population_stage(stages: Stages, cfg: RunConfig, out: Path, method: str) -> Path:
    from gamma_coop.populations.comedi import ComediJob, train_comedi
    from gamma_coop.populations.selfplay import PopulationJob, train_population
    if method == "comedi":
        job = ComediJob(cfg.layout, comedi_config(cfg.preset, cfg.layout, cfg.population_steps), cfg.seed,
                        cfg.comedi_conventions)
        build = lambda path, resume: train_comedi(job, path, resume=resume, console=stages.console)
    else:
        runs, heldout = (cfg.fcp_seeds, cfg.heldout) if method == "fcp" else (cfg.mep_members, 0)
        job = PopulationJob(method, cfg.layout, selfplay_config(cfg.preset, cfg.layout, cfg.population_steps),
                            cfg.seed, runs, heldout, ("init", "mid", "final") if method == "fcp" else ("final",),
                            entropy_alpha=MEP_ENTROPY_ALPHA if method == "mep" else 0.0)
        build = lambda path, resume: train_population(job, path, resume=resume, console=stages.console)
    return stages.run(f"population-{method}", out / "populations" / method, job.to_dict(), build)


def _bc_stages(stages: Stages, cfg: RunConfig, out: Path) -> dict[str, Path]:
    from gamma_coop.data import human
    from gamma_coop.partners.bc import fit_bc
    dirs = {}
    for split in ("train", "test"):
        def build(path, resume, split=split):
            fit_bc(human.human_trajectories(split, cfg.layout), f"human:{split}", path, seed=cfg.seed,
                   max_epochs=cfg.bc_epochs, console=stages.console)
        config = {"layout": cfg.layout, "split": split, "seed": cfg.seed, "epochs": cfg.bc_epochs}
        dirs[split] = stages.run(f"bc-{split}", out / "bc" / f"bc_{split}", config, build, resumable=False)
    return dirs


def _dataset_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, pop_dir: Path) -> Path:
    from gamma_coop.partners.population import load_population
    from gamma_coop.populations.dataset import write_population_dataset

    def build(path, resume):
        path.mkdir(parents=True)
        write_population_dataset(load_population(pop_dir), path / "trajectories.npz", cfg.dataset_episodes,
                                 cfg.dataset_episodes // 4, cfg.seed, console=stages.console)

    config = {"population": stages.fp(f"population-{source}"), "episodes": cfg.dataset_episodes, "seed": cfg.seed}
    return stages.run(f"dataset-{source}", out / "data" / source, config, build, resumable=False) / "trajectories.npz"


def _vae_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, data: Optional[Path]) -> Path:
    from gamma_coop.data import human, load_trajectories
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.vae import train_vae
    vae_cfg = vae_config(cfg.preset, cfg.layout, cfg.vae_width, epochs=cfg.vae_epochs, seed=cfg.seed)

    def build(path, resume):
        if data is None:
            trajectories, spec = human.human_trajectories("train", cfg.layout), "human:train"
        else:
            trajectories = [t for t in load_trajectories(data) if t.meta.get("split") != "heldout"]
            spec = str(data)
        train_vae(to_sequences(trajectories), vae_cfg, path, source=spec, resume=resume, console=stages.console)

    upstream = stages.fp(f"dataset-{source}") if data is not None else "human:train"
    return stages.run(f"vae-{source}", out / "vae" / source, {"vae": vae_cfg.to_dict(), "data": upstream}, build)


def _finetune_stage(stages: Stages, cfg: RunConfig, out: Path, mode: str, base_dir: Path) -> Path:
    from gamma_coop.data import human
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.adapt import finetune
    from gamma_coop.generative.vae import load_vae

    def build(path, resume):
        finetune(load_vae(base_dir), to_sequences(human.human_trajectories("train", cfg.layout)), mode, path,
                 source="human:train", epochs=cfg.finetune_epochs, seed=cfg.seed, resume=resume,
                 console=stages.console)

    config = {"base": stages.fp("vae-fcp"), "mode": mode, "epochs": cfg.finetune_epochs, "seed": cfg.seed}
    return stages.run(f"vae-fcp-{mode}", out / "vae" / f"fcp-{mode}", config, build)


def _cooperator_stage(stages: Stages, cfg: RunConfig, out: Path, name: str, spec: Method, pop_dirs: dict,
                      bc_dirs: dict, vae_dirs: dict) -> Path:
    from gamma_coop.cooperator.train import CooperatorJob, train_cooperator
    ppo = cooperator_config(cfg.preset, cfg.layout)
    if cfg.cooperator_steps is not None:
        ppo = dataclasses.replace(ppo, total_steps=cfg.cooperator_steps)
    kind, which = spec.source
    upstream = {"population": f"population-{which}", "bc": "bc-train", "vae": f"vae-{which}"}[kind]
    if kind == "population":
        source = PartnerSource("population", str(pop_dirs[which]))
    elif kind == "bc":
        source = PartnerSource("population", str(bc_dirs["train"]))
    else:
        source = PartnerSource("vae", str(vae_dirs[which]), "human" if vae_origin(which)[1] else "prior")
    job = CooperatorJob(name, cfg.layout, source, ppo, seeds=cfg.seeds, seed=cfg.seed,
                        warmup_steps=(cfg.warmup_steps if cfg.warmup_steps is not None else ppo.total_steps // 5)
                        if kind == "bc" else 0,
                        prioritised=cfg.mep_prioritised and which == "mep",
                        snapshots=cfg.curve_points,
                        context_vae=str(vae_dirs[which]) if spec.family == "zcond" else None)
    build = lambda path, resume: train_cooperator(job, path, resume=resume, console=stages.console)
    return stages.run(f"cooperator-{_slug(name)}", out / "cooperators" / _slug(name),
                      {"job": job.to_dict(), "partners": stages.fp(upstream)}, build)


def _evaluation_stage(stages: Stages, cfg: RunConfig, out: Path, name: str, coop: Path, evaluators: dict) -> dict:
    from gamma_coop.evaluation.cooperators import EVALUATION, evaluate_cooperator
    from gamma_coop.partners.population import load_population
    path = coop / EVALUATION

    def build(path, resume):
        partners = {k: load_population(d).partner(which) for k, (d, which) in evaluators.items()}
        result = evaluate_cooperator(coop, partners, episodes=cfg.eval_episodes, curve_episodes=cfg.curve_episodes,
                                     seed=cfg.seed, console=stages.console)
        atomic_write_bytes(path, json.dumps(result).encode())

    config = {"cooperator": stages.fp(f"cooperator-{_slug(name)}"), "episodes": cfg.eval_episodes,
              "curve_episodes": cfg.curve_episodes, "seed": cfg.seed,
              "evaluators": {k: [str(d), w] for k, (d, w) in evaluators.items()}}
    stages.run(f"evaluation-{_slug(name)}", path, config, build, resumable=False)
    return json.loads(path.read_text())


def _figures_stage(stages: Stages, cfg: RunConfig, out: Path, results: dict, fcp_dir: Path, vae_dirs: dict,
                   bc_dirs: dict) -> dict:
    """The latent picture of the FCP VAE and a GIF of the best Cooperator (by its final score with the human
    proxy, or the held-out agents without one) with that partner."""
    from gamma_coop.data import human, load_trajectories
    from gamma_coop.partners.rollout import Agent, episode_gif
    from gamma_coop.generative.latent import latent_picture
    from gamma_coop.generative.vae import load_vae
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.partners.population import load_population
    partner = "bc_test" if "bc_test" in results["partners"] else "heldout"
    best = max(results["methods"], key=lambda m: np.mean(results["methods"][m]["final"][partner]))
    best_seed = int(np.argmax(results["methods"][best]["final"][partner]))
    figures = out / "figures"

    def build(path, resume):
        path.mkdir(parents=True, exist_ok=True)
        if "fcp" in vae_dirs:
            vae = load_vae(vae_dirs["fcp"])
            partners = [(vae, "prior")]
            humans = {}
            if bc_dirs:
                humans = {f"human:{s}": human.human_trajectories(s, cfg.layout) for s in ("train", "test")}
            if "fcp-dft" in vae_dirs:  # the human-biased partners: the fine-tuned decoder, z ~ N(z_bar, I)
                partners.append((load_vae(vae_dirs["fcp-dft"]), "human"))
            latent_picture(vae, load_trajectories(out / "data" / "fcp" / "trajectories.npz"), humans,
                           load_population(fcp_dir), partners, path / "latent.png", seed=cfg.seed)
        coop = load_population(Path(results["methods"][best]["path"]))
        other_dir, which = (bc_dirs["test"], "all") if partner == "bc_test" else (fcp_dir, "heldout")
        env = Overcooked(coop.layout, coop.dynamics, horizon=coop.horizon)
        episode_gif(env, Agent(*population_partner(coop)), Agent(*load_population(other_dir).partner(which)),
                    best_seed, 0, path / "best_cooperator.gif", jax.random.PRNGKey(cfg.seed))

    config = {"best": best, "seed": best_seed, "partner": partner,
              "inputs": sorted(r["fingerprint"] for r in stages.records.values())}
    stages.run("figures", figures, config, build, resumable=False, derived=True)
    return {"latent": str(figures / "latent.png") if (figures / "latent.png").exists() else None,
            "gif": str(figures / "best_cooperator.gif"), "gif_caption": f"{best} (seed {best_seed}) with {partner}"}
