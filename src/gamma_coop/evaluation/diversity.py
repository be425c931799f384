"""How different the members of a population are.

crossplay_gap = 1 - mean off-diagonal cross-play return / mean self-play return, over the final members.
Members that share one convention score with each other as well as with themselves (gap ~ 0); members with
incompatible conventions (different routes, roles or recipes) fail with each other (gap -> 1). It is the
quantity a Cooperator must cover, and it does not reward merely bad members, because both terms are
returns of the same members.

strategy: per member, the share of its self-play pot fillings that are tomatoes (multi_strategy_counter's
onion-soup vs tomato-soup conventions): members above 1/2 make tomato soup.
"""

from __future__ import annotations

import numpy as np

from gamma_coop.overcooked import EVENTS


def crossplay_gap(mean: np.ndarray) -> float:
    m = np.asarray(mean, np.float64)
    n = len(m)
    if n < 2:
        return 0.0
    sp = np.diag(m).mean()
    xp = (m.sum() - np.trace(m)) / (n * n - n)
    return float(1.0 - xp / sp) if sp > 0 else 0.0


def tomato_share(events: np.ndarray) -> np.ndarray:
    """events [M, M, 2, K] from crossplay(): each member's tomato share of its self-play pottings."""
    onion, tomato = EVENTS.index("potting_onion"), EVENTS.index("potting_tomato")
    diag = np.stack([events[i, i].sum(0) for i in range(len(events))])  # [M, K], both seats
    total = diag[:, onion] + diag[:, tomato]
    return np.where(total > 0, diag[:, tomato] / np.maximum(total, 1e-9), np.nan)
