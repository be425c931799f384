"""The study server, in its own process on loopback, against hostile and unlucky clients while a participant
plays: bodies without a Content-Length are capped while they stream, and the game's tick does not notice.
Every client here is bounded in time."""

import asyncio
import json
import threading
import time

import httpx
import pytest
import websockets

from gamma_coop.study.bench import ServerProcess
from gamma_coop.study.server import MAX_BODY_BYTES
from study_support import join_server, write_config

CHUNK = b"x" * 65536


@pytest.fixture
def server(tmp_path):
    process = ServerProcess(write_config(tmp_path, tick_ms=50, horizon=400)).start()
    yield process
    process.kill()


def _at_first_game(server) -> str:
    token = join_server(server.url, "player")
    page = httpx.get(f"{server.url}/api/s/{token}", timeout=10).json()
    for answers in ({"agree": True}, {}):
        page = httpx.post(f"{server.url}/api/s/{token}/submit", json={"step": page["index"], "answers": answers},
                          headers={"X-CSRF-Token": page["csrf"]}, timeout=10).json()
    assert page["kind"] == "game"
    return token


async def _state_arrivals(server, token: str, seconds: float) -> list[float]:
    """Play (STAY) for `seconds`; the arrival time of every state message."""
    arrivals = []
    async with websockets.connect(server.url.replace("http", "ws") + f"/ws/{token}") as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            message = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if message["type"] == "state":
                arrivals.append(time.monotonic())
                await ws.send(json.dumps({"type": "action", "action": 4}))
    return arrivals


def _chunked_post(url: str, total: int, sent: list, outcome: list) -> None:
    """POST `total` bytes with no Content-Length (chunked), counting what the server let through."""
    def body():
        for _ in range(total // len(CHUNK)):
            sent[0] += len(CHUNK)
            yield CHUNK
    try:
        outcome.append(httpx.post(url, content=body(), headers={"Content-Type": "application/json"},
                                  timeout=30).status_code)
    except httpx.HTTPError as err:  # the server answered and closed while the body was still coming
        outcome.append(type(err).__name__)


def test_a_chunked_body_is_cut_off_while_it_streams_and_the_game_ticks_on(server):
    token = _at_first_game(server)
    total = 200 * 1024 * 1024
    posts = [([0], []) for _ in range(2)]
    threads = [threading.Thread(target=_chunked_post, args=(f"{server.url}/api/s/bogus/submit", total, sent, out))
               for sent, out in posts]
    start = time.monotonic()
    for t in threads:
        t.start()
    arrivals = asyncio.run(_state_arrivals(server, token, 4.0))
    for t in threads:
        t.join(30)
    assert all(not t.is_alive() for t in threads)
    for sent, outcome in posts:
        assert outcome and outcome[0] in (413, "WriteError", "RemoteProtocolError", "ReadError"), outcome
        # what got through before the answer: the cap plus what the sockets' buffers held, far from the 200 MB
        assert sent[0] < 32 * 1024 * 1024, sent
    assert time.monotonic() - start < 30
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    assert len(arrivals) > 40 and max(gaps) < 0.5, max(gaps)  # a 50 ms tick


def test_declared_and_streamed_bodies_over_the_limit_are_413_for_every_route(server):
    big = b"{" + b" " * MAX_BODY_BYTES + b"}"
    for path in ("/api/s/bogus/submit", "/api/admin/invite", "/join", "/nowhere"):
        r = httpx.post(f"{server.url}{path}", content=big, timeout=10)  # declared: refused before any read
        assert r.status_code == 413, (path, r.status_code)
    r = httpx.post(f"{server.url}/api/s/bogus/submit", content=iter([big]), timeout=10)  # the same, chunked
    assert r.status_code == 413 and r.headers["connection"] == "close"
    ok = httpx.post(f"{server.url}/api/s/bogus/submit", json={"step": 0, "answers": {}}, timeout=10)
    assert ok.status_code == 404  # a small body still reaches the route


async def _flood(server, token: str, sockets: int, seconds: float) -> dict:
    """Open `sockets` websockets of one session, then send actions on every open one as fast as they go. Every
    handshake settles before the first action: a socket closed for flooding puts its session in a cool-down, which
    would refuse a handshake still under way (the designed refusal, but not the per-session limit counted here)."""
    url = server.url.replace("http", "ws") + f"/ws/{token}"
    outcome = {"refused": 0, "closed_by_server": 0, "sent": 0}

    async def connect():
        try:
            return await websockets.connect(url)
        except websockets.exceptions.InvalidStatus:
            outcome["refused"] += 1

    async def flood(ws):
        try:
            async with ws:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    await ws.send('{"type": "action", "action": 1}')
                    outcome["sent"] += 1
                    if outcome["sent"] % 50 == 0:
                        await asyncio.sleep(0)
        except websockets.exceptions.ConnectionClosed:
            outcome["closed_by_server"] += 1

    opened = [ws for ws in await asyncio.gather(*[connect() for _ in range(sockets)]) if ws is not None]
    await asyncio.gather(*[flood(ws) for ws in opened])
    return outcome


def test_one_session_flooding_on_many_sockets_does_not_slow_another_game(server):
    player = _at_first_game(server)
    flooder = join_server(server.url, "flooder")

    async def both():
        flood = asyncio.create_task(_flood(server, flooder, 6, 4.0))
        arrivals = await _state_arrivals(server, player, 5.0)
        return arrivals, await flood

    arrivals, outcome = asyncio.run(both())
    assert outcome["refused"] == 2                     # 4 sockets per session at most
    assert outcome["closed_by_server"] == 4            # each closed once it kept on past the rate limit
    gaps = sorted(b - a for a, b in zip(arrivals, arrivals[1:]))
    assert len(gaps) > 60 and gaps[int(0.99 * len(gaps))] < 0.2, gaps[-5:]  # 50 ms ticks, p99 under 200 ms


def _raw_socket(url: str, token: str):
    """A websocket opened by hand (handshake only): the test then sends what no library would, or nothing."""
    import base64
    import os
    sock = _raw(url)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET /ws/{token} HTTP/1.1\r\nHost: {url.split('//')[1]}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    assert b" 101 " in sock.recv(4096).split(b"\r\n")[0]
    return sock


def _raw_text_frames(url: str, token: str, payload: bytes, frames: int) -> None:
    """A websocket handshake by hand, then `frames` masked text frames carrying `payload` (any bytes)."""
    import os
    with _raw_socket(url, token) as sock:
        mask = os.urandom(4)
        body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        frame = bytes([0x81, 0x80 | len(payload)]) + mask + body
        try:
            for _ in range(frames):
                sock.sendall(frame)
            sock.recv(4096)  # the server's close, or nothing
        except OSError:
            pass  # closed by the server: what a bad frame should get


def test_invalid_utf8_frames_close_the_socket_without_a_traceback(server):
    token = _at_first_game(server)
    _raw_text_frames(server.url, token, b'{"type": "action", "action": \xff}', frames=20)
    time.sleep(1.0)
    ok = httpx.get(f"{server.url}/api/s/{token}", timeout=10)
    assert ok.status_code == 200  # the server goes on
    log = server.log.read_text()
    assert "Traceback" not in log, log[-2000:]
    assert "Invalid UTF-8" in log  # one line says what was refused


def test_a_socket_whose_network_is_gone_is_closed_by_its_pings_and_its_seat_is_absent(tmp_path):
    """A browser whose network vanished sends no close and answers no ping (here: a socket that goes silent
    after its handshake). The server's pings find it within ping interval + timeout (0.5 + 1 s here), and from
    then on the seat's steps are recorded absent, not as the person's STAYs."""
    from study_support import database_rows
    process = ServerProcess(write_config(tmp_path, tick_ms=50, horizon=400, ping_interval_s=0.5,
                                         ping_timeout_s=1.0)).start()
    try:
        token = _at_first_game(process)
        with _raw_socket(process.url, token):
            time.sleep(4.0)                      # silent: no reads, no pongs, no close
            steps = sorted(database_rows(f"sqlite:///{tmp_path / 'study.db'}")["steps"], key=lambda s: s.t)
    finally:
        process.kill()
    late = [s.absent for s in steps if s.at_ms > 2_500]   # found by 0.5 + 1 s, with a second of room
    assert steps and steps[0].absent == 0                # there at first
    assert len(late) > 10 and all(late), [(s.t, s.at_ms, s.absent) for s in steps][-5:]


def _raw(url: str):
    import socket
    host, port = url.split("//")[1].split(":")
    return socket.create_connection((host, int(port)), timeout=10)


def _closed_within(sock, seconds: float) -> tuple[bool, bytes]:
    """Whether the server closed `sock` within `seconds` (reading what it sent until then)."""
    import socket
    sock.settimeout(0.1)
    received, end = b"", time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = sock.recv(65536)
        except socket.timeout:
            continue
        except OSError:
            return True, received
        if not data:
            return True, received
        received += data
    return False, received


def _closed_now(sock) -> bool:
    """Whether the server has closed `sock` by now (without waiting)."""
    import select
    if not select.select([sock], [], [], 0)[0]:
        return False
    try:
        return sock.recv(65536) == b""
    except OSError:
        return True


def test_the_front_door_refuses_huge_and_slow_headers_bodies_where_none_is_taken_and_too_many_connections(tmp_path):
    """While a participant plays: a 1 MB header is refused (400) at once; a request line never finished is closed
    after header_timeout_s (2 s here); a GET with an 800 MB or a chunked body is answered 413, its body unread; past
    max_connections (24 here) a connection is closed as it arrives; the game ticks on through all of it."""
    process = ServerProcess(write_config(tmp_path, tick_ms=50, horizon=400, header_timeout_s=2.0,
                                         max_connections=24)).start()
    outcome = {}
    try:
        player = _at_first_game(process)

        def attacks():
            huge = _raw(process.url)
            huge.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * (1 << 20) + b"\r\n\r\n")
            outcome["huge"] = _closed_within(huge, 3.0)
            slow = _raw(process.url)
            slow.sendall(b"GET /heal")          # and nothing more
            opened = time.monotonic()
            outcome["slow"] = _closed_within(slow, 5.0), time.monotonic() - opened
            outcome["body"] = []
            for declared in (b"Content-Length: 800000000", b"Transfer-Encoding: chunked"):
                body = _raw(process.url)
                body.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n" + declared + b"\r\n\r\n"
                             + (b"10000\r\n" if b"chunked" in declared else b"") + b"x" * 65536)
                outcome["body"].append(_closed_within(body, 3.0))
                body.close()
            crowd = [_raw(process.url) for _ in range(40)]
            time.sleep(0.3)                     # well before the header timeout: closed now = closed on arrival
            outcome["crowd"] = [_closed_now(c) for c in crowd]
            for sock in [huge, slow, *crowd]:
                sock.close()

        attacker = threading.Thread(target=attacks)
        attacker.start()
        arrivals = asyncio.run(_state_arrivals(process, player, 8.0))
        attacker.join(30)
        healthy = httpx.get(f"{process.url}/healthz", timeout=10).status_code
    finally:
        process.kill()
    (closed, answer) = outcome["huge"]
    assert closed and answer.startswith(b"HTTP/1.1 400")
    (closed, _), after = outcome["slow"]
    assert closed and 1.9 < after < 4.5
    for closed, answer in outcome["body"]:      # declared, and chunked: answered at once, the rest never read
        assert closed and answer.startswith(b"HTTP/1.1 413")
    assert 10 <= sum(outcome["crowd"]) < 40              # the ones past 24 open connections (the player's among them)
    assert healthy == 200
    gaps = sorted(b - a for a, b in zip(arrivals, arrivals[1:]))
    assert len(gaps) > 100 and gaps[int(0.99 * len(gaps))] < 0.2, gaps[-5:]  # 50-ms ticks, p99 under 200 ms
    assert "Traceback" not in process.log.read_text()
