"""A `gamma run` folder's FCP VAE stage again, on its own data and with its recorded configuration, for EPOCHS epochs
(the stage's own count when left out); prints the wall time, start-up and imports included.

    python tools/vae_stage_time.py RUN OUT [EPOCHS]

It uses only what the code had before issue 32 (`VAETrainConfig.from_dict`, `train_vae`), so the same file runs
in a worktree of an old commit (with `PYTHONPATH=OLD/src`, or in that worktree's venv). Alternate the two, each with
`JAX_ENABLE_COMPILATION_CACHE=false`, and compare the pairs' times and the metrics.csv files (docs/profile.md).
"""

import json
import sys
import time
from pathlib import Path

start = time.perf_counter()

from gamma_coop.artifacts import CheckpointError  # noqa: E402
from gamma_coop.data.sequences import to_sequences  # noqa: E402
from gamma_coop.data.store import load_trajectories  # noqa: E402
from gamma_coop.generative.vae import VAETrainConfig, train_vae  # noqa: E402


def main(run: Path, out: Path, epochs: int | None) -> None:
    recorded = json.loads((run / "stages" / "vae-fcp.json").read_text())["config"]["vae"]
    if epochs is not None:
        recorded["epochs"] = epochs
    cfg = VAETrainConfig.from_dict(recorded)
    seqs = to_sequences(load_trajectories(run / "data" / "fcp" / "trajectories.npz"))
    try:
        train_vae(seqs, cfg, out, source="data")
    except CheckpointError as err:  # fewer epochs than the stage's may leave a KL target unmet; the time stands
        print("model selection:", err)
    print(f"{cfg.epochs} epochs, net {cfg.net}: {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) == 4 else None)
