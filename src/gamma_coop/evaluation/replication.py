"""The Cooperator experiment replicated over base seeds: methods compared with the base seed as the unit.

One `gamma run` (one base seed) trains one population, one dataset of its play and one VAE per layout, then
several Cooperator seeds of each method against that single upstream draw. Welch tests over Cooperator seeds
(`gamma_coop.evaluation.stats`) treat that draw as fixed, so they answer "is X better than Y with this
population, dataset and VAE?". The claim is about the methods, whichever draw they get, so here the whole run is
replicated over base seeds and the base seed is the unit of replication: per base seed b, one difference

    d_b = mean over b's Cooperator seeds of the treatment - mean over b's Cooperator seeds of the control,

and the tests are over the d_b. Cooperator seeds only make each d_b more precise; they are not replicates.

Each hypothesis (treatment, control) reads H1: mean(treatment) > mean(control). The primary, pre-registered test
is the one-sided paired t-test over base seeds (H1: mean d > 0), Holm-Bonferroni corrected over the hypotheses of
one partner; significant when p (Holm) < ALPHA. Beside it, not corrected and not deciding anything: a one-sided
Wilcoxon signed-rank test (no normality assumed) and a percentile bootstrap 95% CI of mean d (resampling base
seeds).

Variance components of d (one-way random effects, method of moments):
- var_between: the sample variance of d_b over base seeds, what the tests see;
- var_within: the mean over base seeds of d_b's sampling variance from its Cooperator seeds,
  s_T^2 / n_T + s_C^2 / n_C; the part of var_between that more Cooperator seeds would remove;
- tau2 = max(0, var_between - var_within): the variance of the true effect across upstream draws, which only
  more base seeds average out.
Per arm (method), the same split of its returns: the variance of its per-base-seed means, and its pooled
within-base-seed variance of Cooperator-seed returns.

Each base seed's results document is what `pipeline` writes (`stats.final_values` reads it), plus a top-level
"base_seed".
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gamma_coop.evaluation import plots
from gamma_coop.evaluation.blocks import Cell, Figure, Heading, Paragraph, Table, num, render_html, render_markdown
from gamma_coop.evaluation.stats import ALPHA, final_values, holm, judged_with

Z95 = 1.959963984540054  # the normal 97.5% quantile: the ±1.96 SE bars of the figure


def analyse(documents: Sequence[dict], hypotheses: Sequence[tuple[str, str]], partners: Sequence[str] | None = None,
            n_boot: int = 10000, seed: int = 0) -> dict:
    """Test each hypothesis (treatment, control) with each partner over base seeds (see the module docstring).

    `partners` defaults to every partner of the documents, in order of first appearance; a base seed enters a
    partner's tests when its document lists that partner. A hypothesis is skipped for a partner when a method of
    it is not judged with that partner (`stats.judged_with`: PPO-BC-like methods on the human proxy); it does not
    count in Holm's m. Holm corrects the paired-t p-values over the hypotheses of one partner; the Wilcoxon p is
    reported uncorrected, beside it.

    Returns (JSON-serialisable; undefined statistics are nan):
      {"layout", "preset", "base_seeds", "hypotheses": [[treatment, control], ...], "n_boot", "seed", "alpha",
       "partners": {partner: [row, ...]}}, one row per hypothesis judged with that partner:
      {"treatment", "control", "n_base_seeds", "mean_d", "ci_low", "ci_high", "t", "p_t", "p_holm", "significant",
       "w", "p_wilcoxon", "var_between", "var_within", "tau2", "mde_80" (see `minimum_detectable_effect`),
       "arms": {"treatment": arm, "control": arm}, arm = {"method", "var_between_means", "var_within_pooled"},
       "per_base_seed": [{"base_seed", "d", "se_within", "mean_treatment", "mean_control", "n_treatment",
                          "n_control"}, ...]}
    """
    documents = sorted(documents, key=_base_seed)
    _check(documents, hypotheses)
    present = list(dict.fromkeys(p for doc in documents for p in doc["partners"]))
    partners = present if partners is None else list(partners)
    unknown = [p for p in partners if p not in present]
    if unknown:
        raise ValueError(f"no document has the partner(s) {', '.join(unknown)} (they have {', '.join(present)})")
    analysis = {"layout": documents[0]["layout"], "preset": documents[0]["preset"],
                "base_seeds": [_base_seed(doc) for doc in documents], "hypotheses": [list(h) for h in hypotheses],
                "n_boot": n_boot, "seed": seed, "alpha": ALPHA, "partners": {}}
    for partner in partners:
        with_partner = [doc for doc in documents if partner in doc["partners"]]
        rows = [_hypothesis_row(with_partner, treatment, control, partner, n_boot, seed)
                for treatment, control in hypotheses
                if all(judged_with(doc, m, partner) for doc in with_partner for m in (treatment, control))]
        for row, p_holm in zip(rows, holm([row["p_t"] for row in rows])):
            row["p_holm"], row["significant"] = float(p_holm), bool(p_holm < ALPHA)
        analysis["partners"][partner] = rows
    return analysis


def _check(documents: list[dict], hypotheses: Sequence[tuple[str, str]]) -> None:
    """One clear ValueError for input one analysis cannot mean anything with."""
    if not documents:
        raise ValueError("no results documents to analyse")
    seeds = [_base_seed(doc) for doc in documents]
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise ValueError(f"base seed(s) {repeated} appear in more than one document: each base seed is one run")
    for key in ("layout", "preset"):
        values = sorted({str(doc.get(key)) for doc in documents})
        if len(values) > 1:
            raise ValueError(f"documents of different {key}s mixed ({', '.join(values)}): one analysis is one "
                             f"layout and preset")
    for doc in documents:
        missing = sorted({m for pair in hypotheses for m in pair} - set(doc["methods"]))
        if missing:
            raise ValueError(f"base seed {doc['base_seed']} has no method {', '.join(missing)} (it has "
                             f"{', '.join(doc['methods'])})")


def _base_seed(doc: dict) -> int:
    if "base_seed" not in doc:
        raise ValueError(f"a results document ({doc.get('layout', '?')}, preset {doc.get('preset', '?')}) has no "
                         f"'base_seed': only documents of a replicated run can be analysed")
    return doc["base_seed"]


def _hypothesis_row(documents: list[dict], treatment: str, control: str, partner: str, n_boot: int,
                    seed: int) -> dict:
    methods = {"treatment": treatment, "control": control}
    arms = {arm: [final_values(doc, method, partner) for doc in documents] for arm, method in methods.items()}
    for arm, method in methods.items():
        empty = [_base_seed(doc) for doc, values in zip(documents, arms[arm]) if not len(values)]
        if empty:
            raise ValueError(f"{method} has no final returns with {partner} for base seed(s) {empty}")
    per_base_seed = [{"base_seed": _base_seed(doc), "d": float(t.mean() - c.mean()),
                      "se_within": float(np.sqrt(_sampling_variance(t) + _sampling_variance(c))),
                      "mean_treatment": float(t.mean()), "mean_control": float(c.mean()),
                      "n_treatment": len(t), "n_control": len(c)}
                     for doc, t, c in zip(documents, arms["treatment"], arms["control"])]
    d = np.array([b["d"] for b in per_base_seed])
    var_between = _sample_variance(d)
    var_within = float(np.mean([b["se_within"] ** 2 for b in per_base_seed]))
    t, p_t = paired_t_greater(d)
    w, p_wilcoxon = wilcoxon_greater(d)
    return {"treatment": treatment, "control": control, "n_base_seeds": len(d), "mean_d": float(d.mean()),
            **dict(zip(("ci_low", "ci_high"), bootstrap_ci(d, n_boot, seed))),
            "t": t, "p_t": p_t, "w": w, "p_wilcoxon": p_wilcoxon, "var_between": var_between, "var_within": var_within,
            # np.maximum, not max: a nan variance (one Cooperator seed) must stay nan, not become 0
            "tau2": float(np.maximum(0.0, var_between - var_within)),
            "mde_80": minimum_detectable_effect(float(np.sqrt(var_between)), len(d)),
            "arms": {arm: {"method": method, **_arm_components(arms[arm])} for arm, method in methods.items()},
            "per_base_seed": per_base_seed}


def _arm_components(values: list[np.ndarray]) -> dict:
    """An arm's variance of its per-base-seed means, and its within-base-seed variance of Cooperator-seed returns
    pooled over base seeds (each weighted by its degrees of freedom)."""
    dof = sum(len(v) - 1 for v in values)
    pooled = sum(float(np.sum((v - v.mean()) ** 2)) for v in values) / dof if dof else float("nan")
    return {"var_between_means": _sample_variance(np.array([v.mean() for v in values])),
            "var_within_pooled": pooled}


def _sample_variance(x: np.ndarray) -> float:
    return float(x.var(ddof=1)) if len(x) > 1 else float("nan")


def _sampling_variance(x: np.ndarray) -> float:
    """The variance of the mean of x: s^2 / n (nan from a single Cooperator seed)."""
    return _sample_variance(x) / len(x)


def bootstrap_ci(d: np.ndarray, n_boot: int, seed: int, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of mean(d), resampling base seeds; a generator seeded per call, so the CI of a
    hypothesis does not depend on which others are analysed. nan from fewer than 2 base seeds."""
    if len(d) < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(n_boot, len(d)))].mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(low), float(high)


def paired_t_greater(d: np.ndarray) -> tuple[float, float]:
    """One-sided one-sample t-test of H1: mean(d) > 0 over base seeds; returns (t, p).

    As `stats.welch_greater`: fewer than 2 values, (nan, nan); all d equal, the difference is certain: p = 0.0
    if d > 0 else 1.0 (t = +inf, -inf, or 0.0 when d is zero to floating-point tolerance). No scipy warning leaks.
    """
    from scipy import stats
    if len(d) < 2:
        return float("nan"), float("nan")
    if np.ptp(d) == 0:
        difference = 0.0 if np.isclose(d[0], 0.0) else d[0]
        return float(np.sign(difference) * np.inf) if difference else 0.0, 0.0 if difference > 0 else 1.0
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        result = stats.ttest_1samp(d, 0.0, alternative="greater")
    return float(result.statistic), float(result.pvalue)


def wilcoxon_greater(d: np.ndarray) -> tuple[float, float]:
    """One-sided Wilcoxon signed-rank test of H1: d is shifted above 0; returns (W+, p), exact where scipy does it.

    Zeros (d within floating-point tolerance of 0) carry no sign, so they are dropped before ranking (scipy's
    zero_method="wilcox"); all d zero leaves no evidence for H1: (0.0, 1.0). Fewer than 2 base seeds: (nan, nan).
    """
    from scipy import stats
    if len(d) < 2:
        return float("nan"), float("nan")
    d = np.where(np.isclose(d, 0.0), 0.0, d)
    if not d.any():
        return 0.0, 1.0
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        result = stats.wilcoxon(d, zero_method="wilcox", alternative="greater")
    return float(result.statistic), float(result.pvalue)


# ------------------------------------------------------------------------------------------------ planning
def power_paired_t(effect: float, sd: float, n: int, alpha: float = ALPHA) -> float:
    """Power of the one-sided paired t-test over n base seeds to detect a true mean difference `effect` when each
    d_b has standard deviation `sd`: P(T > t_{1-alpha, n-1}) for T non-central t with n - 1 degrees of freedom
    and non-centrality effect / sd * sqrt(n). nan for n < 2 (no test)."""
    from scipy import stats
    if sd <= 0:
        raise ValueError(f"the standard deviation of d must be positive (got {sd})")
    if n < 2:
        return float("nan")
    critical = stats.t.ppf(1 - alpha, n - 1)
    return float(stats.nct.sf(critical, n - 1, effect / sd * np.sqrt(n)))


def base_seeds_for_power(effect: float, sd: float, power: float = 0.8, alpha: float = ALPHA,
                         max_n: int = 200) -> int:
    """The smallest number of base seeds whose paired t-test reaches `power` (see `power_paired_t`)."""
    for n in range(2, max_n + 1):
        if power_paired_t(effect, sd, n, alpha) >= power:
            return n
    raise ValueError(f"{max_n} base seeds do not reach power {power} for effect {effect} with sd {sd}")


def minimum_detectable_effect(sd: float, n: int, power: float = 0.8, alpha: float = ALPHA) -> float:
    """The smallest true mean difference the paired t-test over n base seeds detects with `power`, when d has
    standard deviation `sd` (the plan's MDE, restated with the spread a run observed). nan without a test (n < 2)
    or without a spread (sd not positive)."""
    from scipy import optimize
    if n < 2 or not sd > 0:
        return float("nan")
    return float(optimize.brentq(lambda effect: power_paired_t(effect, sd, n, alpha) - power, 0.0, 100.0 * sd,
                                 xtol=1e-9 * sd))


# ------------------------------------------------------------------------------------------------ report
def write_replication_report(analysis: dict, out: Path) -> Path:
    """Write out/report.md, out/report.html (self-contained) and out/effects.png; returns report.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    title = f"GAMMA Cooperator experiment over base seeds: {analysis['layout']}"
    blocks = [Heading(1, title),
              Paragraph(f"Layout {analysis['layout']}, preset {analysis['preset']}, {len(analysis['base_seeds'])} "
                        f"base seeds ({', '.join(map(str, analysis['base_seeds']))}). Each base seed is one full "
                        f"run (population, dataset, VAE, Cooperators); per base seed, d = the treatment's mean over "
                        f"its Cooperator seeds - the control's. Primary test: one-sided paired t-test of mean d > 0 "
                        f"over base seeds, Holm-Bonferroni over the hypotheses of each partner, significant when p "
                        f"(Holm) < {analysis['alpha']}. Beside it, uncorrected: the one-sided Wilcoxon signed-rank "
                        f"p, and a percentile bootstrap 95% CI of mean d ({analysis['n_boot']} resamples of base "
                        f"seeds). var_between: variance of d over base seeds; var_within: mean sampling variance "
                        f"of d from the Cooperator seeds; tau²: max(0, var_between - var_within), the variance of "
                        f"the true effect across upstream draws. MDE: the smallest true mean d the paired t-test "
                        f"detects with power 0.8, given these base seeds and the observed SD of d."),
              Figure("d per base seed (± 1.96 SE from its Cooperator seeds) and mean d with its bootstrap 95% CI",
                     effects_figure(analysis, out / "effects.png"))]
    for partner, rows in analysis["partners"].items():
        blocks.append(Heading(2, f"with {partner}"))
        if rows:
            blocks += [_summary_table(rows), _arms_table(rows), _per_base_seed_table(rows)]
        else:
            blocks.append(Paragraph("No hypotheses judged with this partner.", note=True))
    (out / "report.md").write_text(render_markdown(blocks, out), encoding="utf-8")
    (out / "report.html").write_text(render_html(title, blocks), encoding="utf-8")
    return out / "report.md"


def _hypothesis(row: dict) -> str:
    return f"{row['treatment']} > {row['control']}"


def _summary_table(rows: list[dict]) -> Table:
    cells = []
    for r in rows:
        verdict = "n/a" if np.isnan(r["p_holm"]) else "yes" if r["significant"] else "no"
        ci = "n/a" if np.isnan(r["ci_low"]) else f"[{r['ci_low']:+.1f}, {r['ci_high']:+.1f}]"
        cells.append([Cell(_hypothesis(r)), Cell(str(r["n_base_seeds"])), Cell(num(r["mean_d"], "+.1f")), Cell(ci),
                      Cell(num(r["p_t"], ".3g")), Cell(num(r["p_holm"], ".3g")), Cell(num(r["p_wilcoxon"], ".3g")),
                      Cell(num(r["var_between"], ".1f")), Cell(num(r["var_within"], ".1f")),
                      Cell(num(r["tau2"], ".1f")), Cell(num(r["mde_80"], ".1f")), Cell(verdict, r["significant"])])
    return Table(["hypothesis", "base seeds", "mean d", "95% CI", "p (paired t)", "p (Holm)", "p (Wilcoxon)",
                  "var_between", "var_within", "tau²", "MDE (power 0.8)", "significant"], cells)


def _arms_table(rows: list[dict]) -> Table:
    cells = [[Cell(_hypothesis(r)), Cell(arm), Cell(a["method"]), Cell(num(a["var_between_means"], ".1f")),
              Cell(num(a["var_within_pooled"], ".1f"))] for r in rows for arm, a in r["arms"].items()]
    return Table(["hypothesis", "arm", "method", "variance of per-base-seed means",
                  "pooled within-base-seed variance"], cells)


def _per_base_seed_table(rows: list[dict]) -> Table:
    cells = [[Cell(_hypothesis(r)), Cell(str(b["base_seed"])), Cell(num(b["mean_treatment"], ".1f")),
              Cell(num(b["mean_control"], ".1f")), Cell(num(b["d"], "+.1f")), Cell(num(b["se_within"], ".1f")),
              Cell(str(b["n_treatment"])), Cell(str(b["n_control"]))] for r in rows for b in r["per_base_seed"]]
    return Table(["hypothesis", "base seed", "treatment mean", "control mean", "d", "SE within", "n treatment",
                  "n control"], cells)


def effects_figure(analysis: dict, path: Path) -> Path:
    """One panel per partner, one row per hypothesis: each base seed's d (± 1.96 SE within, small dots spread
    over the row) and below them the mean d with its bootstrap CI (a black diamond); a zero line."""
    plt = plots._pyplot()
    panels = {partner: rows for partner, rows in analysis["partners"].items() if rows}
    colours = plots._colours(list(map(str, analysis["base_seeds"])))
    height = max(2.5, 0.6 * max((len(rows) for rows in panels.values()), default=1) + 1.2)
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(5.2 * max(1, len(panels)), height), dpi=120,
                             squeeze=False)
    for ax, (partner, rows) in zip(axes[0], panels.items()):
        for y, r in enumerate(rows):
            seeds = r["per_base_seed"]
            offsets = np.linspace(0.1, 0.35, len(seeds)) if len(seeds) > 1 else [0.2]
            for b, dy in zip(seeds, offsets):
                ax.errorbar(b["d"], y + dy, xerr=Z95 * b["se_within"], fmt="o", ms=3, lw=0.8, capsize=0,
                            color=colours[str(b["base_seed"])], label=f"base seed {b['base_seed']}" if y == 0 else None)
            error = np.abs(np.array([[r["ci_low"]], [r["ci_high"]]]) - r["mean_d"])
            ax.errorbar(r["mean_d"], y - 0.15, xerr=error, fmt="D", ms=6, lw=2, capsize=4, color="black",
                        label="mean d, bootstrap 95% CI" if y == 0 else None)
        ax.axvline(0.0, color="grey", lw=0.8, ls="--")
        ax.set_yticks(range(len(rows)), [_hypothesis(r) for r in rows], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("d = treatment - control (mean final return)")
        ax.set_title(f"{analysis['layout']}: with {partner}", fontsize=9)
    if panels:
        axes[0, -1].legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        axes[0, 0].text(0.5, 0.5, "no hypotheses", ha="center", va="center", transform=axes[0, 0].transAxes)
    return plots._save(fig, path)
