"""The latent-space picture (the paper's Figure 1): encoder means of chunks played by population members, by
humans and by VAE-sampled partners, embedded in 2-D with t-SNE and coloured by source."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gamma_coop.data.sequences import Replayer, Sequences, random_windows
from gamma_coop.generative.adapt import encode_windows
from gamma_coop.generative.vae import VAE


def latent_points(vae: VAE, seqs: Sequences, labels_of, per_label: int, seed: int, players=(0, 1),
                  chunk: int = 100) -> tuple[np.ndarray, list[str]]:
    """Encoder means of up to `per_label` random chunks per label; labels_of(meta, player) names who played
    that seat (None = skip)."""
    rng = np.random.default_rng(seed)
    windows = random_windows(rng, seqs, chunk)
    labels = np.array([labels_of(seqs.meta[r], p) if p in players else None for r, p in windows[:, :2]], object)
    keep = []
    for label in sorted({x for x in labels if x is not None}):
        idx = np.flatnonzero(labels == label)
        keep.append(rng.choice(idx, min(per_label, len(idx)), replace=False))
    keep = np.concatenate(keep) if keep else np.zeros(0, np.int64)
    return encode_windows(vae, Replayer(seqs, vae.net.obs, chunk), windows[keep]), list(labels[keep])


def embed_2d(points: np.ndarray, seed: int = 0) -> np.ndarray:
    from sklearn.manifold import TSNE
    perplexity = float(min(30, max(2, (len(points) - 1) / 3)))
    return TSNE(2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(points)


def plot_latents(xy: np.ndarray, groups: list[str], path: Path, title: str) -> Path:
    """Scatter of the 2-D embedding, one colour per group (groups in first-seen order)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    order = list(dict.fromkeys(groups))
    colours = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(7, 6))
    groups = np.asarray(groups)
    for k, g in enumerate(order):
        sel = groups == g
        ax.scatter(xy[sel, 0], xy[sel, 1], s=14, alpha=0.7, color=colours(k % 10), label=f"{g} ({sel.sum()})")
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(fontsize=8, loc="best", markerscale=1.5)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
