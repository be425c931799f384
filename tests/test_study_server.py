"""The server in-process (FastAPI's TestClient): a whole participant, storage and export; tokens, CSRF, admin;
websocket messages validated without disturbing the game; human-human pairing; abandoned games."""

import json
import threading
from pathlib import Path
import time
import warnings

import numpy as np
import pytest

warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
from fastapi.testclient import TestClient  # noqa: E402

from gamma_coop.data import load_trajectories  # noqa: E402
from gamma_coop.study.bench import form_token  # noqa: E402
from gamma_coop.study.export import check_replay, export_games  # noqa: E402
from gamma_coop.study.messages import BadMessage, RateLimit, parse_client_message  # noqa: E402
from gamma_coop.study.server import create_app  # noqa: E402
from gamma_coop.study.storage import COMPLETE, INCOMPLETE, SKIPPED  # noqa: E402
from gamma_coop.study.web.sockets import FLOOD_MESSAGES  # noqa: E402
from study_support import ADMIN, LIKERT, database_rows, make_runtime, play_over_socket, study_data, submit  # noqa: E402
from study_support import human_pair_data, join as _join  # noqa: E402


def _routes(routes):
    """Every route of the app, those of its included routers too (FastAPI >= 0.16x keeps them inside)."""
    for route in routes:
        inner = getattr(route, "original_router", None)
        if inner is not None:
            yield from _routes(inner.routes)
        elif hasattr(route, "methods"):
            yield route


@pytest.fixture
def client(tmp_path):
    runtime = make_runtime(study_data(tmp_path / "study.db"), tmp_path)
    with TestClient(create_app(runtime)) as c:
        c.runtime = runtime
        yield c


def test_a_whole_participant_is_stored_and_exported(client, tmp_path):
    token = _join(client)
    assert client.get(f"/s/{token}").status_code == 200
    kinds = []
    while True:
        page = client.get(f"/api/s/{token}").json()
        kinds.append(page["kind"])
        if page["kind"] in ("practice", "game"):
            end, received = play_over_socket(client, token, action=5)
            assert end["status"] == COMPLETE
            assert received[0]["type"] == "start" and received[0]["partner"] == "agent"
        elif page["kind"] == "done":
            assert len(page["completion_code"]) == 8
            break
        else:
            answers = {"consent": {"agree": True}, "survey": LIKERT, "attention": {"attention": 2},
                       "final": {"final0": "the random one"}}.get(page["kind"], {})
            assert submit(client, token, answers).status_code == 200
    assert kinds == ["consent", "instructions", "practice", "game", "survey", "attention", "game", "survey",
                     "final", "done"]
    rows = database_rows(client.runtime.config.database_url)
    (participant,) = rows["participants"]
    assert participant.finished_at is not None and participant.attention_passed is True, \
        (participant.step, participant.finished_at, [(a.kind, a.key, a.value) for a in rows["answers"]])
    games = sorted(rows["games"], key=lambda g: g.started_at)
    assert [g.kind for g in games] == ["practice", "game", "game"] and {g.status for g in games} == {COMPLETE}
    assert {g.agent for g in games[1:]} == {"random", "stay"}
    assert len(rows["steps"]) == 10 + 2 * 15
    human = [s.action0 for s in rows["steps"] if s.game_id == games[1].id]
    # the keys sent over the socket were played; a tick that came before the client's key (20-ms ticks on a loaded
    # machine) plays STAY, never anything else
    assert set(human) <= {4, 5} and human.count(5) >= 3
    surveys = [a for a in rows["answers"] if a.kind == "survey"]
    assert len(surveys) == 8 and {a.game_id for a in surveys} == {g.id for g in games[1:]}
    assert {a.key: a.value for a in surveys if a.game_id == games[1].id} == LIKERT

    export = export_games(client.runtime.db, tmp_path / "out.npz")
    path, n, steps = export.path, export.games, export.steps
    assert (n, steps) == (2, 30)
    trajectories = load_trajectories(path)
    assert [t.meta["human_seats"] for t in trajectories] == [[0], [0]]
    assert trajectories[0].meta["player_ids"][0] == f"study-p{participant.id}"
    assert trajectories[0].meta["player_ids"][1].startswith("agent-")
    assert check_replay(path) == []
    n_all = export_games(client.runtime.db, tmp_path / "all.npz", practice=True).games
    assert n_all == 3


def test_tokens_csrf_and_admin(client):
    token = _join(client)
    other = _join(client, "p2")
    page = client.get(f"/api/s/{token}").json()
    assert client.get("/api/s/not-a-token").status_code == 404
    assert client.get("/s/not-a-token").status_code == 404
    assert submit(client, token, {"agree": True}, csrf="").status_code == 403
    other_csrf = client.get(f"/api/s/{other}").json()["csrf"]
    assert submit(client, token, {"agree": True}, csrf=other_csrf).status_code == 403
    r = client.post(f"/api/s/{token}/submit", json={"step": 0, "answers": {"agree": True}})   # no header at all
    assert r.status_code == 403
    assert submit(client, token, {"agree": False}).status_code == 422
    assert submit(client, token, {"agree": True}).status_code == 200
    assert submit(client, token, {"agree": True}, step=page["index"]).status_code == 409     # already submitted
    assert client.get(f"/api/s/{token}").json()["kind"] == "instructions"
    assert submit(client, token, {}).status_code == 200
    assert submit(client, token, {}).status_code == 409                                      # a game, not a form
    big = "x" * 70_000
    r = client.post(f"/api/s/{token}/submit", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    assert client.get("/join", params={"pid": "../../x"}).status_code == 422
    for path in ("/static/../server.py", "/static/..%2Fserver.py", "/static/config.py"):
        assert client.get(path).status_code == 404
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/api/admin/summary").status_code == 401
    assert client.get("/api/admin/summary", headers={"Authorization": "Bearer wrong"}).status_code == 401
    summary = client.get("/api/admin/summary", headers={"Authorization": f"Bearer {ADMIN}"}).json()
    assert summary["participants"] == 2
    assert client.get("/api/admin/export").status_code == 401
    admin_routes = [(route.path, method) for route in _routes(client.app.routes)
                    if route.path.startswith("/api/admin") for method in route.methods]
    assert len(admin_routes) == 3  # summary, invite, export: each behind the router's admin dependency
    for path, method in admin_routes:
        assert client.request(method, path).status_code == 401, path
    assert client.get("/api/admin/export", headers={"Authorization": f"Bearer {ADMIN}"}).status_code == 404  # none yet
    invite = client.post("/api/admin/invite", headers={"Authorization": f"Bearer {ADMIN}"}).json()["url"]
    assert client.get(invite.split("testserver")[1]).status_code == 200
    # header values that are not ASCII are wrong tokens, not server errors
    assert client.get("/api/admin/summary", headers={"Authorization": "Bearer é".encode()}).status_code == 401
    r = client.post(f"/api/s/{token}/submit", json={"step": 2, "answers": {}}, headers={"X-CSRF-Token": "ü".encode()})
    assert r.status_code == 403
    assert client.runtime.config.study.title in client.get("/").text   # the landing page has the study's title


def test_bad_messages_are_refused_and_the_game_goes_on(client):
    token = _join(client)
    for _ in range(2):
        submit(client, token, {"agree": True} if _ == 0 else {})
    bad = ["not json", json.dumps({"type": "chat", "text": "hi"}), json.dumps({"type": "action", "action": 6}),
           json.dumps({"type": "action", "action": "1"}), json.dumps({"type": "action", "action": True}),
           json.dumps({"type": "action", "action": 1, "more": 1}), json.dumps({"type": "action", "action": 1,
                                                                               "pad": "x" * 300})]
    end, received = play_over_socket(client, token, action=2, extra_messages=bad)
    assert end["status"] == COMPLETE
    errors = [m["error"] for m in received if m["type"] == "error"]
    assert errors  # the newest error replaces an unsent one, so at least the last arrives
    rows = database_rows(client.runtime.config.database_url)
    (game,) = rows["games"]
    assert game.rejected_messages == len(bad)
    assert len(rows["steps"]) == 10                          # every step of the practice game was played


def test_message_parsing_and_rate_limit():
    assert parse_client_message('{"type": "action", "action": 3}') == 3
    for bad in (None, b"\xff\xfe", "[]", '{"type": "action"}', '{"type": "action", "action": -1}', "x" * 300):
        with pytest.raises(BadMessage):
            parse_client_message(bad)
    now = [0.0]
    limit = RateLimit(10, clock=lambda: now[0])
    assert sum(limit.allow() for _ in range(50)) == 10      # a burst of at most `rate`
    now[0] += 0.5
    assert sum(limit.allow() for _ in range(50)) == 5       # then `rate` a second
    slow = RateLimit(0.25, clock=lambda: now[0])             # below one a second: one message every 4 s
    assert [slow.allow() for _ in range(3)] == [True, False, False]
    now[0] += 3.9
    assert not slow.allow()
    now[0] += 0.1
    assert [slow.allow() for _ in range(2)] == [True, False]


def test_unknown_session_socket_is_refused(client):
    from starlette.websockets import WebSocketDisconnect
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect("/ws/nobody") as ws:
            ws.receive_json()


# One message let through, then none for 1000 s: a flood cannot be broken up by messages the limit lets through,
# however slowly a starved CPU sends it (at 5 a second, a flood sent slower than FLOOD_MESSAGES per 0.2 s was never
# closed)
FLOOD_RATE = 0.001


def flood(ws) -> int:
    """Send past FLOOD_MESSAGES refused in a row; the code the server closes the socket with. Fails, rather than
    waiting for ever, if a round it plays ends first (a socket with no game is told "refused" and stays open)."""
    from starlette.websockets import WebSocketDisconnect
    for _ in range(2 * FLOOD_MESSAGES):
        ws.send_text('{"type": "action", "action": 1}')
    with pytest.raises(WebSocketDisconnect) as closed:
        while True:
            message = ws.receive_json()
            if message["type"] == "end" and message["status"] != "refused":
                pytest.fail("the round ended and the flood was never closed")
    return closed.value.code


def test_a_socket_that_was_looking_up_its_session_while_another_flooded_is_refused(tmp_path):
    """The one-socket place a flood frees is not taken by a connection that arrived before the flood was caught:
    its session is cooling down by the time its lookup returns."""
    from starlette.websockets import WebSocketDisconnect
    runtime = make_runtime(study_data(tmp_path / "study.db", max_sockets_per_session=1,
                                      max_messages_per_s=FLOOD_RATE), tmp_path)
    looking_up, go_on, slow = threading.Event(), threading.Event(), threading.Event()
    lookup = runtime.participants.get

    def slow_lookup(token):
        if slow.is_set():
            looking_up.set()
            go_on.wait(30)
        return lookup(token)

    runtime.participants.get = slow_lookup
    with TestClient(create_app(runtime)) as client:
        token = _join(client)
        late = {}

        def connect_late():
            try:
                with client.websocket_connect(f"/ws/{token}") as ws:
                    late["outcome"] = ("accepted", ws.receive_json())
            except WebSocketDisconnect as closed:
                late["outcome"] = ("refused", closed.code)

        with client.websocket_connect(f"/ws/{token}") as flooder:
            slow.set()
            thread = threading.Thread(target=connect_late)
            thread.start()
            assert looking_up.wait(30)                     # the late socket is inside its lookup
            assert flood(flooder) == 4430                  # slow down: the page retries later
        go_on.set()
        thread.join(30)
    assert late["outcome"] == ("refused", 4430)


def test_a_flooded_page_is_taken_back_before_its_round_is_abandoned(tmp_path):
    """A flood closes the socket with 4430 (slow down); the session may reconnect after half the abandon limit, and
    the round it was playing goes on (it was not abandoned and does not start again)."""
    from starlette.websockets import WebSocketDisconnect
    data = study_data(tmp_path / "study.db", tick_ms=50, horizon=400, max_messages_per_s=FLOOD_RATE,
                      abandon_after_s=8.0, max_absent_share=0.5)  # the 4-s cool-down is a fifth of the round: it must not void it here
    data.pop("practice")  # the first game is then a 20-s round, which outlasts the flood and the cool-down
    runtime = make_runtime(data, tmp_path)
    with TestClient(create_app(runtime)) as client:
        token = _join(client)
        for answers in ({"agree": True}, {}):
            assert submit(client, token, answers).status_code == 200
        with client.websocket_connect(f"/ws/{token}") as flooder:
            assert flooder.receive_json()["type"] == "start"
            assert flood(flooder) == 4430
        flooded_at = time.monotonic()
        with pytest.raises(WebSocketDisconnect) as early:  # still cooling down
            with client.websocket_connect(f"/ws/{token}") as ws:
                ws.receive_json()
        assert early.value.code == 4430
        time.sleep(max(0.0, flooded_at + 4.0 + 0.2 - time.monotonic()))  # past the cool-down: 0.5 x 8 s
        with client.websocket_connect(f"/ws/{token}") as ws:
            start = ws.receive_json()
        assert start["type"] == "start" and start["state"]["t"] > 0  # the same round, going on
        assert len(database_rows(runtime.config.database_url)["games"]) == 1  # not a second start of it


def test_two_participants_play_together(tmp_path):
    runtime = make_runtime(human_pair_data(tmp_path), tmp_path)
    with TestClient(create_app(runtime)) as client:
        tokens = [_join(client, "a"), _join(client, "b")]
        results = {}

        def play(i):
            results[i] = play_over_socket(client, tokens[i], action=[1, 4][i])

        threads = [threading.Thread(target=play, args=(i,)) for i in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        seats = sorted(results[i][1][[m["type"] for m in results[i][1]].index("start")]["seat"] for i in range(2))
        assert seats == [0, 1] and all(results[i][0]["status"] == COMPLETE for i in range(2))
        (game,) = database_rows(runtime.config.database_url)["games"]
        assert game.agent is None and game.participant0_id and game.participant1_id
        for token in tokens:
            assert client.get(f"/api/s/{token}").json()["kind"] == "survey"


def test_a_partner_that_never_comes_skips_the_round(tmp_path):
    runtime = make_runtime(human_pair_data(tmp_path, pair_timeout_s=0.3), tmp_path)
    with TestClient(create_app(runtime)) as client:
        token = _join(client)
        end, received = play_over_socket(client, token)
        assert end["status"] == "refused" and received[0]["type"] == "wait"
        assert client.get(f"/api/s/{token}").json()["kind"] == "done"     # the survey of that round too
        (game,) = database_rows(runtime.config.database_url)["games"]
        assert game.status == SKIPPED


def test_an_abandoned_game_is_incomplete_and_the_round_restarts(tmp_path):
    data = study_data(tmp_path / "study.db", tick_ms=50, horizon=200, abandon_after_s=0.2)
    data.pop("consent"), data.pop("instructions")
    runtime = make_runtime(data, tmp_path)
    with TestClient(create_app(runtime)) as client:
        token = _join(client)
        with client.websocket_connect(f"/ws/{token}") as ws:
            assert ws.receive_json()["type"] == "start"
            ws.receive_json()
        deadline = time.monotonic() + 10
        while runtime.live and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not runtime.live
        with client.websocket_connect(f"/ws/{token}") as ws:      # the same page again: a fresh game
            assert ws.receive_json()["state"]["t"] == 0
        rows = database_rows(runtime.config.database_url)
        first = min(rows["games"], key=lambda g: g.started_at)
        assert first.status == INCOMPLETE
        steps = sorted(s.t for s in rows["steps"] if s.game_id == first.id)
        assert steps == list(range(len(steps))) and 0 < len(steps) < 200
        absent = [s.absent for s in sorted(rows["steps"], key=lambda s: s.t) if s.game_id == first.id]
        assert absent[0] == 0 and absent[-1] == 1       # seat 0 had no browser at the end: marked, not a choice
        assert client.get(f"/api/s/{token}").json()["kind"] == "practice"


def test_a_socket_that_read_its_participant_before_the_round_ended_cannot_replay_it(client):
    """The websocket race: a socket opened as a round ends reads the participant (still at the game's step)
    before the step is saved; attaching it must not start a second game for the step already played."""
    from gamma_coop.study.errors import GameRefused
    from gamma_coop.study.messages import Outbox
    token = _join(client)
    for answers in ({"agree": True}, {}):
        assert submit(client, token, answers).status_code == 200
    stale = client.runtime.participants.get(token)          # read while the practice game is the current page
    end, _ = play_over_socket(client, token)
    assert end["status"] == COMPLETE and client.get(f"/api/s/{token}").json()["kind"] == "game"

    async def attach():
        return await client.runtime.games.attach(stale, Outbox())

    with pytest.raises(GameRefused, match="round is over"):
        client.portal.call(attach)
    games = database_rows(client.runtime.config.database_url)["games"]
    assert [(g.step, g.status) for g in games] == [(stale.step, COMPLETE)]


def test_consecutive_games_get_phases_spread_over_the_tick(client):
    """Games the server starts together would tick all at once; it gives the n-th one the phase frac(n x 0.618)
    of the tick period instead, so that their ticks spread out."""
    from gamma_coop.study.games import GOLDEN_FRACTION
    games, started = client.runtime.games, []
    start_game = games._start_game
    games._start_game = lambda *a: started.append(start_game(*a)) or started[-1]
    for pid in ("p1", "p2", "p3"):
        token = _join(client, pid)
        for answers in ({"agree": True}, {}):
            assert submit(client, token, answers).status_code == 200
        assert play_over_socket(client, token)[0]["status"] == COMPLETE
    tick_s = client.runtime.config.study.tick_ms / 1e3
    phases = [live.game.phase_s for live in started]
    np.testing.assert_allclose(phases, [(n * GOLDEN_FRACTION) % 1.0 * tick_s for n in range(3)])
    assert len(set(phases)) == 3


def test_a_second_tab_waits_beside_the_first_and_nothing_is_skipped(tmp_path):
    """A participant waiting for a human partner opens a second tab: both wait for the same partner, the game
    is played once, and no skipped round is recorded when the first wait's time is up."""
    runtime = make_runtime(human_pair_data(tmp_path, pair_timeout_s=1.5), tmp_path)
    with TestClient(create_app(runtime)) as client:
        a, b = _join(client, "a"), _join(client, "b")
        with client.websocket_connect(f"/ws/{a}") as tab1, client.websocket_connect(f"/ws/{a}") as tab2:
            assert tab1.receive_json()["type"] == "wait" and tab2.receive_json()["type"] == "wait"
            end, _ = play_over_socket(client, b)
            assert end["status"] == COMPLETE
            for tab in (tab1, tab2):
                kinds = []
                while not kinds or kinds[-1] != "end":
                    kinds.append(tab.receive_json()["type"])
                assert kinds[0] == "start"
        time.sleep(2.0)                                      # past the first wait's timeout
        games = database_rows(runtime.config.database_url)["games"]
        assert [g.status for g in games] == [COMPLETE]
        assert client.get(f"/api/s/{a}").json()["kind"] == "survey"


def test_one_participant_per_panel_id_even_when_joins_race(client):
    """Begin pressed eight times at once (a double click, two tabs of one form): one participant."""
    tokens = []
    form = client.get("/join", params={"pid": "panel-42"}).text
    csrf = form_token(form)

    def join():
        response = client.post("/join", data={"pid": "panel-42", "csrf": csrf}, follow_redirects=False)
        tokens.append(response.headers["location"].rsplit("/", 1)[-1])

    threads = [threading.Thread(target=join) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert len(tokens) == 8 and len(set(tokens)) == 1
    assert submit(client, tokens[0], {"agree": True}).status_code == 200
    again = _join(client, "panel-42")                        # the link clicked again: back to where they were
    assert again == tokens[0] and client.get(f"/api/s/{again}").json()["kind"] == "instructions"
    assert len(database_rows(client.runtime.config.database_url)["participants"]) == 1
    assert _join(client, "PANEL-42") == again                # ids are case-insensitive: the same person
    assert _join(client, "panel-43") != again
    # an id with a trailing newline is not the same id, nor a valid one
    assert client.get("/join", params={"pid": "panel-42\n"}, follow_redirects=False).status_code == 422


def test_enrolment_takes_a_post_from_its_own_form_only_and_sockets_from_its_own_pages_only(client):
    """A GET enrols nobody (an <img src=/join> on any page, a link preview); a POST without the form's token, with
    another token, or from another site's page is refused; a socket opened by another site's page is refused."""
    for _ in range(5):
        assert client.get("/join").status_code == 200
    form = client.get("/join", params={"pid": "site-a"}).text
    csrf = form_token(form)
    assert client.post("/join", data={"pid": "site-a"}, follow_redirects=False).status_code == 403
    assert client.post("/join", data={"pid": "site-a", "csrf": csrf + "x"}, follow_redirects=False).status_code == 403
    assert client.post("/join", data={"pid": "site-a", "csrf": csrf}, headers={"Origin": "https://evil.example"},
                       follow_redirects=False).status_code == 403
    assert not database_rows(client.runtime.config.database_url)["participants"]
    token = _join(client, "site-a")
    from starlette.websockets import WebSocketDisconnect
    with pytest.raises(WebSocketDisconnect) as refused:
        with client.websocket_connect(f"/ws/{token}", headers={"Origin": "https://evil.example"}) as ws:
            ws.receive_json()
    assert refused.value.code == 4403
    with client.websocket_connect(f"/ws/{token}", headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] in ("error", "start")   # its own page's socket is served


def test_concurrent_submits_of_one_page_store_it_once_and_refuse_the_rest(client):
    token = _join(client, "racer")
    codes = []

    for _ in range(3):  # a race is not lost every time: three rounds of ten, each a fresh page
        page = client.get(f"/api/s/{token}").json()
        answers = {"agree": True} if page["kind"] == "consent" else {}
        # all ten send the page they were shown: the first one taken moves the participant on, the rest are stale
        threads = [threading.Thread(target=lambda: codes.append(
            submit(client, token, answers, csrf=page["csrf"], step=page["index"]).status_code)) for _ in range(10)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        if page["kind"] != "consent":
            break
    assert codes.count(200) >= 1 and set(codes) <= {200, 409}, codes  # never a 500
    rows = database_rows(client.runtime.config.database_url)["answers"]
    assert len([r for r in rows if r.kind == "consent"]) == 1


def test_the_export_leaves_no_temporary_folder_and_a_last_game_finishes_the_participant(tmp_path):
    import tempfile
    data = study_data(tmp_path / "study.db")
    for key in ("consent", "instructions", "practice", "attention", "final"):
        data.pop(key)
    data["rounds"].update(agents=["random"], survey=False)         # the last page before "done" is a game
    runtime = make_runtime(data, tmp_path)
    with TestClient(create_app(runtime)) as client:
        token = _join(client)
        assert play_over_socket(client, token)[0]["status"] == COMPLETE
        assert client.get(f"/api/s/{token}").json()["kind"] == "done"
        (participant,) = database_rows(runtime.config.database_url)["participants"]
        assert participant.finished_at is not None
        before = set(Path(tempfile.gettempdir()).glob("study-export-*"))
        r = client.get("/api/admin/export", headers={"Authorization": f"Bearer {ADMIN}"})
        assert r.status_code == 200 and len(r.content) > 100
        assert set(Path(tempfile.gettempdir()).glob("study-export-*")) == before


def test_every_page_forbids_framing_and_foreign_scripts(client):
    token = _join(client)
    for path in ("/", f"/s/{token}", "/static/app.js", f"/api/s/{token}", "/admin"):
        headers = client.get(path).headers
        policy = headers.get("content-security-policy", "")
        assert "frame-ancestors 'none'" in policy and "script-src 'self'" in policy, path
        assert headers.get("x-frame-options") == "DENY", path


def test_past_max_live_games_a_new_round_and_a_new_participant_are_told_to_come_back_later(tmp_path):
    data = study_data(tmp_path / "study.db", tick_ms=50, horizon=400, max_live_games=1)
    for key in ("consent", "instructions", "practice"):
        data.pop(key)  # the first page is a round
    runtime = make_runtime(data, tmp_path)
    with TestClient(create_app(runtime)) as client:
        first, second = _join(client, "first"), _join(client, "second")
        with client.websocket_connect(f"/ws/{first}") as playing:
            assert playing.receive_json()["type"] == "start"
            with client.websocket_connect(f"/ws/{second}") as waiting:
                refusal = waiting.receive_json()
            assert refusal["type"] == "error" and "full" in refusal["error"]
            form = client.get("/join", params={"pid": "third"}).text
            csrf = form_token(form)
            full = client.post("/join", data={"pid": "third", "csrf": csrf}, follow_redirects=False)
            assert full.status_code == 503 and "full" in full.json()["detail"]
            for live in list(runtime.live.values()):
                live.game.stop()
        assert len(database_rows(runtime.config.database_url)["participants"]) == 2
