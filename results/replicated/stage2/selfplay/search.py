"""The self-play search of results/replicated/PLAN.md ("The self-play search"), resumable: rerun as is (run.sh).

Per (layout, budget) one self-play run, seed 100, trained and read as an FCP population member is
(`train_population`, 20 snapshots, the final member = the snapshot with the best evaluated return, 8 episodes per
snapshot). Candidates 5M, 15M, 45M, ... (x3), the two layouts alternating; a layout stops at its first budget whose
final member's evaluated sparse return is >= 100, or before a candidate whose projected wall time (budget / the
best steps/s measured for the layout) exceeds 2 hours. Each finished run's record (LAYOUT-B.json) is written here
and committed at once with selfplay.md and curves.png; runs/ keeps the training folders (resumed by call).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import jax
import matplotlib
import numpy as np
from rich.console import Console

import gamma_coop

from gamma_coop.overcooked import Overcooked
from gamma_coop.populations.selfplay import PopulationJob, snapshot_returns, train_population
from gamma_coop.presets import selfplay_config
from gamma_coop.rl.ppo import make_trainer

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[3]
OUT = REPO / "runs/replicated/stage2/selfplay"
LAYOUTS = ("counter_circuit_o_1order", "forced_coordination")
SEED, TARGET, FIRST_BUDGET, FACTOR, MAX_WALL_S = 100, 100.0, 5_000_000, 3, 2 * 3600


def record_path(layout: str, budget: int) -> Path:
    return HERE / f"{layout}-{budget}.json"


def run_one(layout: str, budget: int, console: Console) -> dict:
    cfg = selfplay_config("cpu", layout, budget)
    job = PopulationJob("selfplay", layout, cfg, seed=SEED, runs=1)
    population, result = train_population(job, OUT / f"{layout}-{budget}", resume=True, console=console)
    env = Overcooked(layout, horizon=cfg.horizon)
    trainer = make_trainer(cfg, env)
    returns, _ = snapshot_returns(env, trainer, result, jax.random.PRNGKey(SEED + 7919))  # select_checkpoints' key
    steps_per_call = cfg.steps_per_update * cfg.updates_per_call
    calls_here = len(result.history) - result.resumed_from
    final, = population.members
    assert np.isclose(final.train_return, returns[:, 0].max()), "the final member is the best evaluated snapshot"
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(gamma_coop.__file__).parent, capture_output=True,
                            text=True).stdout.strip()  # the code that ran (run.sh: the frozen worktree)
    return {"layout": layout, "budget": budget, "seed": SEED, "ppo": cfg.to_dict(), "commit": commit,
            "package": str(Path(gamma_coop.__file__).parent),
            "final_return": final.train_return, "final_env_steps": final.env_steps, "reached": final.train_return
            >= TARGET, "train_curve": {"env_steps": [row[0]["env_steps"] for row in result.history],
                                       "return": [row[0]["return"] for row in result.history]},
            "snapshot_curve": {"env_steps": [int(p.stem) * steps_per_call for p in result.snapshots],
                               "return": returns[:, 0].tolist()},
            "wall_s": result.wall_s, "calls_in_this_process": calls_here,
            "steps_per_s": calls_here * steps_per_call / result.wall_s if calls_here else None}


def candidates() -> list[int]:
    budgets, b = [], FIRST_BUDGET
    while b <= 10**10:
        budgets.append(b)
        b *= FACTOR
    return budgets


def decisions() -> tuple[dict, list[str]]:
    """Per layout: its records so far in budget order, and the next budget to run (None: the layout is done), with
    a line saying why."""
    plan, lines = {}, []
    for layout in LAYOUTS:
        paths = [record_path(layout, b) for b in candidates()]
        records = [json.loads(path.read_text()) for path in paths if path.exists()]
        reached = [r for r in records if r["reached"]]
        rates = [r["steps_per_s"] for r in records if r["steps_per_s"]]
        nxt = records[-1]["budget"] * FACTOR if records else FIRST_BUDGET
        if reached:
            plan[layout] = (records, None)
            lines.append(f"{layout}: reaches {TARGET:.0f} at {reached[0]['budget'] / 1e6:.0f}M env steps")
        elif rates and nxt / max(rates) > MAX_WALL_S:
            plan[layout] = (records, None)
            lines.append(f"{layout}: does not reach {TARGET:.0f} by {records[-1]['budget'] / 1e6:.0f}M; "
                         f"{nxt / 1e6:.0f}M would take {nxt / max(rates) / 3600:.1f} h here (> 2 h): "
                         "left to the GPU preset")
        else:
            plan[layout] = (records, nxt)
            lines.append(f"{layout}: next {nxt / 1e6:.0f}M")
    return plan, lines


def write_summary() -> None:
    plan, lines = decisions()
    rows = []
    fig, axes = plt.subplots(1, len(LAYOUTS), figsize=(11, 4))
    for ax, layout in zip(axes, LAYOUTS):
        for r in plan[layout][0]:
            wall = f"{r['wall_s']:.0f} s" + ("" if r["calls_in_this_process"] == len(r["train_curve"]["env_steps"])
                                             else " (resumed)")
            rate = f"{r['steps_per_s']:,.0f}" if r["steps_per_s"] else "-"
            rows.append(f"| {layout} | {r['budget'] / 1e6:.0f}M | {r['final_return']:.1f} at {r['final_env_steps']:,} "
                        f"| {max(r['train_curve']['return']):.1f} | {wall} | {rate} |")
            curve = r["train_curve"]
            ax.plot(np.array(curve["env_steps"]) / 1e6, curve["return"], lw=0.8, label=f"{r['budget'] / 1e6:.0f}M")
            snaps = r["snapshot_curve"]
            ax.plot(np.array(snaps["env_steps"]) / 1e6, snaps["return"], "o", ms=3, color=ax.lines[-1].get_color())
        ax.axhline(TARGET, color="grey", ls="--", lw=0.8)
        ax.set_title(layout)
        ax.set_xlabel("env steps (M)")
        ax.set_ylabel("sparse return")
        if plan[layout][0]:
            ax.legend(title="budget")
    fig.suptitle("self-play, seed 100; line: training episodes per call, dots: evaluated snapshots (8 episodes)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(HERE / "curves.png", dpi=110)
    (HERE / "selfplay.md").write_text(
        "# Self-play search (cpu preset net, seed 100; results/replicated/PLAN.md, \"The self-play search\")\n\n"
        "| layout | budget | final member's evaluated return (8 episodes) at its env step | best training-call "
        "mean | wall time | steps/s |\n|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
        + "\n".join(f"- {line}" for line in lines) + "\n")


def commit(paths: list[Path], message: str) -> None:
    subprocess.run(["git", "add", *map(str, paths)], cwd=REPO, check=True)
    subprocess.run(["git", "commit", "-q", "-m", message, "--", *map(str, paths)], cwd=REPO, check=False)


def main() -> None:
    console = Console(stderr=True)
    while True:
        plan, lines = decisions()
        console.print("\n".join(lines))
        todo = [(b, layout) for layout, (_, b) in plan.items() if b is not None]
        if not todo:
            break
        budget, layout = min(todo)
        console.rule(f"{layout} {budget / 1e6:.0f}M")
        record = run_one(layout, budget, console)
        record_path(layout, budget).write_text(json.dumps(record, indent=1))
        write_summary()
        commit([record_path(layout, budget), HERE / "selfplay.md", HERE / "curves.png"],
               f"self-play search: {layout} {budget / 1e6:.0f}M -> final member {record['final_return']:.1f}")
    write_summary()
    console.print((HERE / "selfplay.md").read_text())


if __name__ == "__main__":
    main()
