"""Study games -> the trajectory store (`data.store`), the same kind of file as the converted 2019 human data.

Each game becomes one Trajectory: its recorded start state, joint actions and rewards. Metadata says which
seats were human (`human_seats`), who sat where (`player_ids`: "study-p<participant id>" or "agent-<name>"),
the participant ids, the agent and its member, the round and the game id, so a BC trainer can keep only the
human seats. By default only complete rounds are exported (not practice, not games cut off).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from sqlalchemy import select

from gamma_coop.data.store import Trajectory, save_trajectories
from gamma_coop.study.errors import StudyError
from gamma_coop.study.storage import (COMPLETE, INCOMPLETE, Database, GameRecord, Participant, StepRow,
                                      state_from_json)


class NoGamesError(StudyError, ValueError, status=404):
    """No games to export (the admin export answers 404)."""


def select_games(db: Database, practice: bool = False, incomplete: bool = False,
                 attentive_only: bool = False) -> list[GameRecord]:
    statuses = [COMPLETE, INCOMPLETE] if incomplete else [COMPLETE]
    kinds = ["game", "practice"] if practice else ["game"]
    with db.session() as s:
        games = list(s.scalars(select(GameRecord).where(GameRecord.status.in_(statuses), GameRecord.kind.in_(kinds))
                               .order_by(GameRecord.started_at)))
        if attentive_only:
            failed = set(s.scalars(select(Participant.id).where(Participant.attention_passed.is_(False))))
            games = [g for g in games if not {g.participant0_id, g.participant1_id} & failed]
    return games


class DamagedGame(ValueError):
    """A stored game whose steps cannot be replayed (some are missing): left out of an export, which says so."""


def game_trajectory(db: Database, game: GameRecord) -> Trajectory:
    """One stored game as a Trajectory, with the steps each human seat was absent (`absent`, and their counts in
    meta `absent_steps`). Raises DamagedGame when its recorded steps are not 0..T-1."""
    with db.session() as s:
        rows = np.array(s.execute(select(StepRow.t, StepRow.action0, StepRow.action1, StepRow.reward, StepRow.absent)
                                  .where(StepRow.game_id == game.id).order_by(StepRow.t)).all(),
                        np.float64).reshape(-1, 5)
    if not np.array_equal(rows[:, 0], np.arange(len(rows))):
        missing = sorted(set(range(int(rows[:, 0].max()) + 1)) - set(rows[:, 0].astype(int).tolist())) \
            if len(rows) else []
        raise DamagedGame(f"game {game.id}: steps {_ranges(missing)} are missing, so it cannot be replayed")
    participants = [game.participant0_id, game.participant1_id]
    absent = (rows[:, 4:5].astype(np.int64) >> np.arange(2)) & 1 == 1   # bit s: seat s absent
    return Trajectory(
        layout=game.layout, dynamics=game.dynamics, start=state_from_json(game.start_state),
        actions=rows[:, 1:3].astype(np.int8), rewards=rows[:, 3].astype(np.float32), absent=absent,
        meta={"source": "study", "split": "study", "game_id": game.id, "kind": game.kind, "round": game.round,
              "status": game.status, "score": game.score, "tick_ms": game.tick_ms,
              "human_seats": [i for i, p in enumerate(participants) if p is not None],
              "participant_ids": participants,
              "player_ids": [f"study-p{p}" if p is not None else f"agent-{game.agent}" for p in participants],
              "agent": game.agent, "agent_source": game.agent_source, "agent_identity": game.agent_identity,
              "agent_late_steps": game.agent_late_steps,
              "absent_steps": [int(n) for n in absent.sum(0)]})


def _ranges(numbers: list[int]) -> str:
    """[3, 4, 5, 9] -> "3-5, 9"."""
    parts, start = [], None
    for i, n in enumerate(numbers):
        start = n if start is None else start
        if i + 1 == len(numbers) or numbers[i + 1] != n + 1:
            parts.append(f"{start}-{n}" if n > start else str(n))
            start = None
    return ", ".join(parts)


@dataclasses.dataclass
class Export:
    path: Path
    games: int
    steps: int
    absent_steps: int
    damaged: list[str]    # one line per game left out, naming it and why


def export_games(db: Database, out: str | Path, practice: bool = False, incomplete: bool = False,
                 attentive_only: bool = False, progress=lambda done, total: None) -> Export:
    """Write the selected games to `out`: every one that can be replayed; a damaged one is left out and named in
    `damaged`, so one bad game never blocks the others."""
    games = select_games(db, practice, incomplete, attentive_only)
    if not games:
        raise NoGamesError(f"{db.url}: no {'complete ' if not incomplete else ''}games to export")
    trajectories, damaged = [], []
    for i, game in enumerate(games):
        try:
            trajectories.append(game_trajectory(db, game))
        except DamagedGame as err:
            damaged.append(str(err))
        progress(i + 1, len(games))
    if not trajectories:
        raise NoGamesError(f"{db.url}: every selected game is damaged: {'; '.join(damaged)}")
    path = save_trajectories(out, trajectories, extra={"source": "study", "damaged_games_left_out": damaged})
    return Export(path, len(trajectories), sum(len(t) for t in trajectories),
                  sum(int(t.absent_mask().sum()) for t in trajectories), damaged)


def check_replay(path: str | Path) -> list[str]:
    """Replay every trajectory of an exported file through the env: the problems found (none: all match)."""
    from gamma_coop.data.store import load_trajectories, replay_states
    from gamma_coop.overcooked import Overcooked
    problems = []
    envs: dict[tuple, Overcooked] = {}
    for t in load_trajectories(path):
        env = envs.setdefault((t.layout, t.dynamics), Overcooked(t.layout, t.dynamics))
        _, rewards, _ = replay_states(env, t.start, t.actions)
        if not np.array_equal(np.asarray(rewards), t.rewards) \
                or (t.meta["status"] == COMPLETE and float(t.rewards.sum()) != t.meta["score"]):
            problems.append(f"game {t.meta['game_id']}: replayed return {float(np.asarray(rewards).sum())}, "
                            f"recorded {t.meta['score']}")
    return problems
