"""The Cooperator experiment's report: one self-contained HTML file (figures embedded as data URIs, so it can
be mailed or archived alone; no JS, no external references) and the same content as Markdown, which reads in a
terminal or on GitHub with its PNGs beside it.

The report is first built as a list of blocks (headings, paragraphs, tables, figures) and then rendered to each
format, so the two never drift apart.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from gamma_coop.evaluation import plots
from gamma_coop.evaluation.blocks import (Block, Cell, Figure, Heading, Paragraph, Table, mean_se_text, num,
                                          render_html, render_markdown)
from gamma_coop.evaluation.coverage import TABLE_HEADERS, claim_text, table_rows
from gamma_coop.evaluation.stats import (ALPHA, across_layouts, comparisons, final_values, judged_with,
                                         normalised_summary, results_table)



def write_report(results: dict, out: Path) -> Path:
    """Write report.html (self-contained), report.md and the PNG figures (out/figures/); returns report.html."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    blocks = (_title_blocks(results) + _table_blocks(results) + _vae_blocks(results, out)
              + _figure_blocks(results, out) + _timing_blocks(results))
    (out / "report.md").write_text(render_markdown(blocks, out), encoding="utf-8")
    path = out / "report.html"
    path.write_text(render_html(_title(results), blocks), encoding="utf-8")
    return path


def write_grid_report(grid: dict, out: Path) -> Path:
    """The grid's report (`gamma grid`): across layouts first, then each layout's tables; returns report.html."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    documents = grid["layouts"]
    blocks = _grid_summary_blocks(grid, out) + _grid_vae_blocks(documents)
    for results in documents:
        partners = f"Evaluation partners: {', '.join(results['partners'])}"
        blocks += [Heading(2, f"Layout {results['layout']}"),
                   Paragraph(f"{partners}; full report with figures:",
                             link=f"{Path(os.path.relpath(Path(results['out']), out)).as_posix()}/report/report.md")
                   if results.get("out") else Paragraph(f"{partners}.")]
        blocks += _table_blocks(results, level=3)
    blocks += _grid_timing_blocks(grid)
    (out / "report.md").write_text(render_markdown(blocks, out), encoding="utf-8")
    path = out / "report.html"
    path.write_text(render_html(blocks[0].text, blocks), encoding="utf-8")
    return path


def _grid_summary_blocks(grid: dict, out: Path) -> list[Block]:
    documents = grid["layouts"]
    cfg = grid["config"]
    partners = list(dict.fromkeys(p for results in documents for p in results["partners"]))
    blocks: list[Block] = [
        Heading(1, f"GAMMA Cooperator experiment on {len(documents)} layouts"),
        Paragraph(f"Preset {cfg['preset']}, {documents[0]['seeds'] if documents else '?'} seeds per method; layouts "
                  f"{', '.join(r['layout'] for r in documents)}; methods {', '.join(cfg['methods'])} (those "
                  f"needing human data only where the 2019 trials exist). Evaluation partners: "
                  f"{'; '.join(map(partner_description, partners))}."),
        Heading(2, "Across layouts")]
    blocks.append(Paragraph("Final return per method and layout, mean ± SE over seeds (the best of each layout in "
                            "bold), and its return normalised by the best method of each layout, averaged over the "
                            "layouts where it ran. With the human proxy, the methods trained against a model of "
                            "the same humans are left out (the paper's protocol)."))
    for partner in partners:
        blocks += [Heading(3, f"with {partner}"), _glance_table(documents, partner),
                   Figure(f"Final return with {partner}, normalised by the best method of each layout "
                          f"(mean ± SE over seeds)", plots.layout_bars(documents, partner,
                                                                     out / "figures" / f"layouts_{partner}.png"))]
    rows = []
    for partner in partners:
        for (a, b), (significant, tested) in across_layouts(documents, partner).items():
            rows.append([Cell(f"{a} > {b}"), Cell(partner), Cell(f"{len(significant)} of {len(tested)}",
                                                                 bool(significant)),
                         Cell(", ".join(significant) or "none")])
    blocks += [Paragraph(f"On how many layouts each hypothesis holds: one-sided Welch t-test over seeds, "
                         f"Holm-Bonferroni over that layout's hypotheses with that partner, p (Holm) < {ALPHA}."),
               Table(["hypothesis", "partner", "significant on", "layouts"], rows) if rows
               else Paragraph("No hypotheses among these methods.", note=True)]
    spread = []
    for results in documents:
        for name in results["methods"]:
            cells = []
            for partner in partners:
                values = final_values(results, name, partner) if partner in results["partners"] else np.array([])
                cells.append(Cell(f"{values.std(ddof=1):.1f}" if len(values) > 1 else "n/a"))
            spread.append([Cell(results["layout"]), Cell(name)] + cells)
    blocks += [Paragraph("Seed-to-seed spread: the standard deviation over seeds of each seed's final return, how "
                         "far one seed's number moves on this machine (another machine's floating-point stream "
                         "moves it as much); a difference of that size from one seed is not evidence."),
               Table(["layout", "method"] + [f"SD vs {p}" for p in partners], spread)]
    return blocks


def _glance_table(documents: list[dict], partner: str) -> Table:
    """Methods x layouts with `partner`: the grid's results in one table."""
    documents = [results for results in documents if partner in results["partners"]]
    judged = {results["layout"]: {row.method: row.scores[partner] for row in results_table(results)
                                  if judged_with(results, row.method, partner)}
              for results in documents}
    best = {layout: max((s.mean for s in scores.values() if not math.isnan(s.mean)), default=math.nan)
            for layout, scores in judged.items()}
    methods = list(dict.fromkeys(name for scores in judged.values() for name in scores))
    # a method missing from a layout skips that layout's score: means over different layouts are not comparable,
    # so beside each method's own mean comes the mean over the layouts where every method ran
    common = [layout for layout, scores in judged.items() if all(name in scores for name in methods)]
    summaries = [normalised_summary(documents, partner)]
    header = ["normalised, mean over layouts (n)"]
    if len(common) < len(judged):
        summaries.append(normalised_summary(documents, partner, common))
        header.append(f"normalised, mean over the {len(common)} layouts with every method")
    rows = []
    for name in methods:
        line = [Cell(name)]
        for layout, scores in judged.items():
            s = scores.get(name)
            line.append(Cell(mean_se_text(s.mean, s.se, ".1f"), s.mean == best[layout]) if s
                        else Cell("-"))
        for k, summary in enumerate(summaries):
            mean, se, count = summary.get(name, (math.nan, math.nan, 0))
            line.append(Cell(mean_se_text(mean, se, ".2f") + ("" if k else f" ({count})")))
        rows.append(line)
    return Table(["method"] + list(judged) + header, rows)


def _grid_vae_blocks(documents: list[dict]) -> list[Block]:
    rows = []
    for results in documents:
        coverage = results.get("coverage") or {}
        for name, v in (results.get("vaes") or {}).items():
            target = v["kl_target"]
            ratio = v["served"]["kl"] / target if math.isfinite(target) else math.nan
            claim = "; ".join(f"{ref}: {claim_text(holds)}"
                              for ref, holds in coverage.get(name, {}).get("verdict", {}).items())
            rows.append([Cell(results["layout"]), Cell(name), Cell(f"{target:g}"), Cell(f"{v['served']['kl']:.1f}"),
                         Cell(num(ratio, ".2f"), 0.7 <= ratio <= 1.0), Cell(claim or "not measured")])
    if not rows:
        return []
    return [Heading(2, "Generative models"),
            Paragraph("Served validation KL against the KL target (bold within 0.7-1.0 x), and whether the novelty "
                      "claim holds per reference set, and whether the VAE's likelihood of it is also above the "
                      "stricter baselines (each layout's report has the measures)."),
            Table(["layout", "VAE", "KL target", "served KL", "KL / target", "novelty claim"], rows)]


def _grid_timing_blocks(grid: dict) -> list[Block]:
    rows = []
    for results in grid["layouts"]:
        stages = results.get("stages") or {}
        hosts = results.get("stage_hosts") or {}
        cached = set(results.get("cached_stages") or ())
        for stage, seconds in stages.items():
            rows.append([Cell(results["layout"]), Cell(stage), Cell(f"{seconds:.1f}"),
                         Cell("yes" if stage in cached else ""), Cell(hosts.get(stage, "?"))])
        rows.append([Cell(results["layout"], True), Cell("total", True), Cell(f"{sum(stages.values()):.1f}", True),
                     Cell(""), Cell("")])
    kinds: dict[str, dict[str, float]] = {}
    for results in grid["layouts"]:
        for stage, seconds in (results.get("stages") or {}).items():
            per_layout = kinds.setdefault(_stage_kind(stage), {})
            per_layout[results["layout"]] = per_layout.get(results["layout"], 0.0) + seconds
    layouts = [results["layout"] for results in grid["layouts"]]
    by_kind = [[Cell(kind)] + [Cell(f"{per_layout[layout]:.0f}" if layout in per_layout else "-") for layout in layouts]
               + [Cell(f"{sum(per_layout.values()):.0f}", True)] for kind, per_layout in kinds.items()]
    totals = [sum(per_layout.get(layout, 0.0) for per_layout in kinds.values()) for layout in layouts]
    by_kind.append([Cell("total", True)] + [Cell(f"{t:.0f}", True) for t in totals + [sum(totals)]])
    return [Heading(2, "Timings"),
            Paragraph(f"Wall seconds of each stage when it ran (kept from an earlier run: its first time), and the "
                      f"host it ran on; the grid took {grid.get('wall_s', math.nan):.0f} s this time. First the "
                      f"sums per kind of stage."),
            Table(["stage kind"] + layouts + ["all layouts"], by_kind),
            Table(["layout", "stage", "wall seconds", "kept", "host"], rows)]


def _stage_kind(stage: str) -> str:
    """`cooperator-fcp-gamma` -> cooperator; a fine-tuned VAE (`vae-mep-dft`) is its own kind."""
    kind, _, rest = stage.partition("-")
    return "vae fine-tuning" if kind == "vae" and rest.endswith(("-dft", "-fft")) else kind


def results_markdown(results: dict) -> str:
    """The results table and the significance tables, as Markdown."""
    return render_markdown(_table_blocks(results), Path("."))


def _title(results: dict) -> str:
    return f"GAMMA Cooperator experiment: {results['layout']}"


def partner_description(partner: str) -> str:
    """What an evaluation partner's name (`pipeline` names them) stands for, in the report's words."""
    if partner == "bc_test":
        return "bc_test = the human proxy (BC of the 2019 human test trials)"
    if partner == "heldout":
        return "heldout = the held-out FCP seed"
    if partner.startswith("heldout_"):
        return f"{partner} = the held-out members of the {partner.removeprefix('heldout_')} population"
    return partner


def _title_blocks(results: dict) -> list[Block]:
    partners = "; ".join(map(partner_description, results["partners"]))
    return [Heading(1, _title(results)),
            Paragraph(f"Layout {results['layout']}, preset {results['preset']}, {results['seeds']} seeds; "
                      f"evaluation partners: {partners}.")]


def _table_blocks(results: dict, level: int = 2) -> list[Block]:
    blocks: list[Block] = [
        Heading(level, "Results"),
        Paragraph("Final return per method (each seed's last checkpoint, mean over many episodes in both seats): "
                  "mean ± standard error over seeds; normalised by the best method for that partner; "
                  "the best per column in bold. Methods trained against a model of the human data (PPO-BC, "
                  "PPO-BC+GAMMA) are marked 'exploitable' with the human proxy: as in the paper, they are not "
                  "judged on it (no bold, no hypothesis), only against the held-out agents."),
        _results_table(results),
        Heading(level, "Significance"),
        Paragraph(f"One-sided Welch t-tests of H1: mean(a) > mean(b) over seeds, Holm-Bonferroni correction over "
                  f"the hypotheses of each partner; significant when p (Holm) < {ALPHA}."),
    ]
    for partner in results["partners"]:
        blocks.append(Heading(level + 1, f"with {partner}"))
        table = _significance_table(results, partner)
        blocks.append(table if table.rows else Paragraph("No hypotheses among these methods.", note=True))
    return blocks


def _results_table(results: dict) -> Table:
    rows = results_table(results)
    headers = ["method", "family", "n seeds"]
    for partner in results["partners"]:
        headers += [f"vs {partner}", f"normalised ({partner})"]
    best = {partner: max((r.scores[partner].mean for r in rows
                          if not math.isnan(r.scores[partner].mean) and judged_with(results, r.method, partner)),
                         default=math.nan) for partner in results["partners"]}
    cells = []
    for row in rows:
        counts = {partner: s.n for partner, s in row.scores.items()}
        seeds = (str(next(iter(counts.values()), 0)) if len(set(counts.values())) <= 1
                 else ", ".join(f"{partner} {n}" for partner, n in counts.items()))
        line = [Cell(row.method), Cell(row.family), Cell(seeds)]
        for partner, s in row.scores.items():
            marked = not judged_with(results, row.method, partner)
            bold = s.mean == best[partner] and not marked
            line += [Cell(mean_se_text(s.mean, s.se, ".1f") + (" (exploitable)" if marked else ""), bold),
                     Cell(mean_se_text(s.normalised, s.normalised_se, ".2f"), bold)]
        cells.append(line)
    return Table(headers, cells)


def _significance_table(results: dict, partner: str) -> Table:
    rows = []
    for c in comparisons(results, partner):
        verdict = "n/a" if math.isnan(c.p) else "yes" if c.significant else "no"
        rows.append([Cell(f"{c.a} > {c.b}"), Cell(num(c.difference, "+.1f")), Cell(num(c.t, ".2f")),
                     Cell(num(c.p, ".3g")), Cell(num(c.p_holm, ".3g")), Cell(verdict, c.significant)])
    return Table(["hypothesis", "difference", "t", "p", "p (Holm)", "significant"], rows)


def _vae_blocks(results: dict, out: Path) -> list[Block]:
    """The served VAEs' KL against their targets, the KL curves, and the novelty measures."""
    vaes = results.get("vaes") or {}
    if not vaes:
        return []
    rows = []
    for name, v in vaes.items():
        served, target = v["served"], v["kl_target"]
        ratio = served["kl"] / target if math.isfinite(target) else math.nan
        rows.append([Cell(name), Cell(str(v["trajectories"])), Cell(str(v["epochs"])), Cell(f"{target:g}"),
                     Cell(str(served["epoch"])), Cell(f"{served['kl']:.1f}"), Cell(num(ratio, ".2f"),
                                                                                   0.7 <= ratio <= 1.0),
                     Cell(f"{v['max_val_kl']:.1f}"), Cell(f"{served['ll']:.3f}"), Cell(f"{v['wall_s']:.0f}")])
    blocks: list[Block] = [
        Heading(2, "Generative models"),
        Paragraph("The model each VAE serves: the epoch with the best validation log-likelihood among those whose "
                  "validation KL (nats per 100-step chunk) lies within 0.7-1.0 x the target (under the target when "
                  "none does); in bold when it does. Fine-tuned models (DFT) keep the base model's encoder, so no "
                  "target applies."),
        Table(["VAE", "trajectories", "epochs", "KL target", "served epoch", "served KL", "KL / target",
               "highest KL", "val log-lik / step", "train s"], rows),
        Figure("Validation KL and beta per epoch", plots.vae_kl_curves(vaes, out / "figures" / "vae_kl.png"))]
    coverage = results.get("coverage") or {}
    if coverage:
        blocks += [Heading(2, "Novelty: coverage of partners the VAE never saw"),
                   Paragraph(f"Reference sets H: held-out members with the training members, and the 2019 human "
                             f"test trials where they exist. G_vae: VAE partners (z ~ N(0, I) per episode) with the "
                             f"training members; G_pop: training members with each other. Chunks of 100 steps; "
                             f"descriptors: event rates (standardised), and the encoder's posterior mean; k = "
                             f"{next(iter(coverage.values()))['k']} nearest neighbours; likelihood of H per step "
                             f"(VAE: importance-weighted, K = {next(iter(coverage.values()))['iw_samples']}; "
                             f"population: the mixture of its training members). The claim holds where G_vae has "
                             f"higher recall and likelihood than G_pop, precision >= 0.8 x G_pop's and a return "
                             f"within 10%. Below G_pop, two stricter likelihood baselines, outside the claim: the "
                             f"mixture without the init members (untrained, nearly uniform policies that pull the "
                             f"full mixture toward -ln 6 per step), and the single training member that explains H "
                             f"best (named; picked on H itself, so a generous baseline); 'VAE higher' says whether "
                             f"G_vae's likelihood of H beats it.")]
        for source, c in coverage.items():
            rows = [[Cell(text, holds and k == len(cells) - 1) for k, text in enumerate(cells)]
                    for cells, holds in table_rows(c)]
            blocks += [Heading(3, f"VAE {source}"), Table(list(TABLE_HEADERS), rows)]
    return blocks


def _figure_blocks(results: dict, out: Path) -> list[Block]:
    figures = out / "figures"
    has_curves = any(p in (m.get("curve") or {}) for m in results["methods"].values() for p in results["partners"])
    blocks: list[Block] = [Heading(2, "Learning curves")]
    if has_curves:
        blocks.append(Figure("Mean return over seeds (± SE band) against environment steps",
                             plots.learning_curves(results, figures / "learning_curves.png")))
    else:
        blocks.append(Paragraph("No learning curves in the results.", note=True))
    blocks += [Heading(2, "Final returns"),
               Figure("Final return per method, mean ± SE over seeds, with each partner",
                      plots.result_bars(results, figures / "bars.png")),
               Figure("Normalised by the best method", plots.normalised_bars(results, figures / "normalised.png"))]
    given = results.get("figures") or {}
    for key, title in (("latent", "Latent space of the generative model"),
                       ("gif", "Best Cooperator with the human proxy")):
        blocks += [Heading(2, title), _given_figure(title, given.get(key), out)]
    return blocks


def _given_figure(title: str, name: str | None, out: Path) -> Block:
    """A figure the pipeline made (a path, taken as given or relative to `out`), or a note why it is missing."""
    if not name:
        return Paragraph(f"{title}: not produced by this run.", note=True)
    path = next((p for p in (Path(name), out / name) if p.is_file()), None)
    if path is None:
        return Paragraph(f"{title}: file not found ({name}).", note=True)
    return Figure(title, path)


def _timing_blocks(results: dict) -> list[Block]:
    blocks: list[Block] = [Heading(2, "Timings")]
    stages = results.get("stages") or {}
    if stages:
        total = sum(stages.values())
        rows = [[Cell(stage), Cell(f"{seconds:.1f}"), Cell(f"{100 * seconds / total:.0f}%" if total else "n/a")]
                for stage, seconds in stages.items()]
        rows.append([Cell("total", True), Cell(f"{total:.1f}", True), Cell("")])
        blocks.append(Table(["stage", "wall seconds", "share"], rows))
    else:
        blocks.append(Paragraph("No stage timings in the results.", note=True))
    trained = [(name, m["train_s"]) for name, m in results["methods"].items() if m.get("train_s") is not None]
    if trained:
        blocks.append(Table(["method", "Cooperator training (s)"],
                            [[Cell(name), Cell(f"{seconds:.1f}")] for name, seconds in trained]))
    return blocks
