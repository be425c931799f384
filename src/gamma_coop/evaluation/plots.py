"""Figures: cross-play heat-maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np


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
