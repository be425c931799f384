"""The study server: a FastAPI app that owns every game.

Participants reach their session only through an unguessable token (`/s/TOKEN`); every POST also carries the
session's CSRF token. A game runs as one asyncio task per game on the server (see game.py); each browser holds
a websocket to it, whose messages are validated one by one (a bad one is answered with an error, counted, and
changes nothing). Admin endpoints need the admin token as a Bearer header.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import json
import logging
import re
import secrets
import tempfile
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Optional, Union

import jax
import numpy as np
from fastapi import FastAPI, Header, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from pydantic import BaseModel
from sqlalchemy import func, or_, select

from gamma_coop.overcooked.env import NUM_ACTIONS
from gamma_coop.study import protocol
from gamma_coop.study.agents import StudyAgent, is_human, load_agent
from gamma_coop.study.config import StudyConfig
from gamma_coop.study.game import AgentSeat, CompiledAgent, Engine, Game, engine_for
from gamma_coop.study.storage import (COMPLETE, INCOMPLETE, RUNNING, SKIPPED, Database, Game as GameRow,
                                      Participant, Recorder, state_to_json, Answer, _now)

log = logging.getLogger("gamma_coop.study")

MAX_MESSAGE_BYTES = 256
MAX_BODY_BYTES = 64 * 1024
_EXTERNAL_ID = re.compile(r"^[A-Za-z0-9_.-]{1,128}$")
STATIC = resources.files("gamma_coop.study") / "static"


class BadMessage(ValueError):
    pass


def parse_client_message(message: Union[str, bytes, None]) -> int:
    """The action of one websocket message `{"type": "action", "action": 0..5}`, or BadMessage saying why not."""
    if message is None:
        raise BadMessage("empty message")
    if len(message) > MAX_MESSAGE_BYTES:
        raise BadMessage(f"message too large ({len(message)} bytes; at most {MAX_MESSAGE_BYTES})")
    try:
        data = json.loads(message)
    except (ValueError, UnicodeDecodeError):
        raise BadMessage("not JSON") from None
    if not isinstance(data, dict) or data.get("type") != "action":
        raise BadMessage("unknown message type")
    action = data.get("action")
    if set(data) != {"type", "action"} or isinstance(action, bool) or not isinstance(action, int) \
            or not 0 <= action < NUM_ACTIONS:
        raise BadMessage(f"an action message is {{\"type\": \"action\", \"action\": 0..{NUM_ACTIONS - 1}}}")
    return action


class RateLimit:
    """A token bucket: `rate` messages a second on average, bursts of up to `rate`."""

    def __init__(self, rate: float, clock=time.monotonic):
        self.rate, self.clock = rate, clock
        self.tokens, self.last = rate, clock()

    def allow(self) -> bool:
        now = self.clock()
        self.tokens = min(self.rate, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens < 1:
            return False
        self.tokens -= 1
        return True


class Outbox:
    """Messages to one browser, in order; a newer state replaces an unsent one, so a slow client misses
    frames instead of stalling the game or growing a queue."""

    def __init__(self):
        self._items: list[dict] = []
        self._ready = asyncio.Event()

    def put(self, message: dict) -> None:
        if message["type"] in ("state", "error"):
            self._items = [m for m in self._items if m["type"] != message["type"]]
        self._items.append(message)
        self._ready.set()

    async def take(self) -> list[dict]:
        await self._ready.wait()
        self._ready.clear()
        items, self._items = self._items, []
        return items


@dataclass
class LiveGame:
    game: Game
    participants: list[Optional[int]]            # participant id per seat (None: the agent)
    partner_kind: str                            # "agent" | "human"
    countdown_s: float
    outboxes: dict[int, set] = field(default_factory=lambda: {0: set(), 1: set()})
    last_connected: float = field(default_factory=time.monotonic)
    task: Optional[asyncio.Task] = None

    def connected(self) -> bool:
        return any(self.outboxes[s] for s in self.game.human_seats)

    def broadcast(self, message: dict) -> None:
        for boxes in self.outboxes.values():
            for box in boxes:
                box.put(message)

    def state_message(self) -> dict:
        game = self.game
        return {"type": "state", **game.engine.encode(game.state), "score": game.score,
                "left_s": round((game.horizon - game.t) * game.tick_s, 2)}

    def start_message(self, seat: int) -> dict:
        game = self.game
        return {"type": "start", "layout": game.engine.layout_message(), "seat": seat, "horizon": game.horizon,
                "tick_ms": round(game.tick_s * 1e3), "countdown_s": self.countdown_s if game.t == 0 else 0,
                "partner": self.partner_kind, "state": self.state_message()}


@dataclass
class _Waiting:
    participant: Participant
    step: int
    joined: asyncio.Future


class Runtime:
    """Everything the app holds: config, database, loaded and compiled agents, the live games and the lobby."""

    def __init__(self, config: StudyConfig, admin_token: Optional[str] = None):
        self.config = config
        self.admin_token = admin_token or secrets.token_urlsafe(24)
        self.db = Database(config.database_url)
        self.recorder: Optional[Recorder] = None
        self.agents: dict[str, StudyAgent] = {}
        self.compiled: dict[tuple, CompiledAgent] = {}
        self.executor = concurrent.futures.ThreadPoolExecutor(max_workers=4, thread_name_prefix="study-agent")
        self.live: dict[int, LiveGame] = {}            # by participant id
        self.lobby: dict[str, _Waiting] = {}           # human-human rounds waiting for a partner, by layout
        self.tick_intervals_ms: collections.deque = collections.deque(maxlen=20_000)
        self.counts = collections.Counter()
        self.interrupted_games = 0

    # ---------------------------------------------------------------------------------------- set up
    def conditions(self) -> set[tuple[protocol.Condition, bool]]:
        """Every (condition, is practice) a game can be played in."""
        c = self.config
        layouts = [protocol.check_layout(layout) for layout in c.rounds.layouts]
        out = {(protocol.Condition(a, layout), False) for a in c.round_agents for layout in layouts}
        if c.practice:
            out.add((protocol.Condition(c.practice.agent, protocol.check_layout(c.practice.layout)), True))
        return out

    def prepare(self, progress=lambda message: None) -> None:
        """Load every agent, check it fits its layouts, and compile and run each agent's step and each env's step
        once, so that no game waits for a compilation."""
        c = self.config
        for spec in c.agents:
            if not is_human(spec.source):
                progress(f"loading agent {spec.name} ({spec.source})")
                self.agents[spec.name] = load_agent(spec.source, c.base_dir, c.agent_root_paths)
        for condition, practice in sorted(self.conditions(), key=lambda x: (x[0].layout, x[0].agent, x[1])):
            progress(f"compiling {condition.layout}" + ("" if is_human(c.agent(condition.agent).source)
                                                        else f" with {condition.agent}"))
            self.engine(condition, practice).warm_up()
            if condition.agent in self.agents:
                self.compiled_agent(condition, practice).warm_up()
        self.interrupted_games = self.db.mark_interrupted_games()

    def engine(self, condition: protocol.Condition, practice: bool) -> Engine:
        agent = self.agents.get(condition.agent)
        if agent is not None and agent.layout is not None and agent.layout != condition.layout:
            raise ValueError(f"agent {condition.agent!r} ({agent.source}) was trained on {agent.layout}, "
                             f"not {condition.layout}")
        horizon = self.config.study.horizon
        if practice:
            horizon = self.config.practice.horizon or horizon
        return engine_for(condition.layout, agent.dynamics if agent else None, horizon)

    def compiled_agent(self, condition: protocol.Condition, practice: bool) -> CompiledAgent:
        engine = self.engine(condition, practice)
        key = (condition.agent, id(engine))
        if key not in self.compiled:
            self.compiled[key] = CompiledAgent(self.agents[condition.agent], engine)
        return self.compiled[key]

    def start(self) -> None:
        self.recorder = Recorder(self.db)

    async def shutdown(self) -> None:
        for live in list(self.live.values()):
            live.game.stop()
        await asyncio.gather(*[live.task for live in self.live.values() if live.task], return_exceptions=True)
        for waiting in self.lobby.values():
            waiting.joined.cancel()
        if self.recorder:
            await asyncio.to_thread(self.recorder.close)
        self.executor.shutdown(wait=True)
        self.db.close()

    # ----------------------------------------------------------------------------------- participants
    def steps(self, participant: Participant) -> list[protocol.Step]:
        order = [protocol.Condition(agent, layout) for agent, layout in participant.order]
        return protocol.steps_for(self.config, order)

    def enroll(self, external_id: Optional[str] = None) -> Participant:
        with self.db.session.begin() as s:
            p = Participant(token=secrets.token_urlsafe(32), csrf=secrets.token_urlsafe(32), external_id=external_id,
                            order=[], completion_code=self.config.study.completion_code
                            or secrets.token_hex(4).upper())
            s.add(p)
            s.flush()  # the id gives the enrolment number, hence the counterbalanced order
            p.order = [[c.agent, c.layout] for c in protocol.conditions_for(self.config, p.id - 1)]
        return p

    def participant(self, token: str) -> Optional[Participant]:
        if not token or len(token) > 64:
            return None
        with self.db.session() as s:
            return s.scalar(select(Participant).where(Participant.token == token))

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
                        text="You have finished the study. Your completion code is below.")
        return page

    def submit(self, token: str, csrf: Optional[str], index: int, answers: dict) -> dict:
        with self.db.session.begin() as s:
            p = s.scalar(select(Participant).where(Participant.token == token).with_for_update())
            if p is None:
                raise HTTPException(404, "unknown session")
            if not csrf or not secrets.compare_digest(csrf, p.csrf):
                raise HTTPException(403, "missing or wrong CSRF token")
            if index != p.step:
                raise HTTPException(409, "this page was already submitted; reload to continue")
            steps = self.steps(p)
            step = steps[p.step]
            if step.is_game or step.kind == "done":
                raise HTTPException(409, f"the current page is a {step.kind}, not a form")
            try:
                values = protocol.validate_answers(step, answers)
            except protocol.AnswerError as err:
                raise HTTPException(422, str(err)) from None
            game_id = None
            if step.kind == "survey":  # the game it rates: the participant's last completed one
                game_id = s.scalar(select(GameRow.id).where(
                    or_(GameRow.participant0_id == p.id, GameRow.participant1_id == p.id), GameRow.status == COMPLETE)
                    .order_by(GameRow.started_at.desc()).limit(1))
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

    # -------------------------------------------------------------------------------------------- games
    async def attach(self, participant: Participant, outbox: Outbox) -> tuple[LiveGame, int]:
        """The participant's live game and seat, joined or started (a human-human round waits for a partner)."""
        live = self.live.get(participant.id)
        if live is None:
            step = self.steps(participant)[participant.step]
            if not step.is_game:
                raise BadMessage(f"the current page is a {step.kind}, not a game")
            if is_human(self.config.agent(step.condition.agent).source):
                live = await self._pair(participant, step, outbox)
            else:
                live = self._start_game(step, [participant, None], [participant.step])
        seat = live.participants.index(participant.id)
        live.outboxes[seat].add(outbox)
        outbox.put(live.start_message(seat))
        return live, seat

    async def attach_or_refuse(self, participant: Participant, outbox: Outbox) -> Optional[tuple[LiveGame, int]]:
        """`attach`, or None after telling the browser why there is no game for it."""
        try:
            return await self.attach(participant, outbox)
        except BadMessage as err:
            outbox.put({"type": "error", "error": str(err)})
            outbox.put({"type": "end", "status": "refused", "score": 0.0})
            return None

    async def _pair(self, participant: Participant, step: protocol.Step, outbox: Outbox) -> LiveGame:
        layout = step.condition.layout
        waiting = self.lobby.get(layout)
        if waiting is not None and waiting.participant.id != participant.id and not waiting.joined.done():
            del self.lobby[layout]
            live = self._start_game(step, [waiting.participant, participant], [waiting.step, participant.step])
            waiting.joined.set_result(live)
            return live
        mine = _Waiting(participant, participant.step, asyncio.get_running_loop().create_future())
        self.lobby[layout] = mine
        outbox.put({"type": "wait"})
        try:
            return await asyncio.wait_for(asyncio.shield(mine.joined), self.config.study.pair_timeout_s)
        except asyncio.TimeoutError:
            await self._skip_round(participant, step)
            raise BadMessage("no partner arrived in time; this round is skipped") from None
        finally:
            if self.lobby.get(layout) is mine:
                del self.lobby[layout]

    async def _skip_round(self, participant: Participant, step: protocol.Step) -> None:
        """A human-human round without a partner: recorded as skipped, and its survey skipped too."""
        row = self._game_row(step, participant.step, [participant, None], self.engine(step.condition, False),
                             agent_seat=None)
        self.recorder.add_game(row)
        jump = 2 if self.config.rounds.survey else 1
        done = self.recorder.finish_game(row.id, SKIPPED, 0.0, advance=[(participant.id, participant.step,
                                                                          participant.step + jump)])
        await asyncio.wrap_future(done)
        self.counts["skipped"] += 1

    def _game_row(self, step, step_index, seats, engine, agent_seat) -> GameRow:
        agent = step.condition.agent
        return GameRow(id=secrets.token_hex(8), participant0_id=seats[0].id if seats[0] else None,
                       participant1_id=seats[1].id if seats[1] else None,
                       kind="practice" if step.kind == "practice" else "game", round=step.round, step=step_index,
                       layout=engine.env.layout.name, dynamics=engine.env.dynamics, horizon=engine.env.horizon,
                       tick_ms=self.config.study.tick_ms, agent=None if agent_seat is None else agent,
                       agent_source=None if agent_seat is None else self.config.agent(agent).source,
                       agent_seat=agent_seat, start_state=state_to_json(engine.env.initial_state()),
                       status=RUNNING)

    def _start_game(self, step: protocol.Step, seats: list, steps: list[int]) -> LiveGame:
        """A new game. `seats`: the human participants (None: the agent, whose seat is chosen here); `steps`: the
        protocol step each human plays it for."""
        c = self.config
        practice = step.kind == "practice"
        engine = self.engine(step.condition, practice)
        human = seats[0]
        agent_seat = None
        if None in seats:
            number = human.id - 1
            human_seat = c.study.human_seat if c.study.human_seat != "alternate" else (number + (step.round or 0)) % 2
            agent_seat = 1 - human_seat
            seats = [human, None] if human_seat == 0 else [None, human]
        row = self._game_row(step, steps[0], seats, engine, agent_seat)
        agent_seats: list[Optional[AgentSeat]] = [None, None]
        if agent_seat is not None:
            agent = self.agents[step.condition.agent]
            rng = np.random.default_rng([c.study.seed, human.id, steps[0], self.counts["games"]])
            identity = int(rng.integers(len(agent.identities)))
            row.agent_identity = agent.identities[identity]
            agent_seats[agent_seat] = AgentSeat(self.compiled_agent(step.condition, practice), identity, agent_seat,
                                                jax.random.PRNGKey(int(rng.integers(2 ** 31))), self.executor)
        self.counts["games"] += 1
        self.recorder.add_game(row)
        game = Game(row.id, engine, agent_seats, engine.env.initial_state(), c.study.tick_ms / 1e3,
                    on_step=self._record_step)
        participants = [p.id if p else None for p in seats]
        live = LiveGame(game, participants, "agent" if agent_seat is not None else "human", c.study.countdown_s)
        humans = [(pid, s) for pid, s in zip([p for p in participants if p is not None], steps)]
        for pid, _ in humans:
            self.live[pid] = live
        live.task = asyncio.get_running_loop().create_task(self._play(live, humans))
        return live

    def _record_step(self, game: Game, actions: tuple[int, int], reward: float) -> None:
        at_ms = (game.tick_times[-1] - game.tick_times[0]) * 1e3
        self.recorder.add_step(game.id, game.t - 1, actions, reward, at_ms)
        if len(game.tick_times) > 1:
            self.tick_intervals_ms.append((game.tick_times[-1] - game.tick_times[-2]) * 1e3)

    async def _play(self, live: LiveGame, humans: list[tuple[int, int]]) -> None:
        game, abandon_after = live.game, self.config.study.abandon_after_s
        status = INCOMPLETE
        try:
            await self._wait_countdown(live)
            await game.run(after_tick=lambda g: self._after_tick(live, abandon_after))
            status = COMPLETE if game.done else INCOMPLETE
        finally:
            advance = [(pid, step, step + 1) for pid, step in humans] if status == COMPLETE else []
            done = self.recorder.finish_game(game.id, status, game.score, game.agent_late_steps,
                                             game.rejected_messages, advance)
            try:
                await asyncio.wrap_future(done)
            finally:
                for pid, _ in humans:
                    if self.live.get(pid) is live:
                        del self.live[pid]
                self.counts[status] += 1
                self.counts["agent_late_steps"] += game.agent_late_steps
                live.broadcast({"type": "end", "status": status, "score": game.score})

    async def _wait_countdown(self, live: LiveGame) -> None:
        end = time.monotonic() + live.countdown_s
        while time.monotonic() < end and not live.game.stopped:
            await asyncio.sleep(min(0.05, max(0.0, end - time.monotonic())))
            self._check_abandoned(live, self.config.study.abandon_after_s)

    def _after_tick(self, live: LiveGame, abandon_after: float) -> None:
        live.broadcast(live.state_message())
        self._check_abandoned(live, abandon_after)

    @staticmethod
    def _check_abandoned(live: LiveGame, abandon_after: float) -> None:
        now = time.monotonic()
        if live.connected():
            live.last_connected = now
        elif now - live.last_connected > abandon_after:
            live.game.stop()

    def reject(self, live: Optional[LiveGame], outbox: Outbox, reason: str) -> None:
        self.counts["rejected_messages"] += 1
        if live is not None:
            live.game.rejected_messages += 1
        outbox.put({"type": "error", "error": reason})

    def status_line(self) -> str:
        intervals = np.asarray(self.tick_intervals_ms)
        ticks = (f"tick p50 {np.percentile(intervals, 50):.1f} ms, p99 {np.percentile(intervals, 99):.1f} ms"
                 if len(intervals) else "no ticks yet")
        c = self.counts
        recorder = self.recorder
        writes = (f"; steps written {recorder.steps_written}" + (f", DATABASE WRITE ERRORS {recorder.write_errors}"
                                                                 if recorder.write_errors else "")) if recorder else ""
        return (f"live games {len({id(g) for g in self.live.values()})}, waiting {len(self.lobby)}; "
                f"complete {c[COMPLETE]}, incomplete {c[INCOMPLETE]}, skipped {c['skipped']}; {ticks}; "
                f"agent late steps {c['agent_late_steps']}; rejected messages {c['rejected_messages']}{writes}")


class SubmitBody(BaseModel):
    step: int
    answers: dict[str, Union[bool, int, str, None]] = {}


def create_app(runtime: Runtime) -> FastAPI:
    @contextlib.asynccontextmanager
    async def lifespan(app):
        runtime.start()
        yield
        await runtime.shutdown()

    app = FastAPI(title=runtime.config.study.title, lifespan=lifespan, docs_url=None, redoc_url=None,
                  openapi_url=None)

    @app.middleware("http")
    async def bounded_bodies(request: Request, call_next):
        if int(request.headers.get("content-length") or 0) > MAX_BODY_BYTES:
            return JSONResponse({"detail": "request too large"}, status_code=413)
        response = await call_next(request)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"  # session tokens are in the URL
        return response

    def static_page(name: str) -> HTMLResponse:
        return HTMLResponse((STATIC / name).read_text())

    def require_participant(token: str) -> Participant:
        p = runtime.participant(token)
        if p is None:
            raise HTTPException(404, "unknown session")
        return p

    def require_admin(authorization: Optional[str]) -> None:
        given = (authorization or "").removeprefix("Bearer ").strip()
        if not given or not secrets.compare_digest(given, runtime.admin_token):
            raise HTTPException(401, "admin token missing or wrong")

    @app.get("/healthz")
    def healthz():
        return {"ok": True, "live_games": len(runtime.live)}

    @app.get("/")
    def landing():
        return static_page("landing.html")

    @app.get("/join")
    def join(pid: Optional[str] = None):
        if not runtime.config.study.open_enrollment:
            raise HTTPException(403, "this study takes participants by invitation only")
        if pid is not None and not _EXTERNAL_ID.match(pid):
            raise HTTPException(422, "pid: 1-128 letters, digits, '_', '-', '.'")
        return RedirectResponse(f"/s/{runtime.enroll(pid).token}", status_code=303)

    @app.get("/s/{token}")
    def session_page(token: str):
        require_participant(token)
        return static_page("index.html")

    @app.get("/api/s/{token}")
    def session_state(token: str):
        return runtime.page(require_participant(token))

    @app.post("/api/s/{token}/submit")
    def submit(token: str, body: SubmitBody, x_csrf_token: Optional[str] = Header(None)):
        return runtime.submit(token, x_csrf_token, body.step, body.answers)

    @app.get("/static/{name}")
    def static_file(name: str):
        if name not in {"app.js", "style.css", "admin.js"}:  # a fixed set: no path ever reaches the filesystem
            raise HTTPException(404, "not found")
        media = "text/javascript" if name.endswith(".js") else "text/css"
        return Response((STATIC / name).read_text(), media_type=media)

    @app.websocket("/ws/{token}")
    async def game_socket(ws: WebSocket, token: str):
        participant = await asyncio.to_thread(runtime.participant, token)
        if participant is None:
            await ws.close(code=4403, reason="unknown session")
            return
        await ws.accept()
        outbox = Outbox()
        limit = RateLimit(runtime.config.study.max_messages_per_s)
        attach = asyncio.create_task(runtime.attach_or_refuse(participant, outbox))
        sender = asyncio.create_task(_send_loop(ws, outbox))
        try:
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                live, seat = (attach.result() if attach.done() else None) or (None, None)
                if not limit.allow():
                    runtime.reject(live, outbox, "too many messages")
                    continue
                try:
                    action = parse_client_message(message.get("text") or message.get("bytes"))
                except BadMessage as err:
                    runtime.reject(live, outbox, str(err))
                    continue
                if live is not None:
                    live.game.press(seat, action)
        except WebSocketDisconnect:
            pass
        finally:
            if not attach.done():
                attach.cancel()
            elif attach.result() is not None:
                live, seat = attach.result()
                live.outboxes[seat].discard(outbox)
            sender.cancel()

    async def _send_loop(ws: WebSocket, outbox: Outbox):
        with contextlib.suppress(Exception):
            while True:
                for message in await outbox.take():
                    await ws.send_text(json.dumps(message))

    @app.get("/admin")
    def admin_page():
        return static_page("admin.html")

    @app.get("/api/admin/summary")
    def admin_summary(authorization: Optional[str] = Header(None)):
        require_admin(authorization)
        with runtime.db.session() as s:
            participants = s.scalar(select(func.count()).select_from(Participant))
            finished = s.scalar(select(func.count()).select_from(Participant).where(Participant.finished_at.is_not(None)))
            games = dict(s.execute(select(GameRow.status, func.count()).group_by(GameRow.status)).all())
            by_agent = [list(r) for r in s.execute(
                select(GameRow.agent, GameRow.layout, func.count(), func.avg(GameRow.score))
                .where(GameRow.status == COMPLETE, GameRow.kind == "game").group_by(GameRow.agent, GameRow.layout))]
        return {"participants": participants, "finished": finished, "games": games, "by_agent": by_agent,
                "status": runtime.status_line()}

    @app.post("/api/admin/invite")
    def admin_invite(request: Request, authorization: Optional[str] = Header(None), pid: Optional[str] = None):
        require_admin(authorization)
        if pid is not None and not _EXTERNAL_ID.match(pid):
            raise HTTPException(422, "pid: 1-128 letters, digits, '_', '-', '.'")
        p = runtime.enroll(pid)
        return {"url": str(request.base_url).rstrip("/") + f"/s/{p.token}"}

    @app.get("/api/admin/export")
    def admin_export(authorization: Optional[str] = Header(None)):
        require_admin(authorization)
        from gamma_coop.study.export import NoGamesError, export_games
        path = Path(tempfile.mkdtemp(prefix="study-export-")) / "study_games.npz"
        try:
            export_games(runtime.db, path)
        except NoGamesError as err:
            raise HTTPException(404, str(err)) from None
        return FileResponse(path, filename="study_games.npz", media_type="application/octet-stream")

    app.state.runtime = runtime
    return app
