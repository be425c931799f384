"""The load benchmark: a study server in its own process and N scripted participants, each a websocket client
on loopback pressing random keys, all playing at once. Tick intervals come from the server's own tick times
as committed to the database (`steps.at_ms`); lost steps are those of the horizon missing from it.

`ServerProcess` (start `gamma study serve` in a subprocess, wait until it answers, stop or SIGKILL it) is also
what the fault and browser tests use.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

import numpy as np

ADMIN_TOKEN_ENV = "GAMMA_STUDY_ADMIN_TOKEN"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """`gamma study serve --config CONFIG` on a free loopback port, in a subprocess (its output in `log`)."""

    def __init__(self, config: Path, admin_token: str = "bench-admin-token", startup_timeout_s: float = 180):
        self.config, self.admin_token, self.timeout = Path(config), admin_token, startup_timeout_s
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = self.config.with_suffix(f".{self.port}.log")
        self.process: Optional[subprocess.Popen] = None

    def start(self) -> "ServerProcess":
        env = {**os.environ, ADMIN_TOKEN_ENV: self.admin_token, "JAX_PLATFORMS": "cpu"}
        with open(self.log, "wb") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "gamma_coop.study.cli", "serve", "--config", str(self.config),
                 "--port", str(self.port), "--status-every", "0"], stdout=log, stderr=subprocess.STDOUT, env=env)
        self._wait_ready()
        return self

    def _wait_ready(self) -> None:
        import httpx
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the study server exited with {self.process.returncode}:\n{self.log.read_text()}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        self.kill()
        raise RuntimeError(f"the study server did not answer within {self.timeout:.0f} s:\n{self.log.read_text()}")

    def stop(self) -> int:
        """Ctrl-C, as a person would stop it: running games are closed as incomplete."""
        if self.process and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def kill(self) -> None:
        if self.process and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def __enter__(self) -> "ServerProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def write_config(folder: Path, layout: str, agent_source: str, tick_ms: int, horizon: int, **study) -> Path:
    """A study of one round with no pages around it: the game starts as soon as a participant joins."""
    lines = ["[study]", f'database = "sqlite:///{folder / "study.db"}"', f"tick_ms = {tick_ms}",
             f"horizon = {horizon}", "countdown_s = 0", 'agent_roots = ["."]']
    lines += [f"{k} = {json.dumps(v)}" for k, v in study.items()]
    lines += ["", "[[agents]]", 'name = "agent"', f"source = {json.dumps(agent_source)}", "",
              "[rounds]", f"layouts = [{json.dumps(layout)}]", "survey = false", ""]
    path = folder / "study.toml"
    path.write_text("\n".join(lines))
    return path


PAPER_NET = dict(torso="cnn", obs="lossless", hidden=(64,), gru=64, activation="relu")


def untrained_population(folder: Path, layout: str, net: dict = PAPER_NET) -> Path:
    """A population of one member with a network (by default the paper's: CNN [32, 64, 32] + 64 + GRU 64) at its
    random initialisation: the inference cost of a real agent, without training one."""
    import jax
    import jax.numpy as jnp

    from gamma_coop.nets.policy import NetConfig, PolicyNet
    from gamma_coop.overcooked import Overcooked
    from gamma_coop.partners.population import Member, save_population
    env = Overcooked(layout)
    net = NetConfig(**net)
    obs = jnp.zeros((1, env.width, env.height, 26))
    params = PolicyNet(net).init(jax.random.PRNGKey(0), jnp.zeros((1, net.hidden_size)), obs, jnp.ones(1, bool))
    params = jax.tree.map(lambda p: p[None], params)
    member = Member("init", 0, "init", 0, 0.0)
    return save_population(folder / "untrained", method="untrained", layout=env.layout.name, dynamics=env.dynamics,
                           horizon=env.horizon, net=net, members=[member], params=params, config={})


def form_token(page: str) -> str:
    """The double-submit token of an enrolment form page (what its Begin button sends back)."""
    return re.search(r'name="csrf" value="([^"]+)"', page).group(1)


async def enrol(http, pid: str) -> str:
    """As a participant's browser: the enrolment form (GET /join), then Begin (its POST); the session token."""
    form = (await http.get("/join", params={"pid": pid})).text
    response = await http.post("/join", data={"pid": pid, "csrf": form_token(form)})
    return response.headers["location"].rsplit("/", 1)[-1]


async def scripted_participant(base_url: str, seed: int, key_rate_hz: float = 4.0, pid: str = "") -> dict:
    """Join, play the game pressing random keys, return what this client saw."""
    import httpx
    import websockets
    rng = random.Random(seed)
    async with httpx.AsyncClient(base_url=base_url) as http:
        token = await enrol(http, pid or f"bench{seed}")
    arrivals, errors, end = [], [], None
    async with websockets.connect(base_url.replace("http", "ws", 1) + f"/ws/{token}") as ws:
        async def press():
            while True:
                await asyncio.sleep(rng.expovariate(key_rate_hz))
                await ws.send(json.dumps({"type": "action", "action": rng.randrange(6)}))

        presser = asyncio.create_task(press())
        try:
            async for raw in ws:
                message = json.loads(raw)
                if message["type"] == "state":
                    arrivals.append(time.monotonic())
                elif message["type"] == "error":
                    errors.append(message["error"])
                elif message["type"] == "end":
                    end = message
                    break
        finally:
            presser.cancel()
    return {"token": token, "arrivals": arrivals, "errors": errors, "end": end}


HOSTILE_PID = "hostile"


async def _front_door_attacks(host: str, port: int, stop: asyncio.Event, seen: dict, slow: int = 100,
                              flood: int = 600) -> None:
    """What a server's front door is for, until `stop`: requests with 1 MB headers, one after another; `slow`
    connections that send a request line a byte every 0.5 s and never finish it (each reopened once the server
    closes it); and, every 2 s, `flood` connections opened 50 at a time (past the server's connection limit), held
    for 0.3 s."""
    async def closed_by_server(reader, within_s: float) -> bool:
        try:
            while await asyncio.wait_for(reader.read(65536), within_s):
                pass
            return True
        except asyncio.TimeoutError:
            return False
        except OSError:  # reset: closed by the server too
            return True

    async def huge_headers():
        while not stop.is_set():
            seen["huge_headers"] += 1
            try:
                reader, writer = await asyncio.open_connection(host, port)
                writer.write(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * (1 << 20) + b"\r\n\r\n")
                seen["huge_headers_refused"] += await closed_by_server(reader, 5.0)
                writer.close()
            except OSError:  # reset while sending: refused too
                seen["huge_headers_refused"] += 1
                await asyncio.sleep(0.1)

    async def slow_headers():
        while not stop.is_set():
            try:
                reader, writer = await asyncio.open_connection(host, port)
            except OSError:
                await asyncio.sleep(0.5)
                continue
            seen["slow_headers"] += 1
            with contextlib.suppress(OSError):
                for byte in b"GET /healthz HTTP/1.1\r\n" * 1000:
                    if stop.is_set() or reader.at_eof():
                        break
                    writer.write(bytes([byte]))
                    await writer.drain()
                    await asyncio.sleep(0.5)
                    if reader.at_eof() or await closed_by_server(reader, 0):
                        break
            seen["slow_headers_closed"] += not stop.is_set()
            writer.close()

    async def connection_flood():
        while not stop.is_set():
            opened = []
            for _ in range(flood // 50):  # 50 at a time, as fast as the attacker's loop lets it
                opened += await asyncio.gather(*[asyncio.open_connection(host, port) for _ in range(50)],
                                               return_exceptions=True)
                await asyncio.sleep(0.02)
            pairs = [o for o in opened if not isinstance(o, BaseException)]
            seen["flood_connections"] += len(opened)
            await asyncio.sleep(0.3)
            closed = await asyncio.gather(*[closed_by_server(reader, 0.05) for reader, _ in pairs])
            seen["flood_closed_on_arrival"] += sum(closed)
            for _, writer in pairs:
                writer.close()
            await asyncio.sleep(2.0)

    await asyncio.sleep(5.0)  # the participants have enrolled and are in their games: the attacks are beside them
    await asyncio.gather(huge_headers(), connection_flood(), *[slow_headers() for _ in range(slow)])


async def hostile_client(base_url: str, stop: asyncio.Event, sockets: int = 6, body_mb: int = 100) -> dict:
    """Beside the games until `stop`: POST bodies of `body_mb` MB with no Content-Length (chunked) to a route, one
    after another; as participant HOSTILE_PID, flood actions on `sockets` websockets at once (reopening each as the
    server closes it); and the front-door attacks (`_front_door_attacks`: huge and slow headers, a connection
    flood). Counts what the server did about it."""
    import httpx
    import websockets
    seen = {"posts": 0, "posts_cut_off": 0, "sockets_opened": 0, "sockets_refused": 0, "sockets_closed": 0,
            "messages": 0, "huge_headers": 0, "huge_headers_refused": 0, "slow_headers": 0, "slow_headers_closed": 0,
            "flood_connections": 0, "flood_closed_on_arrival": 0}

    async def chunks():
        block = b"x" * 65536
        for _ in range(body_mb * 16):
            yield block

    async def posts():
        async with httpx.AsyncClient(base_url=base_url, timeout=30) as http:
            while not stop.is_set():
                seen["posts"] += 1
                try:
                    r = await http.post("/api/s/bogus/submit", content=chunks(),
                                        headers={"Content-Type": "application/json"})
                    seen["posts_cut_off"] += r.status_code == 413
                except httpx.HTTPError:  # answered and closed while the body was still coming
                    seen["posts_cut_off"] += 1

    async with httpx.AsyncClient(base_url=base_url) as http:
        token = await enrol(http, HOSTILE_PID)
    url = base_url.replace("http", "ws", 1) + f"/ws/{token}"

    async def flood():
        while not stop.is_set():
            try:
                async with websockets.connect(url) as ws:
                    seen["sockets_opened"] += 1
                    while not stop.is_set():
                        await ws.send('{"type": "action", "action": 1}')
                        seen["messages"] += 1
                        if seen["messages"] % 50 == 0:
                            await asyncio.sleep(0)
            except (websockets.exceptions.InvalidStatus, websockets.exceptions.InvalidMessage, OSError):
                seen["sockets_refused"] += 1      # refused by the app, or closed at the front door (its limit)
                await asyncio.sleep(0.2)
            except websockets.exceptions.ConnectionClosed:
                seen["sockets_closed"] += 1

    host, port = base_url.split("//")[1].split(":")
    await asyncio.gather(posts(), *[flood() for _ in range(sockets)],
                         _front_door_attacks(host, int(port), stop, seen))
    return seen


@dataclasses.dataclass
class BenchResult:
    games: int
    tick_ms: int
    horizon: int
    complete: int
    steps_recorded: int
    lost_steps: int
    agent_late_steps: int
    tick_p50_ms: float
    tick_p99_ms: float
    tick_max_ms: float
    client_p50_ms: float
    client_p99_ms: float
    client_errors: int
    wall_s: float
    load_before: tuple
    load_after: tuple
    other_processes: list
    hostile: Optional[dict] = None    # what the hostile client sent and the server refused (None: none ran)


def busy_processes(limit: int = 5) -> list[str]:
    """What else is using the CPU (the machine is shared): the top processes by CPU share."""
    try:
        out = subprocess.run(["ps", "-eo", "pcpu,pid,args", "--sort=-pcpu"], capture_output=True, text=True,
                             timeout=5).stdout.splitlines()[1:limit + 1]
    except (OSError, subprocess.SubprocessError):
        return []
    return [" ".join(line.split())[:90] for line in out]


def run_bench(games: int = 20, layout: str = "cramped_room", tick_ms: int = 150, horizon: int = 400,
              agent: str = "untrained", folder: Optional[Path] = None, net: dict = PAPER_NET, hostile: bool = False,
              progress=lambda message: None) -> BenchResult:
    """`hostile`: one hostile client beside the games (see `hostile_client`); its own game is left out of the
    measures."""
    from gamma_coop.study.storage import COMPLETE, Database, GameRecord, Participant, StepRow
    from sqlalchemy import select
    folder = Path(folder or tempfile.mkdtemp(prefix="study-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    source = f"population:{untrained_population(folder, layout, net).name}" if agent == "untrained" else agent
    config = write_config(folder, layout, source, tick_ms, horizon)
    progress("starting the server (compiling the env and the agent)")
    load_before = os.getloadavg()
    with ServerProcess(config) as server:
        progress(f"{games} participants playing {horizon} steps at {tick_ms} ms")
        start = time.monotonic()

        async def everyone():
            stop = asyncio.Event()
            attack = asyncio.create_task(hostile_client(server.url, stop)) if hostile else None
            try:
                clients = await asyncio.gather(*[scripted_participant(server.url, i) for i in range(games)])
            finally:
                # Also when a participant fails: the attacks' loops end on `stop`, and cancelling them is not enough
                # (Python 3.11's wait_for can swallow a cancellation, and one such loop ran for 20 minutes).
                stop.set()
            return clients, (await attack if attack else None)

        clients, attacked = asyncio.run(everyone())
        wall = time.monotonic() - start
        load_after = os.getloadavg()
        others = busy_processes()
    db = Database(f"sqlite:///{folder / 'study.db'}")
    with db.session() as s:
        hostile_id = s.scalar(select(Participant.id).where(Participant.external_id == HOSTILE_PID))
        rows = s.scalars(select(GameRecord).where((GameRecord.participant0_id != hostile_id) |
                                                  GameRecord.participant0_id.is_(None))).all()
        intervals, recorded = [], 0
        for g in rows:
            at = np.array(s.scalars(select(StepRow.at_ms).where(StepRow.game_id == g.id).order_by(StepRow.t)).all())
            recorded += len(at)
            intervals.append(np.diff(at))
    db.close()
    intervals = np.concatenate(intervals) if intervals else np.zeros(0)
    client = np.concatenate([np.diff(c["arrivals"]) * 1e3 for c in clients])
    pct = lambda x, q: float(np.percentile(x, q)) if len(x) else float("nan")
    return BenchResult(
        games=games, tick_ms=tick_ms, horizon=horizon, complete=sum(g.status == COMPLETE for g in rows),
        steps_recorded=recorded, lost_steps=games * horizon - recorded,
        agent_late_steps=sum(g.agent_late_steps for g in rows), tick_p50_ms=pct(intervals, 50),
        tick_p99_ms=pct(intervals, 99), tick_max_ms=float(intervals.max()) if len(intervals) else float("nan"),
        client_p50_ms=pct(client, 50), client_p99_ms=pct(client, 99),
        client_errors=sum(len(c["errors"]) for c in clients), wall_s=wall, load_before=load_before,
        load_after=load_after, other_processes=others, hostile=attacked)
