"""Stage 2's Cooperator budget, by the rule of results/replicated/PLAN.md ("Stage 2's Cooperator budget"):
FCP's curve with bc_test (mean over its 2 Cooperator seeds), gain = (c(B) - c(~0.8 B)) / c(~0.8 B) with c(~0.8 B)
the curve point nearest to 80% of the budget; the shortest candidate with gain < 5% is the budget.

    python results/replicated/stage2/budget/analyse.py     # reads fcp-B.json here, writes budget.md, curves.png
"""
import json
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
CANDIDATES = [2_000_000, 4_000_000, 8_000_000]

rows, chosen = [], None
fig, ax = plt.subplots(figsize=(6, 4))
for budget in CANDIDATES:
    path = HERE / f"fcp-{budget}.json"
    if not path.exists():
        rows.append(f"| {budget / 1e6:.0f}M | not run yet | | | | |")
        continue
    results = json.loads(path.read_text())
    curve = results["methods"]["FCP"]["curve"]
    steps, c = np.array(curve["env_steps"]), np.array(curve["bc_test"], float).mean(axis=1)
    k = int(np.argmin(abs(steps - 0.8 * budget)))
    gain = (c[-1] - c[k]) / c[k]
    final = np.mean(results["methods"]["FCP"]["final"]["bc_test"])
    if chosen is None and gain < 0.05:
        chosen = budget
    rows.append(f"| {budget / 1e6:.0f}M | {c[k]:.1f} at {steps[k]:,} | {c[-1]:.1f} at {steps[-1]:,} | {100 * gain:+.1f}% "
                f"| {final:.1f} | {results['stages']['cooperator-fcp']:.0f} s |")
    ax.plot(steps / 1e6, c, marker="o", label=f"{budget / 1e6:.0f}M budget")
ax.set_xlabel("env steps per Cooperator seed (M)")
ax.set_ylabel("FCP return with bc_test (curve, 2 seeds)")
ax.set_title("cpu preset, cramped_room, base seed 100")
ax.legend()
fig.tight_layout()
fig.savefig(HERE / "curves.png", dpi=110)

(HERE / "budget.md").write_text(
    "# Stage 2's Cooperator budget (FCP, cpu preset, cramped_room, base seed 100)\n\n"
    "| budget | c(≈0.8 B) | c(B) | gain | final score with bc_test (48 x 2 episodes, 2 seeds) | Cooperator stage |\n"
    "|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
    + (f"The rule picks **{chosen / 1e6:.0f}M**.\n" if chosen else "No candidate meets the rule yet.\n"))
print((HERE / "budget.md").read_text())
