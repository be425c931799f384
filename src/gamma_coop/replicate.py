"""`gamma replicate`: the whole experiment on one layout once per base seed, analysed with the base seed as the unit.

A base seed is one upstream draw: its populations, datasets, VAEs and Cooperators all draw from it (every stage its
own stream, `experiment.stage_seed`); the human data and its BC models (`proxy_seed`) are the same for every base
seed. Base seed b is the `gamma run --seed b` folder OUT/base{b} (the same records and fingerprints, so either
command can finish or inspect it). A difference between two methods is evidence only when it holds across upstream
draws, so the analysis (`gamma_coop.evaluation.replication`) takes per base seed the paired difference of the two
methods' means over its Cooperator seeds, and tests those differences over base seeds.

In this process the base seeds run one after another, and OUT/replication.json and OUT/report/ are rewritten after
each, so a long run can be read (and committed) as it goes; on Ray every base seed's stages are submitted at once.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Optional

from rich.console import Console

from gamma_coop.artifacts import atomic_write_bytes
from gamma_coop.execution import LocalExecutor, StageFailed
from gamma_coop.experiment import METHODS, PipelineError, RunConfig, run_experiments

STAGE1_METHODS = ("FCP", "FCP+GAMMA", "GAMMA-HA-DFT")


@dataclasses.dataclass(frozen=True)
class ReplicationConfig:
    layout: str
    base_seeds: tuple[int, ...]
    methods: tuple[str, ...] = STAGE1_METHODS
    hypotheses: tuple[tuple[str, str], ...] = ()  # (a, b): mean(a) > mean(b); () = the paper's among the methods
    preset: str = "quick"
    seeds: Optional[int] = None                   # Cooperator seeds per base seed (None: the preset's)
    sizes: dict = dataclasses.field(default_factory=dict)  # any other RunConfig field, for every base seed

    def __post_init__(self):
        if len(self.base_seeds) < 2:
            raise ValueError("a replication needs at least two base seeds")
        if len(set(self.base_seeds)) != len(self.base_seeds):
            raise ValueError(f"a base seed is named twice in {list(self.base_seeds)}")
        for a, b in self.hypotheses:
            missing = [m for m in (a, b) if m not in self.methods]
            if missing:
                raise ValueError(f"hypothesis {a} > {b} names {', '.join(missing)}, which the run does not train "
                                 f"(methods: {', '.join(self.methods)})")

    def run_config(self, base_seed: int) -> RunConfig:
        return RunConfig.for_preset(self.preset, **{**self.sizes, "layout": self.layout, "methods": self.methods,
                                                     "seeds": self.seeds, "seed": base_seed})


def parse_base_seeds(spec: str) -> tuple[int, ...]:
    """'0-7' (inclusive), '0,3,5' or a mix ('0-3,8')."""
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in spec.split(",") if p.strip()):
            first, dash, last = part.partition("-")
            seeds += range(int(first), int(last) + 1) if dash else [int(first)]
    except ValueError:
        raise ValueError(f"base seeds {spec!r}: expected a range and / or list of integers, as 0-7 or 0,2,5") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"base seeds {spec!r}: expected non-negative integers, as 0-7 or 0,2,5")
    return tuple(seeds)


def parse_hypotheses(spec: str) -> tuple[tuple[str, str], ...]:
    """'FCP+GAMMA>FCP,GAMMA-HA-DFT>FCP' -> (("FCP+GAMMA", "FCP"), ("GAMMA-HA-DFT", "FCP"))."""
    pairs = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        a, sign, b = (x.strip() for x in part.partition(">"))
        if not sign or not a or not b:
            raise ValueError(f"hypothesis {part!r}: expected A>B, as FCP+GAMMA>FCP")
        unknown = [m for m in (a, b) if m not in METHODS]
        if unknown:
            raise ValueError(f"hypothesis {part!r}: unknown method {', '.join(unknown)}")
        pairs.append((a, b))
    return tuple(pairs)


def default_hypotheses(results: dict) -> tuple[tuple[str, str], ...]:
    """The paper's hypotheses among the methods of a run (`stats.hypotheses`, with every partner)."""
    from gamma_coop.evaluation.stats import hypotheses
    return tuple(hypotheses(results))


def run_replication(cfg: ReplicationConfig, out: Path, resume: bool = False, console: Optional[Console] = None,
                    executor=None) -> tuple[dict, Path]:
    """Every base seed's `gamma run`, then OUT/replication.json (the analysis) and OUT/report/; returns both."""
    console = console or Console(stderr=True)
    executor = executor or LocalExecutor(console)
    out = Path(out)
    runs = [(cfg.run_config(b), out / f"base{b}") for b in cfg.base_seeds]  # every config checked before work

    def after_each(documents: list[dict]) -> None:  # in this process: after each base seed
        console.print(compile_summary(documents))
        if 1 < len(documents) < len(runs):  # the analysis so far, readable while the next one trains
            write_replication(cfg, documents, out)
    try:
        documents = run_experiments(runs, resume=resume, console=console, executor=executor, after_each=after_each)
    except StageFailed as err:
        raise PipelineError(f"stage failed: {err}") from err
    return write_replication(cfg, documents, out)


def compile_summary(documents: list[dict]) -> str:
    """How long the last base seed's stages spent compiling (tracing, lowering, XLA), beside the first's: the
    same programs again hit XLA's persistent cache (`gamma` keeps it between commands) or this process's."""
    def compiling(doc: dict) -> tuple[float, int]:
        ran = [s for name, s in doc.get("compile_s", {}).items() if s is not None and name not in doc["cached_stages"]]
        return sum(ran), len(ran)
    (last, n), (first, _) = compiling(documents[-1]), compiling(documents[0])
    line = f"base seed {documents[-1]['base_seed']}: {last:.1f} s compiling in the {n} stages it ran"
    return line + (f" ({last / first:.2f}x base seed {documents[0]['base_seed']}'s {first:.1f} s)"
                   if len(documents) > 1 and first > 0 else "")


def write_replication(cfg: ReplicationConfig, documents: list[dict], out: Path) -> tuple[dict, Path]:
    """The analysis of the base seeds finished so far: OUT/replication.json and OUT/report/."""
    from gamma_coop.evaluation.replication import analyse, write_replication_report
    hypotheses = cfg.hypotheses or default_hypotheses(documents[0])
    analysis = analyse(documents, [list(h) for h in hypotheses])
    analysis["config"] = dataclasses.asdict(cfg)
    analysis["base_seeds_done"] = [d["base_seed"] for d in documents]
    analysis["compile_s"] = {str(d["base_seed"]): d.get("compile_s", {}) for d in documents}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "replication.json", json.dumps(analysis, indent=1).encode())
    return analysis, write_replication_report(analysis, out / "report")
