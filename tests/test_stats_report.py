"""The Cooperator experiment's statistics (Welch tests, Holm-Bonferroni, the paper's hypotheses, normalised
scores), its figures, and its self-contained HTML / Markdown report, on random results documents."""

import math
import warnings

import numpy as np
import pytest
from scipy import stats as scipy_stats

from gamma_coop.evaluation import plots
from gamma_coop.evaluation.report import results_markdown, write_report
from gamma_coop.evaluation.stats import (across_layouts, comparisons, holm, hypotheses, normalised, normalised_summary,
                                         results_table, welch_greater)

METHODS = {  # name: (family, base, level of its returns)
    "FCP": ("baseline", None, 40.0),
    "FCP+GAMMA": ("gamma", "FCP", 70.0),
    "PPO-BC": ("baseline", None, 50.0),
    "GAMMA-HA-DFT": ("gamma-ha", None, 90.0),
}


def make_results(seed: int = 0, methods: dict = METHODS, layout: str = "cramped_room", seeds: int = 3,
                 points: int = 4) -> dict:
    """A results document as the pipeline writes it, with random returns around each method's level."""
    rng = np.random.default_rng(seed)
    partners = ["bc_test", "heldout"]
    doc = {"layout": layout, "preset": "quick", "seeds": seeds, "partners": partners, "methods": {},
           "stages": {"population": 120.0, "dataset": 10.0, "vae": 200.0}}
    for name, (family, base, level) in methods.items():
        final = {p: list(level + rng.normal(0, 5, seeds)) for p in partners}
        growth = np.linspace(0.1, 1.0, points)[:, None]
        curve = {"env_steps": list(range(0, 100_000 * points, 100_000)),
                 **{p: (growth * np.asarray(final[p])[None]).tolist() for p in partners}}
        doc["methods"][name] = {"family": family, "base": base, "final": final, "curve": curve, "train_s": 12.5}
    return doc


def with_finals(finals: dict[str, list[float]], partner: str = "bc_test") -> dict:
    """A results document with given final values for one partner (families and bases from METHODS)."""
    methods = {name: {"family": METHODS[name][0], "base": METHODS[name][1], "final": {partner: values}}
               for name, values in finals.items()}
    return {"layout": "cramped_room", "preset": "quick", "seeds": 3, "partners": [partner], "methods": methods}


# ---- statistics ------------------------------------------------------------------------------------------

def test_holm_hand_worked():
    # p = [0.01, 0.04, 0.03, 0.005], m = 4. Sorted: 0.005, 0.01, 0.03, 0.04, multiplied by m - rank:
    #   0.005 * 4 = 0.02
    #   0.01  * 3 = 0.03                       -> max(0.02, 0.03) = 0.03
    #   0.03  * 2 = 0.06                       -> max(0.03, 0.06) = 0.06
    #   0.04  * 1 = 0.04                       -> max(0.06, 0.04) = 0.06 (monotone)
    # back in the input order: [0.03, 0.06, 0.06, 0.02]
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # capped at 1: 0.8 * 2 = 1.6 -> 1, then max(1, 0.9) = 1
    np.testing.assert_allclose(holm([0.9, 0.8]), [1.0, 1.0])
    # nan stays nan and does not count: m = 2, so 0.01 * 2 = 0.02, 0.04 * 1 = 0.04
    np.testing.assert_allclose(holm([0.01, np.nan, 0.04]), [0.02, np.nan, 0.04])
    assert np.isnan(holm([np.nan, np.nan])).all() and holm([]).shape == (0,)


def test_study_report_uses_the_same_holm():
    from gamma_coop.study import report as study_report
    assert study_report.holm is holm


def test_welch_matches_a_hand_computation():
    a, b = [2.0, 4.0, 6.0], [1.0, 2.0, 3.0, 2.0]
    # mean(a) = 4, s_a^2 = (4 + 0 + 4) / 2 = 4, s_a^2 / n_a = 4/3
    # mean(b) = 2, s_b^2 = (1 + 0 + 1 + 0) / 3 = 2/3, s_b^2 / n_b = 1/6
    # t = (4 - 2) / sqrt(4/3 + 1/6) = 2 / sqrt(1.5)
    # Welch-Satterthwaite: df = (4/3 + 1/6)^2 / ((4/3)^2 / 2 + (1/6)^2 / 3) = 2.25 / (96/108 + 1/108) = 243/97
    t, p = welch_greater(a, b)
    assert t == pytest.approx(2 / math.sqrt(1.5))
    assert p == pytest.approx(scipy_stats.t.sf(2 / math.sqrt(1.5), 243 / 97))
    # the other direction of the one-sided test
    assert welch_greater(b, a)[1] == pytest.approx(1 - p)
    # one side constant: t = 3 / sqrt(0 + 1/3), df = (1/3)^2 / ((1/3)^2 / 2) = 2
    t, p = welch_greater([5.0, 5.0, 5.0], [1.0, 2.0, 3.0])
    assert t == pytest.approx(3 / math.sqrt(1 / 3)) and p == pytest.approx(scipy_stats.t.sf(t, 2))


def test_welch_degenerate_cases_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert all(math.isnan(v) for v in welch_greater([1.0], [1.0, 2.0]))
        assert all(math.isnan(v) for v in welch_greater([1.0, 2.0], []))
        assert welch_greater([3.0, 3.0], [1.0, 1.0, 1.0]) == (math.inf, 0.0)
        assert welch_greater([1.0, 1.0], [3.0, 3.0]) == (-math.inf, 1.0)
        assert welch_greater([0.1, 0.1, 0.1], [0.1, 0.1]) == (0.0, 1.0)
        _, p = welch_greater([1.0, 1.0, 1.0 + 1e-15], [1.0, 1.0, 1.0])   # nearly constant: scipy warns of
        assert 0.0 < p < 1.0                                                # precision loss, kept inside
        assert all(math.isnan(v) for v in welch_greater([5.0], [1.0, 1.0]))  # one value: undefined, even
        assert all(math.isnan(v) for v in welch_greater([5.0, 5.0], [1.0]))  # beside a constant side
        assert welch_greater([1.5, 1.5], [1.0, 1.0]) == (math.inf, 0.0)      # any difference, however small,
        assert welch_greater([0.1 + 0.2] * 3, [0.3] * 3) == (0.0, 1.0)       # but not a rounding error


def test_across_layouts_reads_every_layout_past_one_without_the_partner_or_a_test():
    no_proxy = {**with_finals({"FCP": [10.0, 11.0], "FCP+GAMMA": [50.0, 51.0]}, "heldout"), "layout": "a"}
    one_seed = {**with_finals({"FCP": [10.0, 11.0, 12.0], "FCP+GAMMA": [50.0], "GAMMA-HA-DFT": [90.0, 91.0, 90.5],
                               "PPO-BC": [10.0, 11.0, 12.0]}), "layout": "b"}  # FCP+GAMMA vs FCP: untestable
    clear = {**with_finals({"FCP": [10.0, 11.0, 12.0], "FCP+GAMMA": [50.0, 51.0, 52.0]}), "layout": "c"}
    counts = across_layouts([no_proxy, one_seed, clear], "bc_test")
    assert counts[("FCP+GAMMA", "FCP")] == (["c"], ["c"])
    assert counts[("GAMMA-HA-DFT", "FCP")] == (["b"], ["b"])
    untested = comparisons(with_finals({"FCP": [], "FCP+GAMMA": [1.0, 2.0]}), "bc_test")[0]
    assert math.isnan(untested.difference) and math.isnan(untested.p)  # no values: no difference, no test


def test_hypotheses_for_the_methods_present():
    methods = {**METHODS, "CoMeDi+GAMMA": ("gamma", "CoMeDi", 60.0), "GAMMA-Z": ("zcond", None, 60.0),
               "GAMMA-HA-FFT": ("gamma-ha", None, 80.0)}
    assert hypotheses(make_results(methods=methods)) == [
        ("FCP+GAMMA", "FCP"),                                 # CoMeDi+GAMMA: its base is absent
        ("GAMMA-HA-DFT", "FCP"), ("GAMMA-HA-DFT", "PPO-BC"),
        ("GAMMA-HA-FFT", "FCP"), ("GAMMA-HA-FFT", "PPO-BC"),
    ]
    assert hypotheses(make_results(methods={"FCP": METHODS["FCP"]})) == []


def test_methods_trained_on_a_model_of_humans_are_not_judged_on_the_human_proxy():
    doc = make_results(methods={**METHODS, "PPO-BC+GAMMA": ("gamma", "PPO-BC", 95.0)})
    doc["proxy"] = "bc_test"
    for name in ("PPO-BC", "PPO-BC+GAMMA"):
        doc["methods"][name]["exploits_proxy"] = True
    on_proxy = [("FCP+GAMMA", "FCP"), ("GAMMA-HA-DFT", "FCP")]
    assert hypotheses(doc, "bc_test") == on_proxy
    assert [(c.a, c.b) for c in comparisons(doc, "bc_test")] == on_proxy
    assert ("PPO-BC+GAMMA", "PPO-BC") in hypotheses(doc, "heldout")  # judged against the held-out agents
    assert ("GAMMA-HA-DFT", "PPO-BC") in hypotheses(doc, "heldout")
    # the best with the proxy, which normalises its column and is bold, is one of those judged on it; the others
    # get no normalised score there (not in a table cell, a chart or a mean over layouts)
    norm = normalised(doc, "bc_test")
    assert norm["GAMMA-HA-DFT"][0] == pytest.approx(1.0)
    assert all(math.isnan(x) for name in ("PPO-BC", "PPO-BC+GAMMA") for x in norm[name])
    assert normalised(doc, "heldout")["PPO-BC+GAMMA"][0] > 0            # judged against the held-out agents
    assert "PPO-BC" not in normalised_summary([doc], "bc_test")
    md = results_markdown(doc)
    assert md.count("(exploitable)") == 2 and "**95." not in md
    assert "| PPO-BC+GAMMA | gamma | 3 | 95.4 ± 2.4 (exploitable) | n/a |" in md   # no normalised score


def test_comparisons_are_holm_corrected_per_partner():
    doc = with_finals({"FCP": [40.0, 42.0, 41.0], "FCP+GAMMA": [70.0, 74.0, 72.0], "PPO-BC": [60.0, 50.0, 80.0],
                       "GAMMA-HA-DFT": [61.0, 52.0, 78.0]})
    result = comparisons(doc, "bc_test")
    assert [(c.a, c.b) for c in result] == hypotheses(doc)
    raw = [welch_greater(doc["methods"][a]["final"]["bc_test"], doc["methods"][b]["final"]["bc_test"])[1]
           for a, b in hypotheses(doc)]
    np.testing.assert_allclose([c.p for c in result], raw)
    np.testing.assert_allclose([c.p_holm for c in result], holm(raw))
    first = result[0]
    assert first.partner == "bc_test" and first.difference == pytest.approx(72.0 - 41.0)
    assert first.significant and first.p_holm < 0.05
    assert not result[2].significant                       # GAMMA-HA-DFT vs PPO-BC: about equal
    # too few seeds: p = nan, left out of the correction, never significant
    doc["methods"]["FCP"]["final"]["bc_test"] = [40.0]
    result = comparisons(doc, "bc_test")
    assert math.isnan(result[0].p) and math.isnan(result[0].p_holm) and not result[0].significant
    np.testing.assert_allclose([c.p_holm for c in result[1:]], holm([c.p for c in result[1:]]))


def test_normalised_by_the_best_method():
    doc = with_finals({"FCP": [40.0, 60.0], "FCP+GAMMA": [100.0, 100.0], "PPO-BC": [20.0]})
    scores = normalised(doc, "bc_test")
    assert scores["FCP+GAMMA"] == (1.0, 0.0)
    assert scores["FCP"] == pytest.approx((0.5, 10.0 / 100))   # SE of [40, 60] = 20/sqrt(2)/sqrt(2) = 10
    assert scores["PPO-BC"] == (0.2, 0.0)
    zero = normalised(with_finals({"FCP": [0.0, 0.0], "PPO-BC": [0.0]}), "bc_test")
    assert all(math.isnan(m) for m, _ in zero.values())
    small = normalised(with_finals({"FCP": [0.25, 0.25], "PPO-BC": [0.5]}), "bc_test")  # any positive best
    assert small == {"FCP": (0.5, 0.0), "PPO-BC": (1.0, 0.0)}


def test_normalised_summary_across_layouts():
    one = with_finals({"FCP": [50.0, 50.0], "FCP+GAMMA": [100.0, 100.0]})
    two = with_finals({"FCP": [30.0, 50.0], "FCP+GAMMA": [80.0, 80.0], "PPO-BC": [20.0, 20.0]})
    summary = normalised_summary([one, two], "bc_test")
    assert summary["FCP+GAMMA"] == (1.0, 0.0, 2)
    mean, se, n = summary["FCP"]       # 0.5 and 0.5 (SE 10/80) -> mean 0.5, SE sqrt(0 + 0.125^2) / 2
    assert (mean, n) == (0.5, 2) and se == pytest.approx(0.125 / 2)
    assert summary["PPO-BC"] == (0.25, 0.0, 1)
    one["layout"], two["layout"] = "a", "b"
    assert normalised_summary([one, two], "bc_test", layouts=["a"]) == {"FCP": (0.5, 0.0, 1),
                                                                        "FCP+GAMMA": (1.0, 0.0, 1)}


def test_a_final_return_that_is_not_finite_is_an_error_not_a_dropped_test():
    doc = with_finals({"FCP": [40.0, 42.0, 41.0], "FCP+GAMMA": [70.0, float("nan"), 72.0]})
    with pytest.raises(ValueError, match="FCP\\+GAMMA's final returns with bc_test are not all finite"):
        comparisons(doc, "bc_test")


def test_results_table():
    doc = make_results(seeds=4)
    doc["methods"]["PPO-BC"]["final"].pop("heldout")
    rows = results_table(doc)
    assert [r.method for r in rows] == list(METHODS) and rows[3].family == "gamma-ha"
    fcp = rows[0].scores["bc_test"]
    values = doc["methods"]["FCP"]["final"]["bc_test"]
    assert fcp.n == 4 and fcp.mean == pytest.approx(np.mean(values))
    assert fcp.se == pytest.approx(np.std(values, ddof=1) / 2)
    assert max(r.scores["heldout"].normalised for r in rows if r.scores["heldout"].n) == 1.0
    missing = rows[2].scores["heldout"]
    assert missing.n == 0 and math.isnan(missing.mean) and math.isnan(missing.normalised)


# ---- figures and report ----------------------------------------------------------------------------------

def test_bars_over_several_layouts(tmp_path):
    docs = [make_results(0), make_results(1, layout="coord_ring", methods={"FCP": METHODS["FCP"]})]
    for path in (plots.result_bars(docs, tmp_path / "bars.png"), plots.normalised_bars(docs, tmp_path / "n.png")):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from PIL import Image
    out = tmp_path_factory.mktemp("report")
    Image.new("RGB", (8, 8), "red").save(out / "latent.png")
    doc = make_results()
    doc["figures"] = {"latent": str(out / "latent.png"), "gif": str(out / "missing.gif")}
    path = write_report(doc, out)
    return out, path.read_text(encoding="utf-8")


def test_report_is_self_contained(report):
    out, text = report
    assert (out / "report.html").is_file() and text.startswith("<!DOCTYPE html>")
    assert all(name in text for name in ("FCP+GAMMA", "GAMMA-HA-DFT", "cramped_room", "quick"))
    assert text.count('src="data:image/png;base64,') == 4          # curves, bars, normalised, latent
    assert "p (Holm)" in text and "FCP+GAMMA &gt; FCP" in text and "GAMMA-HA-DFT &gt; PPO-BC" in text
    assert 'src="http' not in text and 'src="figures/' not in text and "href=" not in text
    assert "<script" not in text
    assert "file not found" in text and "missing.gif" in text      # the GIF is missing: a note, not a failure
    assert "population" in text and "330.0" in text                # stage timings and their total
    assert "<b>" in text                                           # the best per column
    for name in ("learning_curves.png", "bars.png", "normalised.png"):
        assert (out / "figures" / name).stat().st_size > 1000


def test_markdown_report(report):
    out, _ = report
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "| method | family | n seeds | vs bc_test |" in text and "| hypothesis |" in text
    assert "(figures/bars.png)" in text and "(latent.png)" in text
    assert "data:image" not in text
    printed = results_markdown(make_results())
    assert "| FCP+GAMMA > FCP |" in printed and "| GAMMA-HA-DFT | gamma-ha | 3 |" in printed
    uneven = make_results()
    uneven["methods"]["FCP"]["final"]["heldout"] = [1.0]
    assert "| FCP | baseline | bc_test 3, heldout 1 |" in results_markdown(uneven)


def test_report_escapes_names_and_survives_missing_parts(tmp_path):
    methods = {"<script>alert(1)</script>": ("baseline", None, 40.0), "A|B": ("gamma-ha", None, 50.0)}
    doc = make_results(methods=methods)
    for method in doc["methods"].values():
        method.pop("curve")
    doc.pop("stages")
    text = write_report(doc, tmp_path).read_text(encoding="utf-8")
    assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "No learning curves" in text and "not produced by this run" in text and "No stage timings" in text
    assert "A\\|B" in (tmp_path / "report.md").read_text(encoding="utf-8")
