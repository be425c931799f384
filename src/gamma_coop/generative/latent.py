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


def selfplay_episodes(population, which: str = "train", episodes: int = 4, seed: int = 0) -> list:
    """`episodes` self-play episodes of every chosen member (the member in both seats): the paper's Figure 1
    draws a population as encoder means of its members' self-play."""
    import jax

    from gamma_coop.overcooked import Overcooked
    from gamma_coop.populations.dataset import played_trajectories
    env = Overcooked(population.layout, population.dynamics, horizon=population.horizon)
    agent = population.agent(which)
    ids = np.repeat(np.arange(agent.partner.num_identities), episodes)
    names = [population.members[i].id for i in population.indices(which)]
    return played_trajectories(env, agent, agent, np.stack([ids, ids], 1), jax.random.PRNGKey(seed),
                               lambda row: {"members": [names[row[0]], names[row[1]]]})


def latent_picture(vae: VAE, population_trajectories: list, humans: dict, population, partners, out: Path, *,
                   per_source: int = 40, seed: int = 0) -> tuple[Path, list[str]]:
    """The Figure-1 PNG: encoder means (of `vae`'s encoder) of chunks of the population's members (labelled by
    checkpoint kind), of each human data set (humans: label -> trajectories), and of VAE partners playing with
    the population's training members, partners = [(VAE, sampler name)] (e.g. the fine-tuned model with its
    "human" sampler). Returns the PNG and the label of every point. Raises ValueError for an unknown sampler."""
    import jax

    from gamma_coop.populations.dataset import played_trajectories
    from gamma_coop.data.sequences import to_sequences
    from gamma_coop.generative.partner import vae_agent
    from gamma_coop.overcooked import Overcooked
    points, groups = [], []

    def add(trajs, label_of, players=(0, 1)):
        z, labels = latent_points(vae, to_sequences(trajs), label_of, per_source, seed, players)
        points.append(z)
        groups.extend(labels)

    add(population_trajectories, lambda meta, p: f"population {meta['members'][p].rsplit('-', 1)[-1]}")
    for label, trajs in humans.items():
        add(trajs, lambda meta, p, label=label: label)
    env = Overcooked(population.layout, population.dynamics, horizon=population.horizon)
    members = population.agent("train")
    for model, name in partners:
        partner = vae_agent(model, (name,))
        ids = np.stack([np.arange(per_source) % members.partner.num_identities, np.zeros(per_source, int)], 1)
        played = played_trajectories(env, members, partner, ids, jax.random.PRNGKey(seed + 7),
                                     lambda row, name=name: {"sampler": name})
        add(played, lambda meta, p: f"VAE z ~ {meta['sampler']}", players=(1,))
    xy = embed_2d(np.concatenate(points), seed)
    return plot_latents(xy, groups, out, f"{vae.layout}: encoder means (t-SNE)"), groups
