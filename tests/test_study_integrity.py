"""Data a study can trust: a database that refuses writes for a while loses nothing and completes the round once;
a damaged game does not block the export of the others; a player who is not there is recorded as absent, their
steps are left out of learning, and a round they missed does not count (no completion code for it); a socket whose
network is gone is found by its pings within seconds."""

import json
import threading
import time

import numpy as np
import pytest
from sqlalchemy import delete
from sqlalchemy.exc import OperationalError

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402

from gamma_coop.data.sequences import Replayer, covering_windows, to_sequences  # noqa: E402
from gamma_coop.data.store import load_trajectories  # noqa: E402
from gamma_coop.partners.bc import bc_samples  # noqa: E402
from gamma_coop.study.export import export_games  # noqa: E402
from gamma_coop.study.server import create_app  # noqa: E402
from gamma_coop.study.storage import COMPLETE, INCOMPLETE, Database, StepRow  # noqa: E402
from study_support import database_rows, human_pair_data, join, make_runtime, play_within, study_data  # noqa: E402


class FailingCommits:
    """The database's session factory, refusing `failures` write transactions once `armed` (as a full disk or a
    read-only file would: sqlite's OperationalError), then writing again."""

    def __init__(self, session):
        self.session, self.failures, self.armed, self.refused = session, 0, threading.Event(), 0

    def __call__(self, *args, **kwargs):
        return self.session(*args, **kwargs)

    def begin(self):
        if self.armed.is_set() and self.refused < self.failures:
            self.refused += 1
            raise OperationalError("COMMIT", {}, Exception("attempt to write a readonly database"))
        return self.session.begin()


def _first_game_data(tmp_path, **study) -> dict:
    data = study_data(tmp_path / "study.db", **study)
    for key in ("consent", "instructions", "practice"):
        data.pop(key)  # the first page is a round
    return data


def test_a_database_refusing_commits_mid_round_loses_no_step_and_the_round_completes_once(tmp_path):
    runtime = make_runtime(_first_game_data(tmp_path, tick_ms=20, horizon=60), tmp_path)
    with TestClient(create_app(runtime)) as client:
        recorder = runtime.games.recorder
        recorder.max_backoff_s = 0.2
        failing = FailingCommits(runtime.db.session)
        failing.failures = 12   # about 2 s of refused commits
        runtime.db.session = failing
        token = join(client)

        def arm_mid_round():
            while recorder.steps_written < 10:
                time.sleep(0.005)
            failing.armed.set()

        arming = threading.Thread(target=arm_mid_round, daemon=True)
        arming.start()
        end, received = play_within(client, token, 60, action=1)
        arming.join(5)
        assert failing.refused == 12 and recorder.write_errors >= 12
        kinds = [m["type"] for m in received]
        assert "saving" in kinds and "saved" in kinds     # the round paused and said why
        assert end["status"] == COMPLETE
        rows = database_rows(runtime.config.database_url)
        (game,) = rows["games"]
        assert game.status == COMPLETE
        assert sorted(s.t for s in rows["steps"]) == list(range(60))   # every played step, once
        assert client.get(f"/api/s/{token}").json()["kind"] == "survey"  # moved on, once
        assert export_games(runtime.db, tmp_path / "all.npz").games == 1


def test_a_damaged_game_is_left_out_of_the_export_and_named(tmp_path):
    runtime = make_runtime(_first_game_data(tmp_path, tick_ms=20, horizon=30), tmp_path)
    with TestClient(create_app(runtime)) as client:
        tokens = [join(client, pid) for pid in ("a", "b")]
        for token in tokens:
            assert play_within(client, token, 60)[0]["status"] == COMPLETE
        games = database_rows(runtime.config.database_url)["games"]
        damaged = games[0].id
        with runtime.db.session.begin() as s:
            s.execute(delete(StepRow).where(StepRow.game_id == damaged, StepRow.t.in_([3, 4, 5, 9])))
        export = export_games(runtime.db, tmp_path / "out.npz")
        assert export.games == 1 and len(export.damaged) == 1
        assert damaged in export.damaged[0] and "3-5, 9" in export.damaged[0]
        assert [t.meta["game_id"] for t in load_trajectories(export.path)] == [games[1].id]
        response = client.get("/api/admin/export", headers={"Authorization": "Bearer test-admin-token"})
        assert response.status_code == 200 and response.headers["X-Damaged-Games-Left-Out"] == "1"


def test_a_human_partner_who_leaves_is_absent_the_round_does_not_count_and_learning_skips_those_steps(tmp_path):
    runtime = make_runtime(human_pair_data(tmp_path, tick_ms=20, horizon=100), tmp_path)
    with TestClient(create_app(runtime)) as client:
        stayer, leaver = join(client, "stays"), join(client, "leaves")
        result = {}
        thread = threading.Thread(target=lambda: result.update(end=play_within(client, stayer, 60, action=1)))
        thread.start()
        with client.websocket_connect(f"/ws/{leaver}") as ws:   # plays a few steps, then closes the tab
            states = 0
            while states < 8:
                message = ws.receive_json()
                if message["type"] == "state":
                    states += 1
                    ws.send_text(json.dumps({"type": "action", "action": 2}))
        thread.join(30)
        end, _ = result["end"]
        assert end["status"] == INCOMPLETE and end["reason"] == "absent"   # ended early: it cannot count
        rows = database_rows(runtime.config.database_url)
        (game,) = rows["games"]
        assert game.status == INCOMPLETE
        leaver_seat = [game.participant0_id, game.participant1_id].index(
            next(p.id for p in rows["participants"] if p.external_id == "leaves"))
        absent = np.array([[s.absent >> k & 1 for k in (0, 1)] for s in sorted(rows["steps"], key=lambda s: s.t)])
        assert absent[:, 1 - leaver_seat].sum() == 0
        assert 25 < absent[:, leaver_seat].sum() <= len(absent) - 5       # beyond a quarter of 100 steps
        for token in (stayer, leaver):  # nobody moved on, no completion code: the round starts again
            assert client.get(f"/api/s/{token}").json()["kind"] == "game"
        assert all(p.finished_at is None for p in rows["participants"])

        export = export_games(runtime.db, tmp_path / "games.npz", incomplete=True)
        (trajectory,) = load_trajectories(export.path)
        assert np.array_equal(trajectory.absent, absent.astype(bool))
        assert trajectory.meta["absent_steps"] == absent.sum(0).tolist() and export.absent_steps == absent.sum()
        seqs = to_sequences([trajectory])
        _, actions, _ = bc_samples(seqs, "featurized")
        assert len(actions) == 2 * len(absent) - absent.sum()            # BC: the absent steps are not targets
        windows = covering_windows(seqs, 16)
        _, _, mask = Replayer(seqs, "featurized", 16, cached=True)(windows)  # the VAE and fine-tuning's data
        assert int(np.asarray(mask).sum()) == 2 * len(absent) - absent.sum()
        for seat in (0, 1):
            assert np.asarray(mask)[windows[:, 1] == seat].sum() == len(absent) - absent[:, seat].sum()


def test_the_store_keeps_absence_and_files_without_it_read_as_all_present(tmp_path):
    from gamma_coop.data.store import save_trajectories
    runtime = make_runtime(_first_game_data(tmp_path, tick_ms=20, horizon=20), tmp_path)
    with TestClient(create_app(runtime)) as client:
        assert play_within(client, join(client), 60)[0]["status"] == COMPLETE
    db = Database(runtime.config.database_url)
    (played,) = load_trajectories(export_games(db, tmp_path / "one.npz").path)
    db.close()
    assert played.absent.shape == (20, 2) and not played.absent.any()
    played.absent = None
    (again,) = load_trajectories(save_trajectories(tmp_path / "none.npz", [played]))
    assert again.absent is None and not again.absent_mask().any()
