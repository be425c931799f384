"""Participants: enrolment (the counterbalanced round order is fixed then), the page each one is on, and the
forms they submit (consent, surveys, the attention check, final questions). Refusals are errors.StudyError."""

from __future__ import annotations

import re
import secrets
from typing import Optional

from sqlalchemy import or_, select
from sqlalchemy.exc import IntegrityError

from gamma_coop.study import protocol
from gamma_coop.study.agents import is_human
from gamma_coop.study.config import StudyConfig
from gamma_coop.study.errors import (BadExternalId, EnrollmentClosed, InvalidAnswers, NotAForm, StaleSubmission,
                                     UnknownSession, WrongCsrf)
from gamma_coop.study.storage import COMPLETE, Answer, Database, GameRecord, Participant, _now

_EXTERNAL_ID = re.compile(r"[A-Za-z0-9_.-]{1,128}")  # matched whole (fullmatch: no trailing newline)


def participant_steps(config: StudyConfig, participant: Participant) -> list[protocol.Step]:
    """The pages of one participant, in their round order."""
    order = [protocol.Condition(agent, layout) for agent, layout in participant.order]
    return protocol.steps_for(config, order)


class Participants:
    """Enrolment, pages and form submission, on the study's database."""

    def __init__(self, config: StudyConfig, db: Database):
        self.config, self.db = config, db

    def steps(self, participant: Participant) -> list[protocol.Step]:
        return participant_steps(self.config, participant)

    def enroll(self, external_id: Optional[str] = None) -> Participant:
        with self.db.session.begin() as s:
            p = Participant(token=secrets.token_urlsafe(32), csrf=secrets.token_urlsafe(32), external_id=external_id,
                            order=[], completion_code=self.config.study.completion_code
                            or secrets.token_hex(4).upper())
            s.add(p)
            s.flush()  # the id gives the enrolment number, hence the counterbalanced order
            p.order = [[c.agent, c.layout] for c in protocol.conditions_for(self.config, p.id - 1)]
        return p

    def check_join(self, external_id: Optional[str]) -> None:
        """Whether `join` would take this external id (the enrolment form refuses it before showing itself)."""
        if not self.config.study.open_enrollment:
            raise EnrollmentClosed()
        if external_id is not None and not _EXTERNAL_ID.fullmatch(external_id):
            raise BadExternalId()

    def join(self, external_id: Optional[str]) -> Participant:
        """Self-enrolment (`POST /join`), if the study is open to it."""
        self.check_join(external_id)
        return self.invite(external_id)

    def invite(self, external_id: Optional[str]) -> Participant:
        """Enrolment with an external id checked first (letters, digits, '_', '-', '.'). One participant per
        external id: a second join with it (a re-clicked link, two at once) returns the first one's session.
        Ids are compared and stored in lower case: panels' ids are case-insensitive, so "ABC" and "abc" are one
        person."""
        if external_id is None:
            return self.enroll(None)
        if not _EXTERNAL_ID.fullmatch(external_id):
            raise BadExternalId()
        external_id = external_id.lower()
        existing = self._with_external_id(external_id)
        if existing is not None:
            return existing
        try:
            return self.enroll(external_id)
        except IntegrityError:  # a concurrent join with this id enrolled first (the column is unique)
            existing = self._with_external_id(external_id)
            if existing is None:
                raise
            return existing

    def _with_external_id(self, external_id: str) -> Optional[Participant]:
        with self.db.session() as s:
            return s.scalar(select(Participant).where(Participant.external_id == external_id))

    def get(self, token: str) -> Optional[Participant]:
        if not token or len(token) > 64:
            return None
        with self.db.session() as s:
            return s.scalar(select(Participant).where(Participant.token == token))

    def require(self, token: str) -> Participant:
        p = self.get(token)
        if p is None:
            raise UnknownSession()
        return p

    def page(self, participant: Participant) -> dict:
        steps = self.steps(participant)
        step = steps[participant.step]
        c = self.config
        rounds = len(participant.order)
        page = {"study": c.study.title, "index": participant.step, "steps": len(steps), "kind": step.kind,
                "round": step.round, "rounds": rounds, "csrf": participant.csrf,
                "questions": [{"key": q.key, "text": q.text, "kind": q.kind, "options": list(q.options),
                               "required": q.required} for q in step.questions]}
        if step.kind in ("consent", "instructions"):
            text = getattr(c, step.kind)
            page.update(title=text.title, text=text.text)
        elif step.is_game:
            human = is_human(c.agent(step.condition.agent).source)
            page.update(title="Practice round" if step.kind == "practice" else f"Round {step.round + 1} of {rounds}",
                        partner="human" if human else "agent")
        elif step.kind == "survey":
            page.update(title=f"Round {step.round + 1} of {rounds}: your partner",
                        text="Please rate the partner you just played with.")
        elif step.kind == "attention":
            page.update(title="A quick check", text="")
        elif step.kind == "final":
            page.update(title="Last questions", text="Anything you tell us helps; these are optional.")
        else:
            page.update(title="Thank you!", completion_code=participant.completion_code,
                        text="You have finished the study. Your completion code is below: copy it and enter it on "
                             "the page that sent you here (for example, your panel's study page) to be credited. "
                             "You can then close this tab.")
        return page

    def submit(self, token: str, csrf: Optional[str], index: int, answers: dict) -> dict:
        """Store the answers of page `index` (which must be the current one, a form) and move on: the next page.
        Of concurrent submits of one page, one is stored; the others are stale (SQLite's FOR UPDATE does not lock,
        so they can pass the step check together: the answers' unique key refuses the second to commit)."""
        try:
            return self._submit(token, csrf, index, answers)
        except IntegrityError:
            raise StaleSubmission() from None

    def _submit(self, token: str, csrf: Optional[str], index: int, answers: dict) -> dict:
        with self.db.session.begin() as s:
            p = s.scalar(select(Participant).where(Participant.token == token).with_for_update())
            if p is None:
                raise UnknownSession()
            if not csrf or not secrets.compare_digest(csrf.encode(), p.csrf.encode()):  # bytes: any text
                raise WrongCsrf()
            if index != p.step:
                raise StaleSubmission()
            steps = self.steps(p)
            step = steps[p.step]
            if step.is_game or step.kind == "done":
                raise NotAForm(f"the current page is a {step.kind}, not a form")
            try:
                values = protocol.validate_answers(step, answers)
            except protocol.AnswerError as err:
                raise InvalidAnswers(str(err)) from None
            game_id = None
            if step.kind == "survey":  # the game it rates: the participant's last completed one
                game_id = s.scalar(select(GameRecord.id).where(
                    or_(GameRecord.participant0_id == p.id, GameRecord.participant1_id == p.id),
                    GameRecord.status == COMPLETE).order_by(GameRecord.started_at.desc()).limit(1))
            condition = step.condition
            for key, value in values.items():
                s.add(Answer(participant_id=p.id, step=p.step, kind=step.kind, round=step.round, game_id=game_id,
                             agent=condition.agent if condition else None,
                             layout=condition.layout if condition else None, key=key, value=value))
            if step.kind == "attention":
                p.attention_passed = values["attention"] == self.config.attention.answer
            p.step += 1
            if steps[p.step].kind == "done":
                p.finished_at = _now()
        return self.page(p)
