"""Every answered hypothesis of the replicated experiment in one table and one figure, from the runs'
replication.json files (the analysis `gamma replicate` wrote; nothing is recomputed but Holm's adjustment, per run
and partner, as in each report), with the verdict by results/replicated/PLAN.md's rule: advantage if p (Holm) <
0.05; absent if the CI's upper end < the MDE; else inconclusive.

    python results/replicated/summary.py     # writes results/replicated/summary.md and effects.png
"""
import json
from pathlib import Path

import matplotlib
import numpy as np

from gamma_coop.evaluation.stats import holm

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
RUNS = [("1", "stage1", "cramped_room"), ("2", "stage2/cramped_room", "cramped_room"),
        ("2", "stage2/coordination_ring", "coordination_ring"),
        ("2", "stage2/cramped_room-official", "cramped_room, official VAE schedule")]


def verdict(row: dict, p_holm: float) -> str:
    if p_holm < 0.05:
        return "**advantage**"
    return "absent" if row["ci_high"] < row["mde_80"] else "inconclusive"


rows, panels = [], []
for stage, folder, label in RUNS:
    path = HERE / folder / "replication.json"
    if not path.exists():
        continue
    rep = json.loads(path.read_text())
    for partner, tests in rep["partners"].items():
        for test, p_holm in zip(tests, holm([t["p_t"] for t in tests])):
            name = f"{test['treatment']} > {test['control']}"
            rows.append(f"| {stage} | {label} | {partner} | {name} | {len(rep['base_seeds'])} | {test['mean_d']:+.1f} "
                        f"| [{test['ci_low']:+.1f}, {test['ci_high']:+.1f}] | {test['p_t']:.3g} | {p_holm:.3g} "
                        f"| {test['p_wilcoxon']:.3g} | {test['var_between']:.0f} | {test['var_within']:.0f} "
                        f"| {test['mde_80']:.1f} | {verdict(test, p_holm)} |")
            panels.append((f"stage {stage}, {label}\n{name}, {partner}", test))

(HERE / "summary.md").write_text(
    "# The replicated experiment's answers (written by summary.py from each run's replication.json)\n\n"
    "| stage | layout | partner | hypothesis | base seeds | mean d | 95% CI | p (paired t) | p (Holm) | p (Wilcoxon) "
    "| var_between | var_within | MDE (power 0.8) | verdict |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    + "\n".join(rows) + "\n")

fig, ax = plt.subplots(figsize=(8, 0.45 * len(panels) + 1))
for i, (title, test) in enumerate(panels):
    y = len(panels) - 1 - i
    d = np.array([b["d"] for b in test["per_base_seed"]])
    ax.scatter(d, np.full(len(d), y) + np.linspace(-0.15, 0.15, len(d)), s=9, color="grey", zorder=2)
    ax.errorbar(test["mean_d"], y, xerr=[[test["mean_d"] - test["ci_low"]], [test["ci_high"] - test["mean_d"]]],
                fmt="o", color="black", capsize=3, zorder=3)
ax.axvline(0, color="grey", lw=0.8)
ax.set_yticks(range(len(panels)))
ax.set_yticklabels([t for t, _ in reversed(panels)], fontsize=7)
ax.set_xlabel("d = treatment - control: per base seed (grey); mean, bootstrap 95% CI (black)")
fig.tight_layout()
fig.savefig(HERE / "effects.png", dpi=110)
print((HERE / "summary.md").read_text())
