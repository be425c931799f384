"""`gamma grid`: the paper's simulated experiment on several layouts, `gamma run` once per layout, then one
combined report.

Each layout's stages live under OUT/LAYOUT exactly as `gamma run --out OUT/LAYOUT` would make them (the same
stage records and fingerprints, so the same cache: a layout of the grid can be rerun, inspected or finished with
`gamma run`, and the other way round). The grid adds OUT/grid.json (every layout's results) and OUT/report/.

Where the stages run is the executor's business (`gamma_coop.execution`): in this process, or as Ray tasks on a
cluster whose workers all see OUT (a shared file system). The stage records are the one cache either way.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Optional

from rich.console import Console

from gamma_coop.artifacts import atomic_write_bytes
from gamma_coop.overcooked.layouts import PAPER_LAYOUTS
from gamma_coop.execution import LocalExecutor, RayExecutor, RayResources, StageFailed
from gamma_coop.experiment import PipelineError, RunConfig, run_experiments

# The methods of the paper's Figure 3 that run on a 2-core CPU at the quick preset (PPO-BC+GAMMA, GAMMA-HA-FFT
# and the z-conditioned Cooperator can be added with --methods).
GRID_METHODS = ("FCP", "FCP+GAMMA", "MEP", "MEP+GAMMA", "CoMeDi", "CoMeDi+GAMMA", "PPO-BC", "GAMMA-HA-DFT")


@dataclasses.dataclass(frozen=True)
class GridConfig:
    layouts: tuple[str, ...] = PAPER_LAYOUTS
    methods: tuple[str, ...] = GRID_METHODS
    seeds: Optional[int] = 5
    preset: str = "quick"
    seed: int = 0
    sizes: dict = dataclasses.field(default_factory=dict)  # any other RunConfig field, for every layout


    def __post_init__(self):
        if not self.layouts:
            raise ValueError("the grid needs at least one layout")
        if len(set(self.layouts)) != len(self.layouts):
            raise ValueError(f"a layout is named twice in {', '.join(self.layouts)}")

    def run_config(self, layout: str) -> RunConfig:
        return RunConfig.for_preset(self.preset, **{**self.sizes, "layout": layout, "methods": self.methods,
                                                     "seeds": self.seeds, "seed": self.seed})


def parse_layouts(spec: str) -> tuple[str, ...]:
    """'all' (the paper's six layouts) or a comma-separated list."""
    if spec.strip() == "all":
        return PAPER_LAYOUTS
    return tuple(name.strip() for name in spec.split(",") if name.strip())


def make_executor(backend: str, console: Console, address: Optional[str] = None, cpus: float = 1.0,
                  gpus: float = 0.0):
    """The executor of `--backend local | ray` (Ray imported only for the latter)."""
    if backend == "local":
        return LocalExecutor(console)
    try:
        import ray  # noqa: F401
    except ModuleNotFoundError:
        raise ValueError("--backend ray needs Ray: pip install 'gamma-coop[grid]'") from None
    return RayExecutor(console, address, RayResources(cpus=cpus, gpus=gpus))


def run_grid(cfg: GridConfig, out: Path, resume: bool = False, console: Optional[Console] = None,
             executor=None) -> tuple[dict, Path]:
    """Every layout's stages on one executor (in this process by default, in the order of the layouts; on Ray,
    all at once as their inputs allow), each layout's results and report as `gamma run` writes them, then
    OUT/grid.json and the combined report; returns (the grid document, report.html)."""
    from gamma_coop.evaluation.report import write_grid_report
    console = console or Console(stderr=True)
    out = Path(out)
    runs = [(cfg.run_config(layout), out / layout) for layout in cfg.layouts]  # every config checked before work
    start = time.perf_counter()
    try:
        documents = run_experiments(runs, resume=resume, console=console, executor=executor)
    except StageFailed as err:
        raise PipelineError(f"stage failed: {err}") from err
    grid = {"config": dataclasses.asdict(cfg),
            "layouts": [{**results, "out": str(run_out)} for results, (_, run_out) in zip(documents, runs)],
            "wall_s": time.perf_counter() - start}
    atomic_write_bytes(out / "grid.json", json.dumps(grid, indent=1).encode())
    return grid, write_grid_report(grid, out / "report")
