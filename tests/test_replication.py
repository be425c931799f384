"""The experiment replicated over base seeds (`evaluation.replication`): the base seed is the unit, on results
documents built by hand, and the power calculation that sizes the plan."""

import json
import math
import statistics
import warnings

import numpy as np
import pytest
from scipy import stats as scipy_stats

from gamma_coop.evaluation import stats
from gamma_coop.evaluation.replication import (analyse, base_seeds_for_power, minimum_detectable_effect,
                                               paired_t_greater, power_paired_t, wilcoxon_greater,
                                               write_replication_report)

FAMILIES = {  # name: (family, base, exploits_proxy)
    "FCP": ("baseline", None, False),
    "FCP+GAMMA": ("gamma", "FCP", False),
    "PPO-BC": ("baseline", None, True),
    "GAMMA-HA-DFT": ("gamma-ha", None, False),
}
GAMMA = ("FCP+GAMMA", "FCP")
HA = ("GAMMA-HA-DFT", "FCP")
SPREAD = np.array([-1.0, 0.0, 1.0])  # the Cooperator seeds around their base seed's level


def document(base_seed: int, finals: dict[str, dict[str, list[float]]], layout: str = "cramped_room",
             preset: str = "quick") -> dict:
    """One base seed's results document: per method, per partner, one final return per Cooperator seed."""
    partners = list(dict.fromkeys(p for per_partner in finals.values() for p in per_partner))
    methods = {name: {"family": FAMILIES[name][0], "base": FAMILIES[name][1], "exploits_proxy": FAMILIES[name][2],
                      "final": {p: list(map(float, v)) for p, v in per_partner.items()}}
               for name, per_partner in finals.items()}
    return {"base_seed": base_seed, "layout": layout, "preset": preset, "seeds": 3, "partners": partners,
            "proxy": "bc_test", "methods": methods}


def replicated(effects, partner: str = "heldout", level: float = 50.0, noise: float = 1.0) -> list[dict]:
    """Base seed b: FCP at `level`, FCP+GAMMA at `level` + effects[b], three Cooperator seeds each."""
    return [document(b, {"FCP": {partner: level + noise * SPREAD}, "FCP+GAMMA": {partner: level + e + noise * SPREAD}})
            for b, e in enumerate(effects)]


def only_row(analysis: dict, partner: str = "heldout") -> dict:
    (row,) = analysis["partners"][partner]
    return row


# ---- the unit is the base seed -----------------------------------------------------------------------------

def test_differences_and_variance_components_by_hand():
    # 6 base seeds; base seed 5 has 5 Cooperator seeds of the treatment, so the per-base-seed mean of d differs
    # from the difference of means pooled over every Cooperator seed
    treatment = [[60, 62, 64], [48, 50, 55], [70, 71, 72], [52, 58, 61], [66, 60, 63], [40, 42, 44, 100, 104]]
    control = [[50, 51, 55], [49, 52, 50], [58, 60, 59], [55, 54, 56], [61, 62, 57], [44, 46, 45]]
    documents = [document(b, {"FCP+GAMMA": {"heldout": t}, "FCP": {"heldout": c}})
                 for b, (t, c) in enumerate(zip(treatment, control))]
    row = only_row(analyse(documents[::-1], [GAMMA]))  # order of the documents does not matter

    d = [statistics.mean(t) - statistics.mean(c) for t, c in zip(treatment, control)]
    within = [statistics.variance(t) / len(t) + statistics.variance(c) / len(c) for t, c in zip(treatment, control)]
    assert [b["base_seed"] for b in row["per_base_seed"]] == list(range(6))
    np.testing.assert_allclose([b["d"] for b in row["per_base_seed"]], d)
    np.testing.assert_allclose([b["se_within"] for b in row["per_base_seed"]], np.sqrt(within))
    assert [(b["n_treatment"], b["n_control"]) for b in row["per_base_seed"]] == [(3, 3)] * 5 + [(5, 3)]
    assert row["n_base_seeds"] == 6
    assert row["mean_d"] == pytest.approx(statistics.mean(d))
    pooled = statistics.mean(sum(treatment, [])) - statistics.mean(sum(control, []))
    assert abs(row["mean_d"] - pooled) > 0.4  # the constructed case tells the two apart
    assert row["var_between"] == pytest.approx(statistics.variance(d))
    assert row["var_within"] == pytest.approx(statistics.mean(within))
    assert row["tau2"] == pytest.approx(max(0.0, statistics.variance(d) - statistics.mean(within)))
    assert row["tau2"] > 0
    assert row["mde_80"] == pytest.approx(minimum_detectable_effect(statistics.stdev(d), len(d)))

    for arm, values in (("treatment", treatment), ("control", control)):
        components = row["arms"][arm]
        assert components["var_between_means"] == pytest.approx(statistics.variance(map(statistics.mean, values)))
        squares = sum(sum((x - statistics.mean(v)) ** 2 for x in v) for v in values)
        assert components["var_within_pooled"] == pytest.approx(squares / sum(len(v) - 1 for v in values))
    assert row["arms"]["treatment"]["method"] == "FCP+GAMMA" and row["arms"]["control"]["method"] == "FCP"
    json.dumps(analyse(documents, [GAMMA]))  # the analysis is a JSON document


def test_tau2_is_zero_when_the_spread_is_all_sampling_noise():
    # every base seed has the same true effect: d varies less than its Cooperator seeds' noise says it would
    row = only_row(analyse(replicated([5.0, 5.2, 4.9, 5.1], noise=10.0), [GAMMA]))
    assert row["var_between"] < row["var_within"]
    assert row["tau2"] == 0.0


def test_welch_over_cooperator_seeds_significant_but_not_over_base_seeds():
    # the upstream draw decides the sign: d flips between base seeds, each with tight Cooperator seeds
    effects = [30.0, -10.0, 25.0, -12.0, 28.0, -8.0]
    documents = replicated(effects)
    # one run alone (base seed 0), as today's analysis sees it: significant
    (welch,) = stats.comparisons(documents[0], "heldout")
    assert welch.significant
    # and Welch over every Cooperator seed, pooling the base seeds as if they were one draw: significant too
    pooled = [np.concatenate([stats.final_values(doc, m, "heldout") for doc in documents]) for m in GAMMA]
    assert stats.welch_greater(*pooled)[1] < 0.05
    row = only_row(analyse(documents, [GAMMA]))
    assert row["mean_d"] == pytest.approx(np.mean(effects))
    assert row["p_t"] > 0.1 and row["p_wilcoxon"] > 0.1
    assert not row["significant"]
    assert row["ci_low"] < 0 < row["ci_high"]


def test_clear_positive_effect_in_every_base_seed():
    effects = np.array([6.0, 8.0, 5.0, 9.0, 7.0, 10.0])
    row = only_row(analyse(replicated(effects), [GAMMA]))
    # one-sided, by hand: t = mean / (s / sqrt(n)), p = P(T_{n-1} > t)
    t = effects.mean() / (effects.std(ddof=1) / math.sqrt(len(effects)))
    assert row["t"] == pytest.approx(t)
    assert row["p_t"] == pytest.approx(scipy_stats.t.sf(t, len(effects) - 1))
    assert row["p_t"] < 1e-3
    # exact signed-rank: all 6 positive is the single most extreme of 2^6 sign patterns
    assert row["p_wilcoxon"] == pytest.approx(1 / 64)
    assert row["significant"] and row["p_holm"] == row["p_t"]  # one hypothesis: Holm leaves p alone
    # the other direction: the one-sided tests see no evidence
    against = only_row(analyse(replicated(-effects), [GAMMA]))
    assert against["p_t"] > 0.99 and against["p_wilcoxon"] == pytest.approx(1.0)  # P(W+ >= 0)


def test_degenerate_tests():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no scipy warning leaks
        assert all(math.isnan(x) for x in paired_t_greater(np.array([3.0])) + wilcoxon_greater(np.array([3.0])))
        assert paired_t_greater(np.array([2.0, 2.0, 2.0])) == (math.inf, 0.0)
        assert paired_t_greater(np.array([-2.0, -2.0])) == (-math.inf, 1.0)
        assert paired_t_greater(np.full(3, 0.1 + 0.2 - 0.3)) == (0.0, 1.0)  # zero to floating-point tolerance
        assert wilcoxon_greater(np.full(4, 0.1 + 0.2 - 0.3)) == (0.0, 1.0)
        # zeros are dropped before ranking: W+ = 1 + 2 + 3 and p = 1/8, as for the nonzero differences alone
        assert wilcoxon_greater(np.array([0.0, 0.0, 1.0, 2.0, 3.0])) == pytest.approx((6.0, 1 / 8))
        assert wilcoxon_greater(np.array([1.0, 2.0, 3.0])) == pytest.approx((6.0, 1 / 8))
        nearly = replicated([4.0, 4.0 + 1e-13, 4.0])
        assert only_row(analyse(nearly, [GAMMA]))["p_t"] < 1e-6


def test_one_cooperator_seed_leaves_the_within_variance_undefined():
    documents = [document(b, {"FCP+GAMMA": {"heldout": [50.0 + b]}, "FCP": {"heldout": [48.0]}}) for b in range(3)]
    row = only_row(analyse(documents, [GAMMA]))
    assert row["var_between"] == pytest.approx(1.0)
    assert math.isnan(row["var_within"]) and math.isnan(row["tau2"])  # not 0: nothing was measured


# ---- bootstrap ------------------------------------------------------------------------------------------------

def test_bootstrap_ci_deterministic_contains_the_mean_and_narrows_with_more_base_seeds():
    effects = [3.0, -1.0, 6.0, 2.0, 8.0, 0.0]
    row = only_row(analyse(replicated(effects), [GAMMA], seed=7))
    again = only_row(analyse(replicated(effects), [GAMMA], seed=7))
    other = only_row(analyse(replicated(effects), [GAMMA], seed=8))
    assert (row["ci_low"], row["ci_high"]) == (again["ci_low"], again["ci_high"])
    assert (row["ci_low"], row["ci_high"]) != (other["ci_low"], other["ci_high"])
    assert row["ci_low"] < row["mean_d"] < row["ci_high"]
    assert min(effects) <= row["ci_low"] and row["ci_high"] <= max(effects)
    # four times the base seeds with the same spread: about half as wide
    more = only_row(analyse(replicated(effects * 4), [GAMMA], seed=7))
    assert more["mean_d"] == pytest.approx(row["mean_d"])
    width, narrower = row["ci_high"] - row["ci_low"], more["ci_high"] - more["ci_low"]
    assert 0.35 < narrower / width < 0.65


# ---- Holm and the partners ----------------------------------------------------------------------------------

def holm_documents() -> list[dict]:
    """Two hypotheses with each of two partners, moderately significant, so that Holm changes their p."""
    gamma = [3.0, 1.0, 4.0, -0.5, 2.5, 1.5]
    ha = [2.0, 3.5, -1.0, 4.0, 1.0, 2.5]
    return [document(b, {"FCP": {"heldout": 50 + SPREAD, "bc_test": 30 + SPREAD},
                         "FCP+GAMMA": {"heldout": 50 + g + SPREAD, "bc_test": 30 + 2 * g + SPREAD},
                         "GAMMA-HA-DFT": {"heldout": 50 + h + SPREAD, "bc_test": 30 + 0.5 * h + SPREAD}})
            for b, (g, h) in enumerate(zip(gamma, ha))]


def test_holm_over_the_hypotheses_of_one_partner():
    analysis = analyse(holm_documents(), [GAMMA, HA])
    assert list(analysis["partners"]) == ["heldout", "bc_test"]
    for rows in analysis["partners"].values():
        assert [(r["treatment"], r["control"]) for r in rows] == [GAMMA, HA]
        p = [r["p_t"] for r in rows]
        np.testing.assert_allclose([r["p_holm"] for r in rows], stats.holm(p))
        assert all(r["p_holm"] > r["p_t"] for r in rows)  # the correction did something
        assert [r["significant"] for r in rows] == [bool(x < 0.05) for x in stats.holm(p)]
    only_heldout = analyse(holm_documents(), [GAMMA, HA], partners=["heldout"])
    assert list(only_heldout["partners"]) == ["heldout"]
    assert only_heldout["partners"]["heldout"] == analysis["partners"]["heldout"]


def test_a_method_not_judged_with_the_proxy_is_skipped_for_it():
    documents = [document(b, {"FCP": {"heldout": 50 + SPREAD, "bc_test": 30 + SPREAD},
                              "FCP+GAMMA": {"heldout": 54 + b + SPREAD, "bc_test": 33 + b + SPREAD},
                              "PPO-BC": {"heldout": 45 + SPREAD, "bc_test": 90 + SPREAD}}) for b in range(4)]
    analysis = analyse(documents, [GAMMA, ("FCP+GAMMA", "PPO-BC")])
    assert [r["control"] for r in analysis["partners"]["heldout"]] == ["FCP", "PPO-BC"]
    (proxy,) = analysis["partners"]["bc_test"]
    assert proxy["control"] == "FCP"
    assert proxy["p_holm"] == proxy["p_t"]  # skipped, it does not count in Holm's m


# ---- bad input ----------------------------------------------------------------------------------------------

def test_bad_input_is_refused_with_a_clear_error():
    documents = replicated([1.0, 2.0, 3.0])
    unseeded = [dict(doc) for doc in documents]
    del unseeded[1]["base_seed"]
    with pytest.raises(ValueError, match="no 'base_seed'"):
        analyse(unseeded, [GAMMA])
    with pytest.raises(ValueError, match=r"base seed\(s\) \[1\] appear in more than one"):
        analyse(documents + [documents[1]], [GAMMA])
    with pytest.raises(ValueError, match="base seed 0 has no method GAMMA-HA-DFT"):
        analyse(documents, [GAMMA, HA])
    finals = {m: {"heldout": [1.0, 2.0]} for m in GAMMA}
    with pytest.raises(ValueError, match="different layouts mixed"):
        analyse(documents + [document(9, finals, layout="forced_coordination")], [GAMMA])
    with pytest.raises(ValueError, match="different presets mixed"):
        analyse(documents + [document(9, finals, preset="paper")], [GAMMA])
    with pytest.raises(ValueError, match="no document has the partner"):
        analyse(documents, [GAMMA], partners=["bc_test"])
    unevaluated = replicated([1.0, 2.0])
    unevaluated[1]["methods"]["FCP"]["final"]["heldout"] = []
    with pytest.raises(ValueError, match=r"FCP has no final returns with heldout for base seed\(s\) \[1\]"):
        analyse(unevaluated, [GAMMA])
    with pytest.raises(ValueError, match="no results documents"):
        analyse([], [GAMMA])


# ---- power --------------------------------------------------------------------------------------------------

def test_power_matches_monte_carlo_and_the_textbook():
    effect, sd, n, alpha = 1.0, 1.5, 8, 0.05
    d = np.random.default_rng(0).normal(effect, sd, size=(40_000, n))
    t = d.mean(axis=1) / (d.std(axis=1, ddof=1) / math.sqrt(n))
    simulated = float(np.mean(t > scipy_stats.t.ppf(1 - alpha, n - 1)))  # MC standard error ~0.0025
    assert power_paired_t(effect, sd, n, alpha) == pytest.approx(simulated, abs=0.01)
    # G*Power: one-tailed one-sample t, d = 0.5, alpha 0.05, power 0.8 -> n = 27 (actual power 0.8118)
    assert power_paired_t(0.5, 1.0, 27) == pytest.approx(0.8118, abs=1e-4)
    assert base_seeds_for_power(0.5, 1.0) == 27


def test_power_grows_with_n_and_the_plan_is_the_smallest_n():
    powers = [power_paired_t(4.0, 6.0, n) for n in range(2, 30)]
    assert all(a < b for a, b in zip(powers, powers[1:]))
    assert math.isnan(power_paired_t(4.0, 6.0, 1))
    for target in (0.5, 0.8, 0.9):
        n = base_seeds_for_power(4.0, 6.0, target)
        assert power_paired_t(4.0, 6.0, n) >= target > power_paired_t(4.0, 6.0, n - 1)
    with pytest.raises(ValueError, match="do not reach power"):
        base_seeds_for_power(0.1, 10.0, max_n=20)


# ---- report -------------------------------------------------------------------------------------------------

def test_report_writes_markdown_html_and_the_effects_figure(tmp_path):
    documents = holm_documents()
    documents[2]["methods"]["FCP"]["final"]["bc_test"] = [30.0]  # one Cooperator seed: no SE bar, still drawn
    analysis = analyse(documents, [GAMMA, HA])
    path = write_replication_report(json.loads(json.dumps(analysis)), tmp_path / "replication")
    assert path == tmp_path / "replication" / "report.md"
    text = path.read_text()
    for header in ("| hypothesis | base seeds | mean d | 95% CI | p (paired t) | p (Holm) | p (Wilcoxon) | "
                   "var_between | var_within | tau² | MDE (power 0.8) | significant |", "| base seed |",
                   "with heldout", "with bc_test", "FCP+GAMMA > FCP", "![", "effects.png"):
        assert header in text
    row = analysis["partners"]["heldout"][0]
    assert f"{row['mean_d']:+.1f}" in text and f"{row['p_t']:.3g}" in text
    assert (tmp_path / "replication" / "effects.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "data:image/png;base64," in (tmp_path / "replication" / "report.html").read_text()


def test_the_minimum_detectable_effect_is_where_the_power_reaches_the_goal():
    mde = minimum_detectable_effect(30.0, 10)
    assert power_paired_t(mde, 30.0, 10) == pytest.approx(0.8, abs=1e-6)
    assert power_paired_t(0.99 * mde, 30.0, 10) < 0.8 < power_paired_t(1.01 * mde, 30.0, 10)
    assert 25 < mde < 31  # the plan's table: 30.0 for SD 35 at 10 base seeds scales to about 25.7 for SD 30
    assert minimum_detectable_effect(30.0, 20) < mde and minimum_detectable_effect(60.0, 10) == pytest.approx(2 * mde)
    assert math.isnan(minimum_detectable_effect(30.0, 1)) and math.isnan(minimum_detectable_effect(0.0, 10))
