"""Figures: cross-play heat-maps, and the Cooperator experiment's learning curves and bars (mean ± SE over
seeds; bars per layout and normalised across layouts, as in the paper)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gamma_coop.evaluation.stats import judged_with, normalised, normalised_summary, results_table
from gamma_coop.partners.rollout import mean_se


def crossplay_heatmap(mean: np.ndarray, labels: list[str], path: Path, title: str) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(labels)
    fig, ax = plt.subplots(figsize=(1.0 + 0.45 * n, 0.8 + 0.4 * n), dpi=120)
    im = ax.imshow(mean, cmap="viridis", vmin=0)
    ax.set_xticks(range(n), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(n), labels, fontsize=7)
    ax.set_xlabel("seat 1")
    ax.set_ylabel("seat 0")
    if n <= 16:
        for i in range(n):
            for j in range(n):
                ax.text(j, i, f"{mean[i, j]:.0f}", ha="center", va="center", fontsize=6,
                        color="white" if mean[i, j] < 0.6 * max(mean.max(), 1) else "black")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="mean sparse return")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def learning_curves(results: dict, path: Path) -> Path:
    """One panel per evaluation partner: per method the mean return over seeds against env steps, ±SE band."""
    plt = _pyplot()
    partners = results["partners"]
    colours = _colours(list(results["methods"]))
    fig, axes = plt.subplots(1, len(partners), figsize=(5.2 * len(partners), 3.8), dpi=120, squeeze=False)
    for ax, partner in zip(axes[0], partners):
        for name, method in results["methods"].items():
            curve = method.get("curve") or {}
            if partner not in curve:
                continue
            steps = np.asarray(curve["env_steps"], np.float64)
            mean, se = np.array([mean_se(seeds) for seeds in curve[partner]]).reshape(-1, 2).T
            ax.plot(steps, mean, color=colours[name], label=name, lw=1.5)
            ax.fill_between(steps, mean - se, mean + se, color=colours[name], alpha=0.2, lw=0)
        ax.set_title(f"{results['layout']}: with {partner}", fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean return (± SE over seeds)")
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return _save(fig, path)


def result_bars(documents: dict | Sequence[dict], path: Path) -> Path:
    """One panel per layout: per method a group of bars, mean ± SE over seeds with each partner."""
    plt = _pyplot()
    documents = _as_list(documents)
    fig, axes = plt.subplots(1, len(documents), figsize=(_bars_width(documents), 3.8), dpi=120, squeeze=False)
    for ax, results in zip(axes[0], documents):
        rows = results_table(results)
        values = {partner: [(r.scores[partner].mean, r.scores[partner].se) for r in rows]
                  for partner in results["partners"]}
        _grouped_bars(ax, [r.method for r in rows], values)
        ax.set_title(results["layout"], fontsize=9)
        ax.set_ylabel("final mean return (± SE)")
    return _save(fig, path)


def normalised_bars(documents: dict | Sequence[dict], path: Path) -> Path:
    """Per method, its return normalised by the best method of each layout and averaged over the layouts."""
    plt = _pyplot()
    documents = _as_list(documents)
    partners = list(dict.fromkeys(p for results in documents for p in results["partners"]))
    summaries = {partner: normalised_summary(documents, partner) for partner in partners}
    methods = list(dict.fromkeys(name for results in documents for name in results["methods"]))
    nan = (np.nan, np.nan)
    values = {partner: [summaries[partner].get(name, nan)[:2] for name in methods] for partner in partners}
    fig, ax = plt.subplots(figsize=(max(5.0, 0.7 * len(methods) * max(1, len(partners)) + 1.5), 3.8), dpi=120)
    _grouped_bars(ax, methods, values)
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    layouts = ", ".join(results["layout"] for results in documents)
    ax.set_title(f"normalised by the best method per layout ({layouts})", fontsize=9)
    ax.set_ylabel("normalised return (± SE)")
    return _save(fig, path)


def layout_bars(documents: Sequence[dict], partner: str, path: Path) -> Path:
    """The paper's Figure 3: layouts on the x axis, one bar per method, its return with `partner` normalised by
    the best method of the layout (± SE). Methods not judged with the human proxy (`judged_with`) are left
    out of its chart."""
    plt = _pyplot()
    # colours from every method of the grid: a method keeps its colour in the charts that leave some out
    colours = _colours(list(dict.fromkeys(name for results in documents for name in results["methods"])))
    documents = [results for results in documents if partner in results["partners"]]
    methods = list(dict.fromkeys(name for results in documents for name in results["methods"]
                                 if judged_with(results, name, partner)))
    values = {name: [normalised(results, partner).get(name, (np.nan, np.nan)) for results in documents]
              for name in methods}
    fig, ax = plt.subplots(figsize=(max(5.0, 0.22 * len(methods) * len(documents) + 2.5), 3.8), dpi=120)
    _grouped_bars(ax, [results["layout"] for results in documents], values, colours)
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    ax.set_title(f"normalised by the best method per layout, with {partner}", fontsize=9)
    ax.set_ylabel("normalised return (± SE)")
    return _save(fig, path)


def _grouped_bars(ax, groups: list[str], values: dict[str, list[tuple[float, float]]],
                  colours: dict | None = None) -> None:
    """values: bar name -> (mean, se) per group; one group of bars per x tick, one bar per name."""
    width = 0.8 / max(1, len(values))
    x = np.arange(len(groups))
    for k, (name, pairs) in enumerate(values.items()):
        mean, se = np.array(pairs, np.float64).reshape(-1, 2).T
        ax.bar(x + (k - (len(values) - 1) / 2) * width, mean, width, yerr=se, capsize=2, label=name,
               color=(colours or {}).get(name))
    ax.set_xticks(x, groups, rotation=30, ha="right", fontsize=7)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: bars reach the top


def _bars_width(documents: Sequence[dict]) -> float:
    return sum(max(4.0, 0.45 * len(results["methods"]) * len(results["partners"]) + 1.5) for results in documents)


def _as_list(documents: dict | Sequence[dict]) -> list[dict]:
    return [documents] if isinstance(documents, dict) else list(documents)


def _colours(names: list[str]) -> dict[str, tuple]:
    import matplotlib
    cmap = matplotlib.colormaps["tab10" if len(names) <= 10 else "tab20"]
    return {name: cmap(i % cmap.N) for i, name in enumerate(names)}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def vae_kl_curves(vaes: dict, path: Path) -> Path:
    """Per VAE: validation KL (and beta, on a log axis) against epochs, with the KL target and the band the
    selection should land in (0.7 - 1.0 x the target); the served epoch marked."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(vaes), figsize=(4.2 * len(vaes), 3.2), dpi=120, squeeze=False)
    for ax, (name, v) in zip(axes[0], vaes.items()):
        epochs = [c["epoch"] for c in v["curve"]]
        ax.plot(epochs, [c["val_kl"] for c in v["curve"]], color="C0", label="validation KL")
        target = v["kl_target"]
        if np.isfinite(target):
            ax.axhline(target, color="C3", ls="--", lw=1, label=f"target {target:g}")
            ax.axhspan(0.7 * target, target, color="C3", alpha=0.08)
        served = v["served"].get("epoch")
        if served is not None:
            ax.plot([served], [v["served"]["kl"]], "o", color="C3", label=f"served (epoch {served})")
        ax.set_xlabel("epoch")
        ax.set_ylabel("nats per chunk")
        ax.set_title(f"VAE {name}", fontsize=9)
        twin = ax.twinx()
        twin.plot(epochs, [c["beta"] for c in v["curve"]], color="C2", lw=1, alpha=0.7)
        twin.set_yscale("log")
        twin.set_ylabel("beta", color="C2")
        ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)
