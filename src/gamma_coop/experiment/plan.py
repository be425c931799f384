"""`gamma run` as a plan: submit every stage of a run (`builders`), wait for the executor, then collect the
results document and write results.json and the report. Two entry points: `run_experiment` (one run) and
`run_experiments` (several on one executor: a grid's layouts, a replication's base seeds)."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

from rich.console import Console

from gamma_coop.artifacts import atomic_write_bytes
from gamma_coop.execution import LocalExecutor
from gamma_coop.experiment.builders import (bc_stages, cooperator_stage, coverage_stage, dataset_stage,
                                            evaluation_stage, figures_stage, finetune_stage, population_stage,
                                            vae_stage)
from gamma_coop.experiment.config import RunConfig
from gamma_coop.experiment.methods import METHODS, Method
from gamma_coop.experiment.stages import PipelineError, StageId, Stages


def run_experiment(cfg: RunConfig, out: Path, resume: bool = False, console: Optional[Console] = None,
                   executor=None) -> tuple[dict, Path]:
    """`gamma run`: every stage, then OUT/results.json and the report; returns (results, report.html)."""
    results = run_experiments([(cfg, Path(out))], resume=resume, console=console, executor=executor)[0]
    return results, Path(out) / "report" / "report.html"


def run_experiments(runs: Sequence[tuple[RunConfig, Path]], resume: bool = False, console: Optional[Console] = None,
                    executor=None, after_each: Optional[Callable[[list[dict]], None]] = None) -> list[dict]:
    """Several runs (a grid's layouts, a replication's base seeds) on one executor, each writing OUT/results.json
    and its report. In this process (`LocalExecutor`, which runs a stage when it is submitted) the runs go one
    after another, and each writes its results before the next starts: a grid's finished layout is ready for
    `gamma zoo build` while the next one trains. A parallel executor gets every stage of every run before the
    first wait, so independent stages and runs go together. `after_each(documents so far)` is called as runs
    finish (after each one in this process, once at the end otherwise)."""
    from gamma_coop.evaluation.report import write_report
    console = console or Console(stderr=True)
    executor = executor or LocalExecutor(console)
    labelled = len({cfg.layout for cfg, _ in runs}) > 1  # stage labels name the layout where runs differ in it
    start = time.perf_counter()
    batches = [[run] for run in runs] if isinstance(executor, LocalExecutor) else [list(runs)]
    documents: list[dict] = []
    for batch in batches:
        if len(batches) > 1:
            console.print(f"[bold]run {len(documents) + 1} of {len(runs)}: {batch[0][1]}[/]")
        for results, (_, out) in zip(_run_stages(batch, resume, console, executor, labelled), batch):
            results["wall_s"] = time.perf_counter() - start  # from the start of all runs to the end of this one
            atomic_write_bytes(out / "results.json", json.dumps(results, indent=1).encode())
            write_report(results, out / "report")
            documents.append(results)
        if after_each:
            after_each(documents)
    return documents


def _run_stages(runs: Sequence[tuple[RunConfig, Path]], resume: bool, console: Console, executor,
                labelled: bool) -> list[dict]:
    """Every stage of every run, then each run's results document (figures included)."""
    plans = [submit(cfg, Stages(out, resume, console, executor, f"{cfg.layout}/" if labelled else ""))
             for cfg, out in runs]
    executor.wait()
    documents = []
    for plan in plans:
        plan.stages.absorb()
        documents.append(collect(plan))
    figures = [figures_stage(plan, results) for plan, results in zip(plans, documents)]
    executor.wait()
    for plan, results, made in zip(plans, documents, figures):
        plan.stages.absorb()
        records = plan.stages.records
        results["figures"] = made
        results["stages"] = {str(stage): r["wall_s"] for stage, r in records.items()}
        results["compile_s"] = {str(stage): r.get("compile_s") for stage, r in records.items()}  # when each ran
        results["cached_stages"] = [str(stage) for stage, r in records.items() if r["cached"]]
        results["stage_hosts"] = {str(stage): r.get("host", "?") for stage, r in records.items()}
    return documents


@dataclasses.dataclass
class Plan:
    """One run's stages as submitted: where each artifact will be."""
    cfg: RunConfig
    stages: Stages
    methods: dict[str, Method]
    has_human: bool
    base: str
    pop_dirs: dict[str, Path]
    bc_dirs: dict[str, Path]
    vae_dirs: dict[str, Path]
    evaluators: dict[str, tuple[Path, str, StageId]]  # name -> (artifact, members, the stage that made it)
    coverage: dict[str, Path]
    cooperators: dict[str, Path]
    evaluations: dict[str, Path]


def submit(cfg: RunConfig, stages: Stages) -> Plan:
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
    pop_dirs = {p: population_stage(stages, cfg, out, p) for p in sorted(populations)}
    # bc_test is the human proxy of every run with human data; bc_train only the partner of the methods that train on it
    splits = ("train", "test") if any(s.source[0] == "bc" for s in methods.values()) else ("test",)
    bc_dirs = bc_stages(stages, cfg, out, splits) if has_human else {}
    needed_vaes = {which for kind, which in (s.source for s in methods.values()) if kind == "vae"}
    vae_dirs, vae_stages = {}, {}
    for source in sorted({base if v.startswith("ha-") else v for v in needed_vaes}):
        data = (dataset_stage(stages, cfg, out, source, pop_dirs[source]) if source != "human" else None)
        vae_dirs[source], vae_stages[source] = vae_stage(stages, cfg, out, source, data), StageId("vae", source)
    for mode in ("dft", "fft"):
        if f"ha-{mode}" in needed_vaes:
            vae_dirs[f"ha-{mode}"] = finetune_stage(stages, cfg, out, mode, base, vae_dirs[base])
            vae_stages[f"ha-{mode}"] = StageId("vae", f"{base}-{mode}")

    # evaluation partners: the held-out agents of every population trained, and the human proxy
    with_heldout = [p for p in sorted(pop_dirs, key=lambda p: p != "fcp") if _heldout_members(cfg, p)]
    evaluators = {("heldout" if p == "fcp" else f"heldout_{p}"): (pop_dirs[p], "heldout", StageId("population", p))
                  for p in with_heldout}
    if has_human:
        evaluators["bc_test"] = (bc_dirs["test"], "all", StageId("bc", "test"))
    coverage = ({source: coverage_stage(stages, cfg, out, source, vae_dirs[source], pop_dirs[source], has_human)
                 for source in vae_dirs if source in with_heldout} if cfg.coverage else {})
    cooperators, evaluations = {}, {}
    for name, spec in methods.items():
        cooperators[name] = cooperator_stage(stages, cfg, out, name, spec, pop_dirs, bc_dirs, vae_dirs, vae_stages,
                                              base)
        evaluations[name] = evaluation_stage(stages, cfg, name, cooperators[name], evaluators)
    return Plan(cfg, stages, methods, has_human, base, pop_dirs, bc_dirs, vae_dirs, evaluators, coverage,
                 cooperators, evaluations)


def collect(plan: Plan) -> dict:
    """The results document of a run whose stages have finished (all but the figures)."""
    cfg, methods = plan.cfg, plan.methods
    results = {"layout": cfg.layout, "preset": cfg.preset, "base_seed": cfg.seed, "seeds": cfg.seeds,
               "partners": list(plan.evaluators),
               "partner_sources": {name: {"path": str(path), "members": which}
                                   for name, (path, which, _) in plan.evaluators.items()},
               "proxy": "bc_test" if plan.has_human else None, "methods": {}, "config": dataclasses.asdict(cfg),
               "human_adaptation_base": plan.base if any(s.family == "gamma-ha" for s in methods.values()) else None,
               "vaes": {name: _vae_summary(path) for name, path in plan.vae_dirs.items()}}
    if cfg.coverage:
        results["coverage"] = {source: json.loads(path.read_text()) for source, path in plan.coverage.items()}
    for name, spec in methods.items():
        evaluation = json.loads(plan.evaluations[name].read_text())
        cooperator = StageId.of_method("cooperator", name)
        results["methods"][name] = {"family": spec.family, "base": spec.base if spec.base in methods else None,
                                    "exploits_proxy": spec.exploits_proxy,
                                    "final": evaluation["final"], "curve": evaluation["curve"],
                                    "train_s": plan.stages.records[cooperator]["wall_s"],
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
