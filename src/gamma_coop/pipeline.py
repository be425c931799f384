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
import hashlib
import json
import shutil
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import jax
import numpy as np
from rich.console import Console

from gamma_coop.artifacts import atomic_write_bytes, fingerprint, method_slug
from gamma_coop.execution import LocalExecutor, StageTask
from gamma_coop.generative.vae import SCHEDULES
from gamma_coop.presets import (MEP_ENTROPY_ALPHA, comedi_config, cooperator_config, run_sizes,
                                selfplay_config, vae_config)
from gamma_coop.rl.ppo import PPOConfig
from gamma_coop.sources import PartnerSource, population_agent


@dataclasses.dataclass(frozen=True)
class Method:
    family: str                 # "baseline" | "gamma" | "gamma-ha" | "zcond" (the report's grouping)
    partners: str               # "population:fcp|mep|comedi", "bc", "vae:fcp|mep|comedi|human|ha-dft|ha-fft"
    base: Optional[str] = None  # X of "X+GAMMA": the hypothesis X+GAMMA > X

    @property
    def source(self) -> tuple[str, str]:
        """("population" | "bc" | "vae", which): "population:mep" -> ("population", "mep")."""
        kind, _, which = self.partners.partition(":")
        return kind, which

    def population(self, ha_base: str = "fcp") -> Optional[str]:
        """The population whose members (or whose dataset's VAE) it trains with; None for human-data partners.
        GAMMA-HA fine-tunes the VAE of `ha_base`."""
        kind, which = self.source
        if kind == "bc" or which == "human":
            return None
        return ha_base if which.startswith("ha-") else which

    @property
    def needs_human(self) -> bool:
        return self.partners in ("bc", "vae:human", "vae:ha-dft", "vae:ha-fft")

    @property
    def exploits_proxy(self) -> bool:
        """Trained against a model of the human data (PPO-BC, PPO-BC+GAMMA): the paper does not judge these with
        the human proxy, which they "can easily exploit"."""
        return self.partners in ("bc", "vae:human")


METHODS = {
    "FCP": Method("baseline", "population:fcp"),
    "MEP": Method("baseline", "population:mep"),
    "CoMeDi": Method("baseline", "population:comedi"),
    "PPO-BC": Method("baseline", "bc"),
    "FCP+GAMMA": Method("gamma", "vae:fcp", "FCP"),
    "MEP+GAMMA": Method("gamma", "vae:mep", "MEP"),
    "CoMeDi+GAMMA": Method("gamma", "vae:comedi", "CoMeDi"),
    "PPO-BC+GAMMA": Method("gamma", "vae:human", "PPO-BC"),
    "GAMMA-HA-DFT": Method("gamma-ha", "vae:ha-dft"),
    "GAMMA-HA-FFT": Method("gamma-ha", "vae:ha-fft"),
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
    mep_members: int                     # the last `mep_heldout` of them are evaluation partners
    mep_heldout: int
    comedi_conventions: int              # the last `comedi_heldout` of them are evaluation partners
    comedi_heldout: int
    population_steps: Optional[int]      # per self-play run (None: the preset's)
    dataset_episodes: int                # among the training members (plus a quarter among the held-out ones)
    vae_epochs: Optional[int]            # None: the preset's
    vae_width: Optional[int]             # quick VAE's dense / GRU width (None: the preset's)
    vae_schedule: str                    # band (ours) | official (beta linear, best likelihood under the target)
    finetune_epochs: int
    eval_episodes: int                   # per seat, per seed, per evaluation partner (final parameters)
    curve_points: int
    layout: str = "cramped_room"
    preset: str = "quick"
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0                        # the base seed: every population, dataset, VAE and Cooperator draws from it
    proxy_seed: int = 0                  # the BC fits of the human data (bc_train, the proxy bc_test): fixed across
                                         # base seeds, as the human data is
    bc_epochs: int = 100                 # at most (early stopping)
    cooperator_steps: Optional[int] = None  # None: the preset's
    warmup_steps: Optional[int] = None   # PPO-BC's self-play warm-up (None: a fifth of the Cooperator's steps)
    mep_prioritised: bool = False        # MEP's prioritised partner sampling (else uniform, as most reimplementations)
    curve_episodes: int = 8              # the same at each learning-curve point
    ha_base: Optional[str] = None        # the VAE GAMMA-HA fine-tunes: fcp | mep (None: mep when MEP runs, else fcp)
    gamma_sampler: str = "prior"         # X+GAMMA's z: prior (N(0, I), the paper's) | aggregate (N(mean, cov) of the
                                         # encoder means on the training chunks)
    coverage: bool = True                # measure the VAEs' novelty (gamma_coop.evaluation.coverage)
    coverage_episodes: int = 200         # per set of the novelty measures
    ppo_envs: Optional[int] = None       # parallel envs of every PPO run (None: the preset's; fewer: tests, smoke runs)

    @classmethod
    def for_preset(cls, preset: str, **overrides) -> "RunConfig":
        sizes = run_sizes(preset)
        sizes.update({k: v for k, v in overrides.items() if v is not None})
        cfg = cls(preset=preset, **sizes)
        unknown = [m for m in cfg.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {', '.join(unknown)}; choose from {', '.join(METHODS)}")
        if cfg.ha_base not in (None, "fcp", "mep"):
            raise ValueError(f"ha_base must be fcp or mep, not {cfg.ha_base!r}")
        if cfg.vae_schedule not in SCHEDULES:
            raise ValueError(f"vae_schedule must be one of {', '.join(SCHEDULES)}, not {cfg.vae_schedule!r}")
        if cfg.gamma_sampler not in ("prior", "aggregate"):
            raise ValueError(f"gamma_sampler must be prior or aggregate, not {cfg.gamma_sampler!r}")
        return cfg

    def sized(self, ppo: PPOConfig) -> PPOConfig:
        """A PPO configuration of the preset with this run's `ppo_envs`."""
        return ppo if self.ppo_envs is None else dataclasses.replace(ppo, num_envs=self.ppo_envs)

    @property
    def human_adaptation_base(self) -> str:
        """The official scripts fine-tune the MEP VAE; without MEP in the run, the FCP one."""
        uses_mep = any(METHODS[m].population() == "mep" for m in self.methods)
        return self.ha_base or ("mep" if uses_mep else "fcp")


class PipelineError(Exception):
    """A stage cannot run as asked (changed configuration, unfinished stage without --resume, missing data)."""


def stage_seed(seed: int, stream: str) -> int:
    """The seed of one random stream of a run: a 31-bit hash of (seed, stream name). Every population, dataset,
    VAE, fine-tuning, BC fit and novelty measure draws from its own stream (named after its stage), so that e.g.
    MEP member i does not start from FCP seed i's parameters. Two streams are shared on purpose: "cooperator"
    (seed i of every method starts from the same parameters and env noise) and "evaluation" (every method meets
    each partner in the same episodes), common random numbers that make the methods' differences paired."""
    digest = hashlib.sha256(f"{int(seed)}/{stream}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


class Stages:
    """One run's stages: each is kept when its record matches, else handed to the executor (which runs it now, or
    as a Ray task after the stages it reads); `absorb` reads the records of those it ran, once they have finished."""

    def __init__(self, out: Path, resume: bool, console: Console, executor=None, label: str = ""):
        self.out, self.resume, self.console = out, resume, console
        self.executor = executor or LocalExecutor(console)
        self.label = label                    # the layout's name in a grid, shown before each stage
        self.records: dict[str, dict] = {}
        self.fingerprints: dict[str, str] = {}
        self.submitted: dict[str, Path] = {}  # name -> record path, not yet absorbed
        self.count = 0

    def run(self, name: str, path: Path, config: dict, build: Callable[[Path, bool, Console], None],
            resumable: bool = True, derived: bool = False, deps: tuple[str, ...] = ()) -> Path:
        """derived: a cheap product of other stages (the figures), rebuilt when they change instead of refused.
        deps: the stages whose artifacts it reads."""
        record_path = self._record_path(name)
        fp = fingerprint(config)
        self.fingerprints[name] = fp
        self.count += 1
        if record_path.exists():
            record = json.loads(record_path.read_text())
            if record["fingerprint"] != fp and derived:
                record_path.unlink()
                shutil.rmtree(path, ignore_errors=True)
            elif record["fingerprint"] != fp and record["path"] != str(path):
                raise PipelineError(f"stage {name}: {path} was made at {record['path']}, and its configuration names "
                                    f"the artifacts it read by that path; finish this run where it was made, or "
                                    f"delete {path} and {record_path} to redo the stage here")
            elif record["fingerprint"] != fp:
                raise PipelineError(f"stage {name}: {path} was made with another configuration; use another --out "
                                    f"or delete {path} and {record_path}")
            else:
                self.console.print(f"[dim]({self.count}) {self.label}{name}: done before ({record['wall_s']:.0f} s), "
                                   f"kept[/]")
                self.records[name] = {**record, "cached": True}
                return path
        if path.exists() and derived:
            shutil.rmtree(path)
        elif path.exists() and not self.resume:
            raise PipelineError(f"stage {name}: {path} holds an unfinished run; pass --resume to continue it")
        self.executor.submit(StageTask(f"({self.count}) {self.label}{name}", path, record_path, fp, config, build,
                                       resumable, tuple(self._record_path(d) for d in deps)))
        self.submitted[name] = record_path
        return path

    def absorb(self) -> None:
        """After the executor's `wait`: the records of the stages run since the last call."""
        for name, record_path in self.submitted.items():
            self.records[name] = {**json.loads(record_path.read_text()), "cached": False}
        self.submitted = {}

    def fp(self, name: str) -> str:
        return self.fingerprints[name]

    def _record_path(self, name: str) -> Path:
        return self.out / "stages" / f"{name}.json"


def run_experiment(cfg: RunConfig, out: Path, resume: bool = False, console: Optional[Console] = None,
                   executor=None) -> tuple[dict, Path]:
    """`gamma run`: every stage, then OUT/results.json and the report; returns (results, report.html)."""
    results = run_experiments([(cfg, Path(out))], resume=resume, console=console, executor=executor)[0]
    return results, Path(out) / "report" / "report.html"


def run_experiments(runs: Sequence[tuple[RunConfig, Path]], resume: bool = False, console: Optional[Console] = None,
                    executor=None) -> list[dict]:
    """Several runs (a grid's layouts) on one executor, each writing OUT/results.json and its report. Every stage
    of every run is submitted before the first wait, so a parallel executor runs independent stages and layouts
    together; in this process they run in the order submitted."""
    from gamma_coop.evaluation.report import write_report
    start = time.perf_counter()
    documents = run_pipelines(runs, resume=resume, console=console, executor=executor)
    for results, (_, out) in zip(documents, runs):
        results["wall_s"] = time.perf_counter() - start
        atomic_write_bytes(out / "results.json", json.dumps(results, indent=1).encode())
        write_report(results, out / "report")
    return documents


def run_pipeline(cfg: RunConfig, out: Path, resume: bool = False, console: Optional[Console] = None,
                 executor=None) -> dict:
    """Run (or finish) every stage; returns the results document the report is made from."""
    return run_pipelines([(cfg, Path(out))], resume=resume, console=console, executor=executor)[0]


def run_pipelines(runs: Sequence[tuple[RunConfig, Path]], resume: bool = False, console: Optional[Console] = None,
                  executor=None) -> list[dict]:
    console = console or Console(stderr=True)
    executor = executor or LocalExecutor(console)
    labelled = len(runs) > 1
    plans = [_submit(cfg, Stages(out, resume, console, executor, f"{cfg.layout}/" if labelled else ""))
             for cfg, out in runs]
    executor.wait()
    documents = []
    for plan in plans:
        plan.stages.absorb()
        documents.append(_collect(plan))
    figures = [_figures_stage(plan, results) for plan, results in zip(plans, documents)]
    executor.wait()
    for plan, results, made in zip(plans, documents, figures):
        plan.stages.absorb()
        records = plan.stages.records
        results["figures"] = made
        results["stages"] = {name: r["wall_s"] for name, r in records.items()}
        results["compile_s"] = {name: r.get("compile_s") for name, r in records.items()}  # when each ran
        results["cached_stages"] = [name for name, r in records.items() if r["cached"]]
        results["stage_hosts"] = {name: r.get("host", "?") for name, r in records.items()}
    return documents


@dataclasses.dataclass
class _Plan:
    """One run's stages as submitted: where each artifact will be."""
    cfg: RunConfig
    stages: Stages
    methods: dict[str, Method]
    has_human: bool
    base: str
    pop_dirs: dict[str, Path]
    bc_dirs: dict[str, Path]
    vae_dirs: dict[str, Path]
    evaluators: dict[str, tuple[Path, str]]
    coverage: dict[str, Path]
    cooperators: dict[str, Path]
    evaluations: dict[str, Path]


def _submit(cfg: RunConfig, stages: Stages) -> _Plan:
    """Submit every stage of one run but the figures (which pick the best Cooperator from the results)."""
    console, out = stages.console, stages.out
    out.mkdir(parents=True, exist_ok=True)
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

    base = cfg.human_adaptation_base
    populations = {"fcp"} | {s.population(base) for s in methods.values() if s.population(base)}
    pop_dirs = {p: _population_stage(stages, cfg, out, p) for p in sorted(populations)}
    # bc_test is the human proxy of every run with human data; bc_train only the partner of the methods that train on it
    splits = ("train", "test") if any(s.source[0] == "bc" for s in methods.values()) else ("test",)
    bc_dirs = _bc_stages(stages, cfg, out, splits) if has_human else {}
    needed_vaes = {which for kind, which in (s.source for s in methods.values()) if kind == "vae"}
    vae_dirs, vae_stages = {}, {}
    for source in sorted({base if v.startswith("ha-") else v for v in needed_vaes}):
        data = (_dataset_stage(stages, cfg, out, source, pop_dirs[source]) if source != "human" else None)
        vae_dirs[source], vae_stages[source] = _vae_stage(stages, cfg, out, source, data), f"vae-{source}"
    for mode in ("dft", "fft"):
        if f"ha-{mode}" in needed_vaes:
            vae_dirs[f"ha-{mode}"] = _finetune_stage(stages, cfg, out, mode, base, vae_dirs[base])
            vae_stages[f"ha-{mode}"] = f"vae-{base}-{mode}"

    # evaluation partners: the held-out agents of every population trained, and the human proxy
    with_heldout = [p for p in sorted(pop_dirs, key=lambda p: p != "fcp") if _heldout_members(cfg, p)]
    evaluators = {("heldout" if p == "fcp" else f"heldout_{p}"): (pop_dirs[p], "heldout") for p in with_heldout}
    if has_human:
        evaluators["bc_test"] = (bc_dirs["test"], "all")
    coverage = ({source: _coverage_stage(stages, cfg, out, source, vae_dirs[source], pop_dirs[source], has_human)
                 for source in vae_dirs if source in with_heldout} if cfg.coverage else {})
    cooperators, evaluations = {}, {}
    for name, spec in methods.items():
        cooperators[name] = _cooperator_stage(stages, cfg, out, name, spec, pop_dirs, bc_dirs, vae_dirs, vae_stages,
                                              base)
        evaluations[name] = _evaluation_stage(stages, cfg, name, cooperators[name], evaluators)
    return _Plan(cfg, stages, methods, has_human, base, pop_dirs, bc_dirs, vae_dirs, evaluators, coverage,
                 cooperators, evaluations)


def _collect(plan: _Plan) -> dict:
    """The results document of a run whose stages have finished (all but the figures)."""
    cfg, methods = plan.cfg, plan.methods
    results = {"layout": cfg.layout, "preset": cfg.preset, "base_seed": cfg.seed, "seeds": cfg.seeds,
               "partners": list(plan.evaluators),
               "partner_sources": {name: {"path": str(path), "members": which}
                                   for name, (path, which) in plan.evaluators.items()},
               "proxy": "bc_test" if plan.has_human else None, "methods": {}, "config": dataclasses.asdict(cfg),
               "human_adaptation_base": plan.base if any(s.family == "gamma-ha" for s in methods.values()) else None,
               "vaes": {name: _vae_summary(path) for name, path in plan.vae_dirs.items()}}
    if cfg.coverage:
        results["coverage"] = {source: json.loads(path.read_text()) for source, path in plan.coverage.items()}
    for name, spec in methods.items():
        evaluation = json.loads(plan.evaluations[name].read_text())
        results["methods"][name] = {"family": spec.family, "base": spec.base if spec.base in methods else None,
                                    "exploits_proxy": spec.exploits_proxy,
                                    "final": evaluation["final"], "curve": evaluation["curve"],
                                    "train_s": plan.stages.records[f"cooperator-{method_slug(name)}"]["wall_s"],
                                    "path": str(plan.cooperators[name])}
    return results


# ------------------------------------------------------------------------------------------------ stages
def _heldout_members(cfg: RunConfig, population: str) -> int:
    """How many of a population's members are kept out of training (evaluation partners)."""
    return {"fcp": cfg.heldout, "mep": cfg.mep_heldout, "comedi": cfg.comedi_heldout}[population]


def _vae_summary(path: Path) -> dict:
    """The served model's KL beside its target, and the highest validation KL any epoch reached."""
    import csv

    from gamma_coop.generative.vae import load_vae
    manifest = load_vae(path).manifest
    with open(path / "metrics.csv", newline="") as f:
        history = list(csv.DictReader(f))
    return {"schedule": manifest.get("schedule", "band"), "kl_target": manifest["kl_target"],
            "served": manifest["served"],
            "max_val_kl": max(float(h["val_kl"]) for h in history), "epochs": len(history),
            "trajectories": manifest["data"]["trajectories"], "wall_s": manifest["wall_s"],
            "curve": [{"epoch": int(h["epoch"]), "beta": float(h["beta"]), "val_kl": float(h["val_kl"]),
                       "val_ll": float(h["val_ll"])} for h in history]}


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
    return stages.run(f"population-{method}", out / "populations" / method, job.to_dict(), build)


def _bc_stages(stages: Stages, cfg: RunConfig, out: Path, splits: tuple[str, ...]) -> dict[str, Path]:
    from gamma_coop.data import human
    from gamma_coop.partners.bc import fit_bc
    dirs = {}
    for split in splits:
        seed = stage_seed(cfg.proxy_seed, f"bc-{split}")

        def build(path, resume, console, split=split, seed=seed):
            fit_bc(human.human_trajectories(split, cfg.layout), f"human:{split}", path, seed=seed,
                   max_epochs=cfg.bc_epochs, console=console)
        config = {"layout": cfg.layout, "split": split, "seed": seed, "epochs": cfg.bc_epochs}
        dirs[split] = stages.run(f"bc-{split}", out / "bc" / f"bc_{split}", config, build, resumable=False)
    return dirs


def _dataset_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, pop_dir: Path) -> Path:
    from gamma_coop.partners.population import load_population
    from gamma_coop.populations.dataset import write_population_dataset
    seed = stage_seed(cfg.seed, f"dataset-{source}")

    def build(path, resume, console):
        path.mkdir(parents=True)
        write_population_dataset(load_population(pop_dir), path / "trajectories.npz", cfg.dataset_episodes,
                                 cfg.dataset_episodes // 4, seed, console=console)

    config = {"population": stages.fp(f"population-{source}"), "episodes": cfg.dataset_episodes, "seed": seed}
    return stages.run(f"dataset-{source}", out / "data" / source, config, build, resumable=False,
                      deps=(f"population-{source}",)) / "trajectories.npz"


def _vae_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, data: Optional[Path]) -> Path:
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

    upstream = stages.fp(f"dataset-{source}") if data is not None else "human:train"
    return stages.run(f"vae-{source}", out / "vae" / source, {"vae": vae_cfg.to_dict(), "data": upstream}, build,
                      deps=(f"dataset-{source}",) if data is not None else ())


def _finetune_stage(stages: Stages, cfg: RunConfig, out: Path, mode: str, base: str, base_dir: Path) -> Path:
    from gamma_coop.data import human
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.adapt import finetune
    from gamma_coop.generative.vae import load_vae
    seed = stage_seed(cfg.seed, f"vae-{base}-{mode}")

    def build(path, resume, console):
        finetune(load_vae(base_dir), to_sequences(human.human_trajectories("train", cfg.layout)), mode, path,
                 source="human:train", epochs=cfg.finetune_epochs, seed=seed, resume=resume, console=console)

    config = {"base": stages.fp(f"vae-{base}"), "mode": mode, "epochs": cfg.finetune_epochs, "seed": seed}
    return stages.run(f"vae-{base}-{mode}", out / "vae" / f"{base}-{mode}", config, build, deps=(f"vae-{base}",))


def _coverage_stage(stages: Stages, cfg: RunConfig, out: Path, source: str, vae_dir: Path, pop_dir: Path,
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

    config = {"vae": stages.fp(f"vae-{source}"), "population": stages.fp(f"population-{source}"),
              "humans": "human:test" if has_human else None, "episodes": cfg.coverage_episodes, "seed": seed}
    return stages.run(f"coverage-{source}", path, config, build, resumable=False,
                      deps=(f"vae-{source}", f"population-{source}"))


def _cooperator_stage(stages: Stages, cfg: RunConfig, out: Path, name: str, spec: Method, pop_dirs: dict,
                      bc_dirs: dict, vae_dirs: dict, vae_stages: dict, base: str) -> Path:
    from gamma_coop.cooperator.train import CooperatorJob, train_cooperator
    ppo = cfg.sized(cooperator_config(cfg.preset, cfg.layout, cfg.cooperator_steps))
    kind, which = spec.source
    upstream = {"population": f"population-{which}", "bc": "bc-train", "vae": vae_stages.get(which)}[kind]
    if kind == "population":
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
    return stages.run(f"cooperator-{method_slug(name)}", out / "cooperators" / method_slug(name),
                      {"job": job.to_dict(), "partners": stages.fp(upstream)}, build, deps=(upstream,))


def _evaluation_stage(stages: Stages, cfg: RunConfig, name: str, coop: Path, evaluators: dict) -> Path:
    from gamma_coop.evaluation.cooperators import EVALUATION, evaluate_cooperator
    from gamma_coop.partners.population import load_population
    path = coop / EVALUATION
    seed = stage_seed(cfg.seed, "evaluation")

    def build(path, resume, console):
        partners = {k: load_population(d).agent(which) for k, (d, which) in evaluators.items()}
        result = evaluate_cooperator(coop, partners, episodes=cfg.eval_episodes, curve_episodes=cfg.curve_episodes,
                                     seed=seed, console=console)
        atomic_write_bytes(path, json.dumps(result).encode())

    config = {"cooperator": stages.fp(f"cooperator-{method_slug(name)}"), "episodes": cfg.eval_episodes,
              "curve_episodes": cfg.curve_episodes, "seed": seed,
              "evaluators": {k: [str(d), w] for k, (d, w) in evaluators.items()}}
    readers = {"heldout": "population-fcp", "bc_test": "bc-test"}
    deps = (f"cooperator-{method_slug(name)}",) + tuple(readers.get(k, f"population-{k.removeprefix('heldout_')}")
                                                  for k in evaluators)
    return stages.run(f"evaluation-{method_slug(name)}", path, config, build, resumable=False, deps=deps)


def _figures_stage(plan: _Plan, results: dict) -> dict:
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
    stages.run("figures", figures, config, build, resumable=False, derived=True, deps=tuple(stages.records))
    return {"latent": str(figures / "latent.png") if "fcp" in vae_dirs else None,
            "gif": str(figures / "best_cooperator.gif"), "gif_caption": f"{best} (seed {best_seed}) with {partner}"}
