"""Statistics of the Cooperator experiment, as the paper reports them: mean +- standard error over seeds, returns
normalised by the best method of the layout, and one-sided Welch t-tests of the paper's hypotheses ("X+GAMMA >
X", "GAMMA-HA > each baseline") with the Holm-Bonferroni correction over the hypotheses of one partner.

Everything reads the results document of the pipeline (see `gamma_coop.evaluation.report`): per method its
family, its base and per evaluation partner one final value per seed.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence

import numpy as np

from gamma_coop.partners.rollout import mean_se

ALPHA = 0.05


@dataclasses.dataclass(frozen=True)
class Comparison:
    a: str
    b: str
    partner: str
    difference: float        # mean(a) - mean(b)
    t: float
    p: float                 # one-sided Welch, H1: mean(a) > mean(b)
    p_holm: float            # Holm-Bonferroni over the hypotheses of this partner
    significant: bool        # p_holm < ALPHA


@dataclasses.dataclass(frozen=True)
class Score:
    mean: float
    se: float
    n: int                   # seeds
    normalised: float        # mean / the best method's mean for this partner
    normalised_se: float


@dataclasses.dataclass(frozen=True)
class TableRow:
    method: str
    family: str
    scores: dict[str, Score]  # partner -> score


def welch_greater(a, b) -> tuple[float, float]:
    """One-sided Welch t-test of H1: mean(a) > mean(b); returns (t, p).

    Degenerate cases, decided here rather than by scipy (which warns or returns nan):
    - fewer than 2 values on either side: the test is undefined, (nan, nan);
    - both sides constant (zero variance): the difference is certain, p = 0.0 if mean(a) > mean(b) else 1.0,
      with t = +inf, -inf, or 0.0 when the means are equal (to floating-point tolerance).
    No scipy warning leaks out (e.g. its precision-loss warning for nearly constant samples).
    """
    from scipy import stats
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if len(a) < 2 or len(b) < 2:
        return float("nan"), float("nan")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        difference = 0.0 if np.isclose(a[0], b[0]) else a[0] - b[0]  # 0.1 + 0.2 vs 0.3 is no difference
        return float(np.sign(difference) * np.inf) if difference else 0.0, 0.0 if difference > 0 else 1.0
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        result = stats.ttest_ind(a, b, equal_var=False, alternative="greater")
    return float(result.statistic), float(result.pvalue)


def holm(p_values) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values (step-down, monotone, capped at 1).

    The k-th smallest of m p-values (k = 0, 1, ...) becomes max over j <= k of min(1, (m - j) p_(j)). nan
    p-values (tests that could not be done) stay nan and are not counted in m."""
    p = np.asarray(p_values, np.float64)
    adjusted = np.full_like(p, np.nan)
    valid = np.flatnonzero(~np.isnan(p))
    running = 0.0
    for rank, i in enumerate(valid[np.argsort(p[valid])]):
        running = max(running, min(1.0, (len(valid) - rank) * p[i]))
        adjusted[i] = running
    return adjusted


def hypotheses(results: dict, partner: str | None = None) -> list[tuple[str, str]]:
    """The paper's hypotheses (a > b) among the methods present, in display order: (X+GAMMA, X) for every
    "gamma" method whose base is present, then (GAMMA-HA, B) for every "gamma-ha" method and "baseline" B.
    With the human proxy as `partner`, none that involves a method trained against a model of the human data
    (`exploits_proxy`: PPO-BC, PPO-BC+GAMMA), as the paper does not judge those on the proxy."""
    methods = results["methods"]
    pairs = [(name, m["base"]) for name, m in methods.items()
             if m.get("family") == "gamma" and m.get("base") in methods]
    baselines = [name for name, m in methods.items() if m.get("family") == "baseline"]
    pairs += [(name, b) for name, m in methods.items() if m.get("family") == "gamma-ha" for b in baselines]
    if partner is not None and partner == results.get("proxy"):
        pairs = [(a, b) for a, b in pairs if not (exploits_proxy(results, a) or exploits_proxy(results, b))]
    return pairs


def exploits_proxy(results: dict, method: str) -> bool:
    return bool(results["methods"][method].get("exploits_proxy"))


def judged_with(results: dict, method: str, partner: str) -> bool:
    """Whether `method` is judged with `partner`: not with the human proxy when trained against a model of the
    same humans (the paper's protocol)."""
    return not (partner == results.get("proxy") and exploits_proxy(results, method))


def final_values(results: dict, method: str, partner: str) -> np.ndarray:
    """One value per seed: the method's final return with `partner` (empty when it was not evaluated). A value
    that is not finite is an error: a test left out silently would change Holm's m and the across-layout counts."""
    values = np.asarray(results["methods"][method].get("final", {}).get(partner, []), np.float64)
    if not np.isfinite(values).all():
        raise ValueError(f"{results.get('layout', '?')}: {method}'s final returns with {partner} are not all "
                         f"finite ({values.tolist()}); evaluate it again")
    return values


def comparisons(results: dict, partner: str) -> list[Comparison]:
    """Welch tests of `hypotheses(results)` with `partner`, Holm-corrected over these hypotheses."""
    tests = []
    for a, b in hypotheses(results, partner):
        x, y = final_values(results, a, partner), final_values(results, b, partner)
        tests.append((a, b, _mean(x) - _mean(y), *welch_greater(x, y)))
    adjusted = holm([p for *_, p in tests])
    return [Comparison(a, b, partner, difference, t, p, float(p_holm), bool(p_holm < ALPHA))
            for (a, b, difference, t, p), p_holm in zip(tests, adjusted)]


def normalised(results: dict, partner: str) -> dict[str, tuple[float, float]]:
    """Each method's (mean, SE) over seeds divided by the best method's mean with `partner`, as the paper
    normalises by the best method of each layout. With the human proxy, only the methods judged on it: the others
    get nan, and are not the best. All nan when no method has a positive mean."""
    raw = {name: _mean_se(final_values(results, name, partner)) if judged_with(results, name, partner)
           else (float("nan"), float("nan")) for name in results["methods"]}
    best = max((mean for mean, _ in raw.values() if not np.isnan(mean)), default=float("nan"))
    scale = 1.0 / best if best > 0 else float("nan")
    return {name: (mean * scale, se * scale) for name, (mean, se) in raw.items()}


def normalised_summary(documents: Sequence[dict], partner: str,
                       layouts: Sequence[str] | None = None) -> dict[str, tuple[float, float, int]]:
    """Across layouts: per method (mean of its normalised means, SE of that mean, number of layouts), the SE
    combining the per-layout SEs as independent estimates, sqrt(sum se^2) / L. A method is averaged over the
    layouts where it has a value (of `layouts`, when given), in order of first appearance."""
    per_method: dict[str, list[tuple[float, float]]] = {}
    for results in documents:
        if layouts is not None and results["layout"] not in layouts:
            continue
        for name, (mean, se) in normalised(results, partner).items():
            if not np.isnan(mean):
                per_method.setdefault(name, []).append((mean, se))
    summary = {}
    for name, values in per_method.items():
        means, ses = np.array(values).T
        summary[name] = (float(means.mean()), float(np.sqrt(np.sum(ses ** 2)) / len(ses)), len(ses))
    return summary


def across_layouts(documents: Sequence[dict], partner: str) -> dict[tuple[str, str], tuple[list[str], list[str]]]:
    """Per hypothesis (a, b) tested with `partner` on some layout: (the layouts where it is significant after
    each layout's Holm correction, the layouts where it was tested), in order of first appearance."""
    counts: dict[tuple[str, str], tuple[list[str], list[str]]] = {}
    for results in documents:
        if partner not in results["partners"]:
            continue
        for c in comparisons(results, partner):
            if np.isnan(c.p):
                continue
            significant, tested = counts.setdefault((c.a, c.b), ([], []))
            tested.append(results["layout"])
            if c.significant:
                significant.append(results["layout"])
    return counts


def results_table(results: dict) -> list[TableRow]:
    """One row per method (display order): mean +- SE over seeds, n seeds and the normalised score per partner."""
    norms = {partner: normalised(results, partner) for partner in results["partners"]}
    rows = []
    for name, method in results["methods"].items():
        scores = {}
        for partner in results["partners"]:
            values = final_values(results, name, partner)
            scores[partner] = Score(*_mean_se(values), len(values), *norms[partner][name])
        rows.append(TableRow(name, method.get("family", ""), scores))
    return rows


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if len(x) else float("nan")


def _mean_se(x: np.ndarray) -> tuple[float, float]:
    return mean_se(x) if len(x) else (float("nan"), float("nan"))
