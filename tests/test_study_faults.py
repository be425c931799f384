"""The server as its own process: SIGKILLed mid-game, nothing committed is lost and the game is marked incomplete
on restart; a small version of the load benchmark (`gamma bench study`)."""

import asyncio
import json
import time

import httpx
import numpy as np
import websockets

from gamma_coop.study.bench import ServerProcess, run_bench
from gamma_coop.study.config import load_config
from gamma_coop.study.export import check_replay, export_games
from gamma_coop.study.storage import INCOMPLETE, Database
from study_support import SMALL_NET, database_rows, join_server, write_config


async def _play_until_killed(server, token, seconds):
    async with websockets.connect(server.url.replace("http", "ws") + f"/ws/{token}") as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            message = json.loads(await ws.recv())
            if message["type"] == "state":
                await ws.send(json.dumps({"type": "action", "action": 2 if message["t"] % 2 else 5}))


def test_sigkill_mid_game_loses_nothing_committed(tmp_path):
    config = write_config(tmp_path)
    url = load_config(config).database_url
    server = ServerProcess(config).start()
    try:
        token = join_server(server.url, "k1")
        page = httpx.get(f"{server.url}/api/s/{token}").json()
        for answers in ({"agree": True}, {}):
            page = httpx.post(f"{server.url}/api/s/{token}/submit", json={"step": page["index"], "answers": answers},
                              headers={"X-CSRF-Token": page["csrf"]}).json()
        assert page["kind"] == "game"
        asyncio.run(_play_until_killed(server, token, 3.0))
        before = database_rows(url)                       # what is committed at this moment, read by another connection
        server.kill()                                     # SIGKILL: no shutdown code runs
    finally:
        server.kill()
    (game,) = before["games"]
    assert game.status == "running" and len(before["steps"]) >= 20

    restarted = ServerProcess(config).start()             # marks the game left running as incomplete
    try:
        after = database_rows(url)
        (game,) = after["games"]
        assert game.status == INCOMPLETE
        steps = sorted(after["steps"], key=lambda s: s.t)
        assert [s.t for s in steps] == list(range(len(steps))) and len(steps) >= len(before["steps"])
        assert {(s.t, s.action0, s.action1) for s in before["steps"]} <= {(s.t, s.action0, s.action1) for s in steps}
        assert {a.key for a in after["answers"]} == {"agree"}
        assert after["participants"][0].step == before["participants"][0].step   # still at the game page
        page = httpx.get(f"{restarted.url}/api/s/{token}").json()
        assert page["kind"] == "game"
        db = Database(url)
        export = export_games(db, tmp_path / "cut.npz", incomplete=True)
        path, n = export.path, export.games
        assert n == 1 and check_replay(path) == []       # the cut-off game replays as far as it went
        db.close()
    finally:
        restarted.stop()


def test_concurrent_participants_small_load_beside_a_hostile_client(tmp_path):
    """The benchmark's small version: 8 scripted participants, 60 steps at the real 150 ms tick, against a small
    recurrent policy (quicker to compile than the paper's CNN, which `gamma bench study` uses), with the hostile
    client of `gamma bench study --hostile` beside them (its own game is not counted)."""
    result = run_bench(games=8, horizon=60, tick_ms=150, folder=tmp_path, net=SMALL_NET, hostile=True)
    hostile = result.hostile
    assert hostile["posts"] >= 1 and hostile["posts_cut_off"] == hostile["posts"], hostile
    # The server closes flooding sockets and then refuses the session's reconnects for a while (or beyond its
    # 4 sockets). How many open before the first flood closes one depends on timing (2 under a loaded CI): every
    # socket but those open when the flood stopped (at most the session's 4) was closed by the server.
    assert hostile["sockets_refused"] >= 2 and hostile["sockets_closed"] >= 1, hostile
    assert hostile["sockets_opened"] - hostile["sockets_closed"] <= 4, hostile
    assert result.complete == 8 and result.lost_steps == 0 and result.steps_recorded == 8 * 60
    assert result.client_errors == 0
    assert abs(result.tick_p50_ms - 150) < 10, result
    # Generous: CI runs the other tests beside this one on 2 cores (320 ms seen with two training jobs running).
    assert result.tick_p99_ms < 3 * 150, result
    assert np.isfinite(result.client_p99_ms)
    assert result.agent_late_steps <= 8 * 60 * 0.05, result
