"""Compare two `gamma run` folders made from the same configuration, e.g. before and after a refactor that must
not change results:

    python tools/compare_runs.py runs/before runs/after

Equal means: every method's final scores and learning curves, every VAE's served epoch and KL, and the novelty
measures in results.json, and the arrays of every params.npz / models.npz (headers, which name paths, aside).
Exits 1 and names what differs otherwise. Compare runs of one machine: another machine gives other numbers.
"""

import json
import sys
from pathlib import Path

import numpy as np


def measured(run: Path) -> dict:
    results = json.loads((run / "results.json").read_text())
    return {"methods": {m: (r["final"], r["curve"]) for m, r in results["methods"].items()},
            "vaes": {name: (v["served"], v["max_val_kl"]) for name, v in results["vaes"].items()},
            "coverage": results.get("coverage")}


def arrays(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if not k.startswith("__")}


def differences(a: Path, b: Path) -> list[str]:
    ours, theirs = measured(a), measured(b)
    found = [f"results.json: {key}" for key, value in ours.items() if theirs[key] != value]
    files = sorted({p.relative_to(a) for p in a.rglob("*.npz") if p.name in ("params.npz", "models.npz")})
    for name in files:
        if not (b / name).exists():
            found.append(f"{name}: missing in {b}")
            continue
        x, y = arrays(a / name), arrays(b / name)
        if x.keys() != y.keys() or any(x[k].tobytes() != y[k].tobytes() for k in x):
            found.append(f"{name}: arrays differ")
    return found + [f"{len(files)} params files compared"]


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    report = differences(Path(sys.argv[1]), Path(sys.argv[2]))
    print("\n".join(report))
    sys.exit(1 if len(report) > 1 else 0)
