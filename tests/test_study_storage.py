"""Storage: the recorder commits games, steps and their completion in order; games left running are marked
incomplete; an export of a game that served a soup replays to the same rewards (and a tampered one does not)."""

import jax
import numpy as np

from gamma_coop.data import load_trajectories, replay_states, save_trajectories
from gamma_coop.overcooked import Overcooked
from gamma_coop.overcooked.state import EAST as E, INTERACT as I, NORTH as N, SOUTH as S, STAY, WEST as W
from gamma_coop.study.export import check_replay, export_games
from gamma_coop.study.storage import COMPLETE, INCOMPLETE, RUNNING, Database, GameRecord, Recorder, state_to_json
from study_support import database_rows

# Cramped room, player 0 alone: three onions into the pot, a dish, the soup, served at step 39 (old dynamics).
SOUP_SCRIPT = [N, W, I, E, N, I] + [W, I, E, N, I] * 2 + [W, S, S, I] + [STAY] * 12 + [N, E, N, I, S, E, S, I]


def _game_row(env, game_id, status=RUNNING):
    return GameRecord(id=game_id, participant0_id=None, participant1_id=None, kind="game", round=0, step=0,
                      layout=env.layout.name, dynamics=env.dynamics, horizon=len(SOUP_SCRIPT), tick_ms=150,
                      agent="stay", agent_source="scripted:stay", agent_seat=1,
                      start_state=state_to_json(env.initial_state()), status=status)


def _record(recorder, env, game_id, steps, finish=True):
    recorder.add_game(_game_row(env, game_id))
    state, score = env.initial_state(), 0.0
    step = jax.jit(env.step)
    for t, a in enumerate(SOUP_SCRIPT[:steps]):
        state, reward, _ = step(None, state, np.array([a, STAY]))
        score += float(reward)
        recorder.add_step(game_id, t, (a, STAY), float(reward), t * 150.0)
    return recorder.finish_game(game_id, COMPLETE, score) if finish else None


def test_an_exported_soup_replays_exactly(tmp_path):
    env = Overcooked("cramped_room")
    db = Database(f"sqlite:///{tmp_path / 'study.db'}")
    recorder = Recorder(db, flush_s=0.01)
    _record(recorder, env, "served", len(SOUP_SCRIPT)).result(10)
    recorder.close()
    (game,) = database_rows(db.url)["games"]
    assert game.status == COMPLETE and game.score == 20.0
    export = export_games(db, tmp_path / "out.npz")
    path, games, steps = export.path, export.games, export.steps
    assert (games, steps) == (1, len(SOUP_SCRIPT)) and check_replay(path) == []
    (t,) = load_trajectories(path)
    _, rewards, _ = replay_states(Overcooked(t.layout, t.dynamics), t.start, t.actions)
    assert float(np.asarray(rewards).sum()) == 20.0 and t.meta["human_seats"] == [] and t.meta["agent"] == "stay"
    t.rewards = np.zeros_like(t.rewards)          # a file whose rewards disagree with its actions is caught
    save_trajectories(tmp_path / "tampered.npz", [t])
    assert check_replay(tmp_path / "tampered.npz") != []


def test_games_left_running_become_incomplete_with_their_steps(tmp_path):
    env = Overcooked("cramped_room")
    db = Database(f"sqlite:///{tmp_path / 'study.db'}")
    recorder = Recorder(db, flush_s=0.01)
    _record(recorder, env, "cut", 25, finish=False)
    _record(recorder, env, "done", len(SOUP_SCRIPT)).result(10)   # written after the first game's rows
    recorder.close()
    assert {g.id: g.status for g in database_rows(db.url)["games"]} == {"cut": RUNNING, "done": COMPLETE}
    assert db.mark_interrupted_games() == 1
    rows = database_rows(db.url)
    assert {g.id: g.status for g in rows["games"]} == {"cut": INCOMPLETE, "done": COMPLETE}
    assert sorted(s.t for s in rows["steps"] if s.game_id == "cut") == list(range(25))
    assert export_games(db, tmp_path / "complete.npz").games == 1                  # complete games only by default
    export = export_games(db, tmp_path / "all.npz", incomplete=True)
    path, games = export.path, export.games
    assert games == 2 and check_replay(path) == []


def test_a_game_left_running_is_scored_with_the_rewards_of_its_recorded_steps(tmp_path):
    env = Overcooked("cramped_room")
    db = Database(f"sqlite:///{tmp_path / 'study.db'}")
    recorder = Recorder(db, flush_s=0.01)
    _record(recorder, env, "served-then-cut", len(SOUP_SCRIPT), finish=False)
    recorder.close()
    assert db.mark_interrupted_games() == 1
    (game,) = database_rows(db.url)["games"]
    assert game.status == INCOMPLETE and game.score == 20.0   # the soup it served before the server died


def test_a_database_of_an_earlier_version_gets_the_new_columns(tmp_path):
    import sqlite3
    path = tmp_path / "old.db"
    with sqlite3.connect(path) as connection:  # the steps table as it was before `absent`
        connection.execute("CREATE TABLE steps (game_id VARCHAR(32) NOT NULL, t INTEGER NOT NULL, action0 INTEGER "
                           "NOT NULL, action1 INTEGER NOT NULL, reward FLOAT NOT NULL, at_ms FLOAT NOT NULL, "
                           "PRIMARY KEY (game_id, t))")
        connection.execute("INSERT INTO steps VALUES ('old', 0, 4, 4, 0.0, 0.0)")
    db = Database(f"sqlite:///{path}")
    recorder = Recorder(db, flush_s=0.01)
    _record(recorder, Overcooked("cramped_room"), "new", 3).result(10)
    recorder.close()
    steps = {(s.game_id, s.t): s.absent for s in database_rows(db.url)["steps"]}
    assert steps[("old", 0)] == 0 and steps[("new", 2)] == 0
