"""The study's results, as the paper reports them: per agent and layout the team score mean +- SE (Table 1),
Welch t-tests between agents with the Holm-Bonferroni correction (Table 2), the distribution of the answers to
the four Likert questions (Figures 6-9) and the score by round position (humans adapt over the rounds).
Participants who failed the attention check are left out, as in the paper, unless asked otherwise."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
from sqlalchemy import select

from gamma_coop.partners.rollout import mean_se
from gamma_coop.evaluation.stats import holm
from gamma_coop.study.export import select_games
from gamma_coop.study.protocol import LIKERT_QUESTIONS
from gamma_coop.study.storage import Answer, Database, Participant


@dataclasses.dataclass
class ScoreRow:
    layout: str
    agent: str
    n: int
    mean: float
    se: float


@dataclasses.dataclass
class Comparison:
    layout: str
    a: str
    b: str
    difference: float        # mean(a) - mean(b)
    t: float
    p: float                 # two-sided Welch
    p_holm: float


@dataclasses.dataclass
class Report:
    scores: list[ScoreRow]
    comparisons: list[Comparison]
    likert: dict[tuple[str, str], dict[str, np.ndarray]]   # (layout, question) -> agent -> counts of 1..5
    by_position: dict[str, list[tuple[int, float, float, int]]]  # layout -> (round, mean, se, n)
    participants: int
    excluded: int
    answers: list[dict] = dataclasses.field(default_factory=list)  # every answer of the participants reported


def build_report(db: Database, attentive_only: bool = True) -> Report:
    from scipy import stats
    games = select_games(db, attentive_only=attentive_only)
    scores: dict[tuple[str, str], list[float]] = {}
    positions: dict[str, dict[int, list[float]]] = {}
    for g in games:
        scores.setdefault((g.layout, g.agent or "human"), []).append(g.score)
        positions.setdefault(g.layout, {}).setdefault(g.round, []).append(g.score)
    rows = [ScoreRow(layout, agent, len(x), *mean_se(x)) for (layout, agent), x in sorted(scores.items())]

    tests = []
    for layout in sorted({r.layout for r in rows}):
        agents = [r.agent for r in rows if r.layout == layout]
        for a, b in itertools.combinations(agents, 2):
            x, y = np.asarray(scores[layout, a]), np.asarray(scores[layout, b])
            if len(x) < 2 or len(y) < 2:
                continue
            result = stats.ttest_ind(x, y, equal_var=False)
            t, p = float(result.statistic), float(result.pvalue)
            if np.isnan(p):  # both samples constant
                t, p = 0.0, 1.0 if x.mean() == y.mean() else 0.0
            tests.append(Comparison(layout, a, b, float(x.mean() - y.mean()), t, p, 0.0))
    for c, adjusted in zip(tests, holm([c.p for c in tests]) if tests else []):
        c.p_holm = float(adjusted)

    with db.session() as s:
        failed = set(s.scalars(select(Participant.id).where(Participant.attention_passed.is_(False))))
        total = len(set(s.scalars(select(Participant.id))))
        answers = s.execute(select(Answer.participant_id, Answer.layout, Answer.agent, Answer.key, Answer.value)
                            .where(Answer.kind == "survey")).all()
        every = s.execute(select(Answer, Participant.external_id, Participant.attention_passed)
                          .join(Participant, Participant.id == Answer.participant_id)
                          .order_by(Answer.participant_id, Answer.step, Answer.key)).all()
    rows_out = [{"participant": a.participant_id, "pid": pid, "attention_passed": passed, "page": a.step,
                 "kind": a.kind, "round": a.round, "agent": a.agent, "layout": a.layout, "game": a.game_id,
                 "question": a.key, "answer": a.value}
                for a, pid, passed in every if not (attentive_only and a.participant_id in failed)]
    likert: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for participant, layout, agent, key, value in answers:
        if attentive_only and participant in failed:
            continue
        counts = likert.setdefault((layout, key), {}).setdefault(agent, np.zeros(5, np.int64))
        counts[int(value) - 1] += 1
    by_position = {layout: [(r, *mean_se(x), len(x)) for r, x in sorted(rounds.items())]
                   for layout, rounds in positions.items()}
    return Report(rows, tests, likert, by_position, total, len(failed) if attentive_only else 0, rows_out)


def likert_figure(counts: dict[str, np.ndarray], question: str, options, path: Path) -> Path:
    """Stacked horizontal bars: the share of each answer per agent, as the paper's Figures 6-9."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    agents = sorted(counts)
    shares = np.array([counts[a] / max(1, counts[a].sum()) for a in agents])
    colors = ["#b2182b", "#ef8a62", "#d9d9d9", "#67a9cf", "#2166ac"]
    fig, ax = plt.subplots(figsize=(8, 0.55 * len(agents) + 1.6))
    left = np.zeros(len(agents))
    for k in range(5):
        ax.barh(agents, shares[:, k], left=left, color=colors[k], label=options[k])
        left += shares[:, k]
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of answers")
    ax.set_title(question, fontsize=10)
    ax.legend(ncol=5, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.35 if len(agents) < 3 else -0.2))
    for i, a in enumerate(agents):
        ax.text(1.01, i, f"n={counts[a].sum()}", va="center", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def position_figure(by_position: dict, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for layout, rows in sorted(by_position.items()):
        r, mean, se, _ = (np.array(v) for v in zip(*rows))
        ax.errorbar(r + 1, mean, yerr=se, marker="o", capsize=3, label=layout)
    ax.set_xlabel("round")
    ax.set_ylabel("team score (mean ± SE)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_report(report: Report, out: Path, title: str) -> Path:
    """report.md and its PNGs in `out`."""
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# {title}: results", "",
             f"{report.participants} participants; {report.excluded} left out (failed the attention check).", "",
             "## Team score per agent (complete rounds; mean ± standard error)", "",
             "| layout | agent | rounds | score |", "|---|---|---|---|"]
    lines += [f"| {r.layout} | {r.agent} | {r.n} | {r.mean:.2f} ± {r.se:.2f} |" for r in report.scores]
    lines += ["", "## Differences between agents (Welch's t-test, two-sided; Holm-Bonferroni over all rows)", "",
              "| layout | comparison | difference | t | p | p (Holm) |", "|---|---|---|---|---|---|"]
    lines += [f"| {c.layout} | {c.a} vs {c.b} | {c.difference:+.2f} | {c.t:.2f} | {c.p:.3g} | {c.p_holm:.3g}"
              f"{' *' if c.p_holm < 0.05 else ''} |" for c in report.comparisons]
    if not report.comparisons:
        lines.append("| (too few rounds per agent to test) | | | | | |")
    lines += ["", "## Ratings", ""]
    for (layout, key), counts in sorted(report.likert.items()):
        text, options = next((t, o) for k, t, o in LIKERT_QUESTIONS if k == key)
        png = likert_figure(counts, f"{layout}: {text}", options, out / f"likert_{layout}_{key}.png")
        lines += [f"### {layout}: {text}", "", f"![{key}]({png.name})", "",
                  "| agent | " + " | ".join(options) + " |", "|---" * 6 + "|"]
        lines += [f"| {agent} | " + " | ".join(str(int(v)) for v in c) + " |" for agent, c in sorted(counts.items())]
        lines.append("")
    if report.by_position:
        png = position_figure(report.by_position, out / "score_by_round.png")
        lines += ["## Score by round position", "", f"![score by round]({png.name})", ""]
    _write_answers(report.answers, out)
    lines += ["## Every answer", "", f"{len(report.answers)} answers (Likert ratings, free text, consent, the attention "
              "check) of the participants reported: answers.csv and answers.json beside this file.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


ANSWER_COLUMNS = ("participant", "pid", "attention_passed", "page", "kind", "round", "agent", "layout", "game",
                  "question", "answer")


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")  # what a spreadsheet reads as the start of a formula


def spreadsheet_safe(value):
    """A CSV cell a spreadsheet shows as text: a string a participant typed that starts like a formula
    (=HYPERLINK(...), +cmd, @SUM) gets a leading apostrophe (OWASP's CSV-injection rule); anything else as is."""
    return "'" + value if isinstance(value, str) and value.startswith(FORMULA_STARTS) else value


def _write_answers(answers: list[dict], out: Path) -> None:
    """answers.csv (one row per answer, quoted by the csv module, formula-like text neutralised) and answers.json
    (every answer exactly as written)."""
    import csv
    import json
    with open(out / "answers.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, ANSWER_COLUMNS)
        writer.writeheader()
        writer.writerows({k: spreadsheet_safe(v) for k, v in a.items()} for a in answers)
    (out / "answers.json").write_text(json.dumps(answers, indent=1, ensure_ascii=False), encoding="utf-8")
