"""Study storage: SQLAlchemy tables (SQLite by default, any SQLAlchemy URL) and the writer thread.

Every game's rows go through one `Recorder` thread, in the order they happened, committed in one transaction
per flush (every 0.1 s by default): a game row (with its start state, so it replays exactly) before its steps,
its steps before the row that marks it complete. A game is therefore complete in the database only together
with all of its steps, and a game cut off (server killed, everyone gone) keeps every step committed so far and
is marked incomplete: by `mark_interrupted_games` at the next start, or when it is abandoned.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import queue
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Optional

import jax.numpy as jnp
import numpy as np
from sqlalchemy import (JSON, Float, ForeignKey, Integer, String, UniqueConstraint, create_engine, event, func, select,
                        update)
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, sessionmaker

from gamma_coop.overcooked.state import State

log = logging.getLogger("gamma_coop.study")

RUNNING, COMPLETE, INCOMPLETE, SKIPPED = "running", "complete", "incomplete", "skipped"


def _now() -> datetime:
    return datetime.now(timezone.utc)


class Base(DeclarativeBase):
    pass


class Participant(Base):
    __tablename__ = "participants"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    token: Mapped[str] = mapped_column(String(64), unique=True, index=True)
    csrf: Mapped[str] = mapped_column(String(64))
    external_id: Mapped[Optional[str]] = mapped_column(String(128), unique=True)  # a panel's id: one participant each
    order: Mapped[list] = mapped_column(JSON)                # [[agent, layout], ...] of the rounds
    step: Mapped[int] = mapped_column(Integer, default=0)     # index into protocol.steps_for(...)
    completion_code: Mapped[str] = mapped_column(String(64))
    attention_passed: Mapped[Optional[bool]]
    created_at: Mapped[datetime] = mapped_column(default=_now)
    finished_at: Mapped[Optional[datetime]]


class GameRecord(Base):
    """One game as stored (the live game is game.Game); its table keeps the name `games`."""
    __tablename__ = "games"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    participant0_id: Mapped[Optional[int]] = mapped_column(ForeignKey("participants.id"), index=True)
    participant1_id: Mapped[Optional[int]] = mapped_column(ForeignKey("participants.id"), index=True)
    kind: Mapped[str] = mapped_column(String(16))            # "practice" | "game"
    round: Mapped[Optional[int]]
    step: Mapped[int]                                         # the protocol step it was played for
    layout: Mapped[str] = mapped_column(String(64))
    dynamics: Mapped[str] = mapped_column(String(8))
    horizon: Mapped[int]
    tick_ms: Mapped[int]
    agent: Mapped[Optional[str]] = mapped_column(String(64))  # None in human-human games
    agent_source: Mapped[Optional[str]] = mapped_column(String(512))
    agent_identity: Mapped[Optional[str]] = mapped_column(String(64))
    agent_seat: Mapped[Optional[int]]
    start_state: Mapped[dict] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default=RUNNING, index=True)
    score: Mapped[float] = mapped_column(Float, default=0.0)
    agent_late_steps: Mapped[int] = mapped_column(Integer, default=0)
    rejected_messages: Mapped[int] = mapped_column(Integer, default=0)
    started_at: Mapped[datetime] = mapped_column(default=_now)
    ended_at: Mapped[Optional[datetime]]


class StepRow(Base):
    __tablename__ = "steps"
    game_id: Mapped[str] = mapped_column(ForeignKey("games.id"), primary_key=True)
    t: Mapped[int] = mapped_column(Integer, primary_key=True)
    action0: Mapped[int]
    action1: Mapped[int]
    reward: Mapped[float]
    at_ms: Mapped[float]                                      # tick time, ms after the game's first tick
    # human seats with no browser connected at this step (bit s: seat s), whose STAY was not the person's choice
    absent: Mapped[int] = mapped_column(Integer, default=0, server_default="0")


class Answer(Base):
    __tablename__ = "answers"
    __table_args__ = (UniqueConstraint("participant_id", "step", "key"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), index=True)
    step: Mapped[int]
    kind: Mapped[str] = mapped_column(String(16))            # the page: consent, survey, attention, final
    round: Mapped[Optional[int]]
    game_id: Mapped[Optional[str]] = mapped_column(ForeignKey("games.id"))  # the game a survey rates
    agent: Mapped[Optional[str]] = mapped_column(String(64))
    layout: Mapped[Optional[str]] = mapped_column(String(64))
    key: Mapped[str] = mapped_column(String(64))
    value: Mapped[Any] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=_now)


def state_to_json(state: State) -> dict:
    return {f.name: [str(np.asarray(getattr(state, f.name)).dtype), np.asarray(getattr(state, f.name)).tolist()]
            for f in dataclasses.fields(State)}


def state_from_json(data: dict) -> State:
    return State(**{name: jnp.asarray(np.asarray(values, dtype)) for name, (dtype, values) in data.items()})


class DatabaseUnusable(ValueError):
    """A database URL that names no database this process can open and write: the message says which and why."""


class Database:
    def __init__(self, url: str):
        """Open (or create) the study database; anything that keeps it from being used is one DatabaseUnusable."""
        from sqlalchemy.exc import ArgumentError, NoSuchModuleError, SQLAlchemyError
        self.url = url
        try:
            self._open(url)
        except ArgumentError:
            raise DatabaseUnusable(f"{url!r} is not a database URL (for example sqlite:///study.db)") from None
        except (NoSuchModuleError, ImportError) as err:  # an unknown dialect, or its driver package missing
            raise DatabaseUnusable(f"{url}: no database driver for it is installed ({err})") from None
        except (SQLAlchemyError, OSError) as err:
            cause = getattr(err, "orig", None) or err  # the driver's own words, without SQLAlchemy's wrapping
            raise DatabaseUnusable(f"{url}: cannot be used as the study database ({cause})") from None

    def _open(self, url: str) -> None:
        sqlite = url.startswith("sqlite")
        if url.startswith("sqlite:///") and url != "sqlite:///:memory:":
            Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
        self.engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False} if sqlite else {})
        if sqlite:
            @event.listens_for(self.engine, "connect")
            def _pragmas(connection, _):
                cursor = connection.cursor()
                # WAL: readers never block the writer; FULL: a commit is on disk before it returns.
                for pragma in ("journal_mode=WAL", "synchronous=FULL", "foreign_keys=ON"):
                    cursor.execute(f"PRAGMA {pragma}")
                cursor.close()
        Base.metadata.create_all(self.engine)
        self._add_missing_columns()
        self.session = sessionmaker(self.engine, expire_on_commit=False)

    def _add_missing_columns(self) -> None:
        """A database made by an earlier version lacks the columns added since (create_all makes tables only)."""
        from sqlalchemy import inspect, text
        present = {c["name"] for c in inspect(self.engine).get_columns("steps")}
        if "absent" not in present:
            with self.engine.begin() as connection:
                connection.execute(text("ALTER TABLE steps ADD COLUMN absent INTEGER NOT NULL DEFAULT 0"))

    def mark_interrupted_games(self) -> int:
        """Games left running by a previous server (killed, crashed) are incomplete, scored with the rewards of
        the steps they recorded. Returns how many."""
        recorded = (select(func.coalesce(func.sum(StepRow.reward), 0.0)).where(StepRow.game_id == GameRecord.id)
                    .scalar_subquery())
        with self.session.begin() as s:
            return s.execute(update(GameRecord).where(GameRecord.status == RUNNING)
                             .values(status=INCOMPLETE, ended_at=_now(), score=recorded)).rowcount

    def summary(self) -> dict:
        """The admin page's counts: participants (and how many finished), games by status, and per agent and
        layout the complete games' count and mean score."""
        with self.session() as s:
            participants = s.scalar(select(func.count()).select_from(Participant))
            finished = s.scalar(select(func.count()).select_from(Participant)
                                .where(Participant.finished_at.is_not(None)))
            by_status = dict(s.execute(select(GameRecord.status, func.count()).group_by(GameRecord.status)).all())
            by_agent = [list(r) for r in s.execute(
                select(GameRecord.agent, GameRecord.layout, func.count(), func.avg(GameRecord.score))
                .where(GameRecord.status == COMPLETE, GameRecord.kind == "game")
                .group_by(GameRecord.agent, GameRecord.layout))]
        return {"participants": participants, "finished": finished, "games": by_status, "by_agent": by_agent}

    def close(self) -> None:
        self.engine.dispose()


@dataclasses.dataclass
class _Finish:
    game_id: str
    status: str
    score: float
    agent_late_steps: int
    rejected_messages: int
    advance: list[tuple[int, int, int, bool]]  # (participant id, from step, to step, to the last page)
    done: concurrent.futures.Future


class Recorder:
    """The one writer of game rows. `add_game`, `add_step` and `finish_game` return at once; the thread commits
    what has queued up every `flush_s`; `finish_game`'s future resolves once that commit is done. A commit the
    database refuses is retried until it is taken (`failing` meanwhile)."""

    def __init__(self, db: Database, flush_s: float = 0.1, max_backoff_s: float = 2.0, give_up_s: float = 30.0):
        self.db, self.flush_s, self.max_backoff_s, self.give_up_s = db, flush_s, max_backoff_s, give_up_s
        self._queue: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._failing = threading.Event()
        self.steps_written = 0
        self.write_errors = 0        # failed attempts (each retried)
        self.batches_lost = 0        # batches given up on at close, the database still refusing them
        self._thread = threading.Thread(target=self._run, name="study-recorder", daemon=True)
        self._thread.start()

    def add_game(self, game: GameRecord) -> None:
        self._queue.put(game)

    def add_step(self, game_id: str, t: int, actions: tuple[int, int], reward: float, at_ms: float,
                 absent: int = 0) -> None:
        self._queue.put(StepRow(game_id=game_id, t=t, action0=actions[0], action1=actions[1], reward=reward,
                                at_ms=at_ms, absent=absent))

    def finish_game(self, game_id: str, status: str, score: float, agent_late_steps: int = 0,
                    rejected_messages: int = 0,
                    advance: list[tuple[int, int, int, bool]] = ()) -> concurrent.futures.Future:
        done = concurrent.futures.Future()
        self._queue.put(_Finish(game_id, status, score, agent_late_steps, rejected_messages, list(advance), done))
        return done

    def close(self) -> None:
        """Write everything queued, then stop."""
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not (self._stop.is_set() and self._queue.empty()):
            try:
                first = self._queue.get(timeout=0.05)
            except queue.Empty:
                continue
            if not self._stop.is_set():
                time.sleep(self.flush_s)  # let the other games' rows of this tick join the batch
            batch = [first]
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            self._write(batch)

    @property
    def failing(self) -> bool:
        """True while a batch is waiting for the database to take it again (the games pause meanwhile)."""
        return self._failing.is_set()

    def _write(self, batch: list) -> None:
        """Commit `batch`, retrying with backoff for as long as the database refuses it (a full disk, a file made
        read-only, a lock held too long): nothing played is dropped, and every later batch waits behind this one,
        so rows stay in order. Only at `close` does it give up, after `give_up_s`."""
        written, attempt, stop_by = False, 0, None
        while not written:
            try:
                with self.db.session.begin() as s:
                    for item in batch:
                        if isinstance(item, _Finish):
                            s.flush()
                            s.execute(update(GameRecord).where(GameRecord.id == item.game_id).values(
                                status=item.status, score=item.score, agent_late_steps=item.agent_late_steps,
                                rejected_messages=item.rejected_messages, ended_at=_now()))
                            for participant_id, step, to_step, finishes in item.advance:  # from where it stood
                                s.execute(update(Participant).where(Participant.id == participant_id,
                                                                    Participant.step == step).values(
                                    step=to_step, **({"finished_at": _now()} if finishes else {})))
                        else:
                            s.add(item)
                written = True
            except OperationalError as err:
                attempt += 1
                self._failing.set()
                self.write_errors += 1
                log.warning("study database write failed (attempt %d, %d rows waiting): %s", attempt, len(batch),
                            getattr(err, "orig", None) or err)
                if self._stop.is_set():
                    stop_by = stop_by or time.monotonic() + self.give_up_s
                    if time.monotonic() > stop_by:
                        break
                time.sleep(min(self.max_backoff_s, 0.1 * 2 ** min(attempt, 10)))
            except Exception:  # a bug: tell whoever waits, and keep the thread alive for the other games
                log.exception("study database write failed")
                break
        self._failing.clear()  # written, or given up on: either way nothing waits for the database now
        if written:
            if attempt:
                log.warning("study database writable again: %d rows written after %d failed attempts",
                            len(batch), attempt)
            self.steps_written += sum(isinstance(item, StepRow) for item in batch)
        else:
            self.batches_lost += 1
            log.error("study database: %d rows of this batch are not stored", len(batch))
        for item in batch:
            if isinstance(item, _Finish):
                if written:
                    item.done.set_result(True)
                else:
                    item.done.set_exception(RuntimeError("the study database could not be written"))
