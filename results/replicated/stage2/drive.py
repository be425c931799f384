"""Stage 2, one base seed at a time, kept in the repository as it lands.

The machines this runs on lose `runs/` between sessions, and one base seed takes about 50 minutes, so a run of
6 base seeds x 3 spans sessions. This script runs what `gamma replicate --resume` runs (the same
`ReplicationConfig`, the same `run_experiments` call per base seed, in the same order), from the frozen worktree
(run it with PYTHONPATH=/work/frozen/src; run.sh does). A base seed whose results.json is already committed under
results/replicated/stage2/RUN/baseB/ is not run again: its recorded config must equal the one this script would
run, or the script stops. A finished base seed's results.json is copied there and committed at once. When all 6
base seeds of a run are in, it writes that run's replication.json and report/ beside them (the plan's analysis,
`gamma replicate`'s own `write_replication`).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

from rich.console import Console

import gamma_coop
from gamma_coop.execution import LocalExecutor
from gamma_coop.pipeline import run_experiments
from gamma_coop.replicate import ReplicationConfig, parse_hypotheses, write_replication

FROZEN = Path("/work/frozen/src")
HERE = Path(__file__).resolve().parent            # results/replicated/stage2
REPO = HERE.parents[2]
SIZES = {"cooperator_steps": 2_000_000, "coverage": False, "gamma_sampler": "prior"}
RUNS = {  # run name -> (layout, methods, hypotheses, VAE schedule); run.sh's order
    "cramped_room": ("cramped_room", ("FCP", "FCP+GAMMA", "GAMMA-HA-DFT"), "FCP+GAMMA>FCP,GAMMA-HA-DFT>FCP", None),
    "coordination_ring": ("coordination_ring", ("FCP", "FCP+GAMMA", "GAMMA-HA-DFT"),
                          "FCP+GAMMA>FCP,GAMMA-HA-DFT>FCP", None),
    "cramped_room-official": ("cramped_room", ("FCP", "FCP+GAMMA"), "FCP+GAMMA>FCP", "official"),
}


def replication(name: str) -> ReplicationConfig:
    layout, methods, hypotheses, schedule = RUNS[name]
    return ReplicationConfig(layout, tuple(range(6)), methods, parse_hypotheses(hypotheses), "cpu", None,
                             {**SIZES, "vae_schedule": schedule})


def committed(path: Path) -> None:
    subprocess.run(["git", "add", str(path)], cwd=REPO, check=True)
    subprocess.run(["git", "commit", "-q", "-m", f"stage 2: {path.relative_to(REPO)} (not read: answers are read "
                    "when all 6 base seeds of a run are in)", "--", str(path)], cwd=REPO, check=False)


def main() -> None:
    if Path(gamma_coop.__file__).resolve().parent.parent != FROZEN:
        sys.exit(f"run from the frozen worktree (PYTHONPATH={FROZEN}), not {gamma_coop.__file__}")
    console = Console(stderr=True)
    for name in RUNS:
        cfg, out, kept = replication(name), REPO / "runs/replicated/stage2" / name, HERE / name
        documents = []
        for base in cfg.base_seeds:
            run_cfg, record = cfg.run_config(base), kept / f"base{base}" / "results.json"
            if record.exists():
                document = json.loads(record.read_text())
                if document["config"] != json.loads(json.dumps(dataclasses.asdict(run_cfg))):
                    sys.exit(f"{record}: its config is not the one this script runs")
                console.print(f"[bold]{name} base seed {base}[/]: committed, kept")
            else:
                console.print(f"[bold]{name} base seed {base}[/] ({base + 1} of {len(cfg.base_seeds)})")
                document, = run_experiments([(run_cfg, out / f"base{base}")], resume=True, console=console,
                                            executor=LocalExecutor(console))
                record.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(out / f"base{base}" / "results.json", record)
                committed(record)
            documents.append(document)
        write_replication(cfg, documents, kept)
        committed(kept)


if __name__ == "__main__":
    main()
