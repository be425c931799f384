"""What a participant goes through: consent, instructions, a practice game, the rounds (each a game and the
paper's four Likert questions), an attention check, final free-text questions and a completion code.

Round orders are counterbalanced with a balanced (Williams) Latin square over the conditions: over every
block of participants each condition appears once in each position, and each condition follows every other
equally often. The study seed shuffles which condition gets which symbol; participant k gets row k of the square.
"""

from __future__ import annotations

import dataclasses
import random
from typing import Optional

from gamma_coop.overcooked.layouts import check_layout
from gamma_coop.study.config import StudyConfig

AGREE_SCALE = ("Strongly disagree", "Disagree", "Neutral", "Agree", "Strongly agree")
QUALITY_SCALE = ("Very poor", "Poor", "Neutral", "Good", "Very good")
# The paper's four questions (appendix "Human Evaluation", Figures 6-9), each on a 5-point scale.
LIKERT_QUESTIONS = (
    ("coordination", "Overall, I felt that the agent's ability to coordinate with me was:", QUALITY_SCALE),
    ("adapted", "The agent adapted to me when making decisions:", AGREE_SCALE),
    ("humanlike", "The agent's actions were human-like:", AGREE_SCALE),
    ("frustrating", "The agent's behavior was frustrating:", AGREE_SCALE),
)
MAX_TEXT_ANSWER = 2000


class AnswerError(ValueError):
    """Answers that do not fit the page's questions; the message names the question."""


@dataclasses.dataclass(frozen=True)
class Condition:
    agent: str
    layout: str


@dataclasses.dataclass(frozen=True)
class Question:
    key: str
    text: str
    kind: str                       # "likert" | "text" | "consent"
    options: tuple[str, ...] = ()
    required: bool = True


@dataclasses.dataclass(frozen=True)
class Step:
    kind: str                        # consent | instructions | practice | game | survey | attention | final | done
    round: Optional[int] = None      # index of the round (game and survey steps)
    condition: Optional[Condition] = None
    questions: tuple[Question, ...] = ()

    @property
    def is_game(self) -> bool:
        return self.kind in ("practice", "game")


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams' design: n rows for even n, 2n for odd n (the mirrored rows restore carry-over balance)."""
    first = [0] + [(k + 1) // 2 if k % 2 else n - k // 2 for k in range(1, n)]
    rows = [[(c + r) % n for c in first] for r in range(n)]
    return rows if n % 2 == 0 else rows + [row[::-1] for row in rows]


def conditions_for(config: StudyConfig, participant_number: int) -> list[Condition]:
    """The ordered rounds of the `participant_number`-th participant (0-based, in enrolment order)."""
    layouts = config.rounds.layouts
    if config.rounds.layouts_per_participant == "one":
        layouts = [layouts[participant_number % len(layouts)]]
        participant_number //= len(config.rounds.layouts)
    conditions = [Condition(a, check_layout(layout)) for layout in layouts for a in config.round_agents]
    symbols = list(range(len(conditions)))
    random.Random(config.study.seed).shuffle(symbols)
    square = balanced_latin_square(len(conditions))
    return [conditions[symbols[s]] for s in square[participant_number % len(square)]]


def steps_for(config: StudyConfig, order: list[Condition]) -> list[Step]:
    steps: list[Step] = []
    if config.consent:
        steps.append(Step("consent", questions=(Question("agree", "I have read the above and agree to take part.",
                                                         "consent"),)))
    if config.instructions:
        steps.append(Step("instructions"))
    if config.practice:
        steps.append(Step("practice", condition=Condition(config.practice.agent, check_layout(config.practice.layout))))
    survey = tuple(Question(key, text, "likert", options) for key, text, options in LIKERT_QUESTIONS)
    for i, condition in enumerate(order):
        steps.append(Step("game", i, condition))
        if config.rounds.survey:
            steps.append(Step("survey", i, condition, survey))
        if config.attention and config.attention.after_round == i + 1:
            steps.append(Step("attention", questions=(Question("attention", config.attention.question, "likert",
                                                               AGREE_SCALE),)))
    if config.final:
        steps.append(Step("final", questions=tuple(Question(f"final{j}", q, "text", required=False)
                                                   for j, q in enumerate(config.final.questions))))
    steps.append(Step("done"))
    return steps


def validate_answers(step: Step, answers: object) -> dict[str, object]:
    """The answers of one page, checked against its questions: every required one present, Likert answers an
    integer 1..5, texts bounded, nothing else. Returns {key: value}."""
    if not isinstance(answers, dict):
        raise AnswerError("answers must be an object")
    keys = {q.key for q in step.questions}
    unknown = set(answers) - keys
    if unknown:
        raise AnswerError(f"unknown questions: {', '.join(sorted(map(str, unknown)))}")
    out: dict[str, object] = {}
    for q in step.questions:
        value = answers.get(q.key)
        if value is None or value == "":
            if q.required:
                raise AnswerError(f"please answer: {q.text}")
            continue
        if q.kind == "likert":
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= len(q.options):
                raise AnswerError(f"{q.key}: choose one of 1..{len(q.options)}")
        elif q.kind == "consent":
            if value is not True:
                raise AnswerError("you need to agree to take part")
        elif not isinstance(value, str) or len(value) > MAX_TEXT_ANSWER:
            raise AnswerError(f"{q.key}: a text of at most {MAX_TEXT_ANSWER} characters")
        out[q.key] = value
    return out
