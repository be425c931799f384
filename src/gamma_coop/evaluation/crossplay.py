"""A population's cross-play: every ordered pair of members, as a matrix, a heat-map and a JSON record, with
the cross-play gap of its final members and (on multi-strategy layouts) each member's soup."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from gamma_coop.evaluation.diversity import crossplay_gap, tomato_share
from gamma_coop.evaluation.plots import crossplay_heatmap
from gamma_coop.overcooked import Overcooked
from gamma_coop.partners.population import Population
from gamma_coop.partners.rollout import crossplay


def population_crossplay(pop: Population, episodes: int, seed: int, out: Path) -> dict:
    """Play every ordered pair `episodes` times; write out/crossplay.png and out/crossplay.json; return the
    record (labels: member ids, * for held-out ones; mean and se [M, M] with seat 0 on the rows)."""
    env = Overcooked(pop.layout, pop.dynamics, horizon=pop.horizon)
    labels = [m.id + ("*" if m.heldout else "") for m in pop.members]
    mean, se, events = crossplay(env, pop.agent(), len(labels), episodes, jax.random.PRNGKey(seed))
    finals = [i for i, m in enumerate(pop.members) if m.checkpoint == "final"]
    share = tomato_share(events)
    record = {"members": labels, "mean": mean.tolist(), "se": se.tolist(), "episodes": episodes,
              "crossplay_gap_final": crossplay_gap(mean[np.ix_(finals, finals)]),
              "tomato_share": [None if np.isnan(x) else float(x) for x in share]}
    out = Path(out)
    png = crossplay_heatmap(mean, labels, out / "crossplay.png", f"{pop.method} {pop.layout}: cross-play")
    (out / "crossplay.json").write_text(json.dumps(record, indent=1))
    return {**record, "png": str(png), "json": str(out / "crossplay.json")}
