"""`gamma grid`: the paper's simulated experiment on several layouts, `gamma run` once per layout, then one
combined report.

Each layout's stages live under OUT/LAYOUT exactly as `gamma run --out OUT/LAYOUT` would make them (the same
stage records and fingerprints, so the same cache: a layout of the grid can be rerun, inspected or finished with
`gamma run`, and the other way round). The grid adds OUT/grid.json (every layout's results) and OUT/report/.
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
from gamma_coop.pipeline import PipelineError, RunConfig, run_experiment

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


def run_grid(cfg: GridConfig, out: Path, resume: bool = False, console: Optional[Console] = None) -> tuple[dict, Path]:
    """Every layout's stages (in order; each layout's are cached and resumable as `gamma run`'s), then
    OUT/grid.json and the combined report; returns (the grid document, report.html)."""
    from gamma_coop.evaluation.report import write_grid_report
    console = console or Console(stderr=True)
    out = Path(out)
    run_configs = {layout: cfg.run_config(layout) for layout in cfg.layouts}  # every config checked before work
    start = time.perf_counter()
    documents = []
    for k, (layout, run_cfg) in enumerate(run_configs.items(), 1):
        console.rule(f"[bold]layout {k}/{len(run_configs)}: {layout}")
        try:
            results, _ = run_experiment(run_cfg, out / layout, resume=resume, console=console)
        except PipelineError as err:
            raise PipelineError(f"{layout}: {err}") from err
        documents.append({**results, "out": str(out / layout)})
    grid = {"config": dataclasses.asdict(cfg), "layouts": documents, "wall_s": time.perf_counter() - start}
    atomic_write_bytes(out / "grid.json", json.dumps(grid, indent=1).encode())
    return grid, write_grid_report(grid, out / "report")
