"""The study server: a FastAPI app that owns every game.

Participants reach their session only through an unguessable token (`/s/TOKEN`); every POST also carries the
session's CSRF token. A game runs as one asyncio task per game on the server (see games.py and game.py); each
browser holds a websocket to it, whose messages are validated one by one (a bad one is answered with an error,
counted, and changes nothing). Admin endpoints need the admin token as a Bearer header.

The study's own refusals (errors.StudyError: an unknown session, a wrong CSRF token, a stale form, ...) become
HTTP answers here, in one place: their status and their message as the detail.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import html
import json
import logging
import secrets
import shutil
import tempfile
import time
from importlib import resources
from pathlib import Path
from typing import Optional, Union
from urllib.parse import parse_qs, urlsplit

from fastapi import FastAPI, Header, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import FileResponse, HTMLResponse, PlainTextResponse, RedirectResponse, Response
from pydantic import BaseModel
from sqlalchemy import func, select
from starlette.background import BackgroundTask
from starlette.exceptions import HTTPException as StarletteHTTPException

from gamma_coop.study.config import StudyConfig
from gamma_coop.study.errors import StudyError
from gamma_coop.study.games import STUDY_FULL, Games, LiveGame
from gamma_coop.study.messages import BadMessage, Outbox, RateLimit, parse_client_message
from gamma_coop.study.participants import Participants
from gamma_coop.study.pool import AgentPool
from gamma_coop.study.storage import COMPLETE, Database, GameRecord, Participant

log = logging.getLogger("gamma_coop.study")

MAX_BODY_BYTES = 64 * 1024
CONTENT_SECURITY_POLICY = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                           "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'")
BODYLESS_POSTS = {"/api/admin/invite"}  # POST routes whose input is the query string only
JOIN_COOKIE = "gamma_join"  # the enrolment form's double-submit token
FLOOD_MESSAGES = 200    # messages refused in a row by the rate limit, after which a socket is closed
FLOOD_COOLDOWN_SHARE = 0.5  # ... and its session may not open another one for this share of the abandon limit
#                             (no reconnect storm, and the page is back before its round is abandoned)
SLOW_DOWN = 4430        # the close code of a flood and of a reconnect while cooling down: the page retries later
REFUSED = 4429          # too many sockets for the session: the page does not retry
COOLING_DOWN = "too many messages; reconnecting shortly"
STATIC = resources.files("gamma_coop.study") / "static"


class Runtime:
    """Everything the app holds: config, admin token and database, and its parts: the loaded and compiled agents
    (`pool`), the participants (enrolment, pages, forms) and the games (live games and the lobby)."""

    def __init__(self, config: StudyConfig, admin_token: Optional[str] = None):
        self.config = config
        self.admin_token = admin_token or secrets.token_urlsafe(24)
        self.db = Database(config.database_url)
        self.pool = AgentPool(config)
        self.participants = Participants(config, self.db)
        self.games = Games(config, self.db, self.pool)
        self.interrupted_games = 0

    @property
    def live(self) -> dict[int, LiveGame]:
        """The live games, by participant id."""
        return self.games.live

    def prepare(self, progress=lambda message: None) -> None:
        """Load every agent, check it fits its layouts, and compile and run each agent's step and each env's step
        once, so that no game waits for a compilation; then mark games an earlier server left running incomplete."""
        self.pool.prepare(progress)
        self.interrupted_games = self.db.mark_interrupted_games()

    def enroll(self, external_id: Optional[str] = None) -> Participant:
        return self.participants.enroll(external_id)

    def start(self) -> None:
        self.games.start()

    async def shutdown(self) -> None:
        await self.games.shutdown()
        self.db.close()

    def status_line(self) -> str:
        return self.games.status_line()


class SubmitBody(BaseModel):
    step: int
    answers: dict[str, Union[bool, int, str, None]] = {}


def _carries_body(request: Request) -> bool:
    return request.headers.get("content-length", "0") not in ("", "0") or "transfer-encoding" in request.headers


def same_origin(headers, opaque_ok: bool = False) -> bool:
    """A browser names the page that opened a request (Origin): it must be one of ours, served at this Host.
    Clients that send no Origin are not browsers, which a page of another site could steer. `opaque_ok`: an
    Origin of "null" is let through to the checks after it (our pages' no-referrer policy makes a browser send
    "null" with their form POSTs)."""
    origin = headers.get("origin")
    return origin is None or (opaque_ok and origin == "null") or urlsplit(origin).netloc == headers.get("host")


def create_app(runtime: Runtime) -> FastAPI:
    participants, games = runtime.participants, runtime.games

    @contextlib.asynccontextmanager
    async def lifespan(app):
        runtime.start()
        yield
        await runtime.shutdown()

    # max_body_size counts a body's bytes as they stream in, whether or not it declares a Content-Length (a
    # chunked one does not): past the limit the request is answered 413 and nothing more is read or parsed
    app = FastAPI(title=runtime.config.study.title, lifespan=lifespan, docs_url=None, redoc_url=None,
                  openapi_url=None, max_body_size=MAX_BODY_BYTES)

    @app.exception_handler(StudyError)
    async def refused(request: Request, err: StudyError):
        return await http_exception_handler(request, HTTPException(err.status, str(err)))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, err: StarletteHTTPException):
        response = await http_exception_handler(request, err)
        if err.status_code == 413:  # close the connection: the rest of the body is then never read
            response.headers["Connection"] = "close"
        return response

    @app.middleware("http")
    async def safe_headers(request: Request, call_next):
        if _carries_body(request) and (request.method in ("GET", "HEAD") or request.url.path in BODYLESS_POSTS):
            # a route that reads no body would otherwise have the server read and discard it after answering
            response = PlainTextResponse("this request takes no body", status_code=413,
                                         headers={"Connection": "close"})
        else:
            response = await call_next(request)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"  # session tokens are in the URL
        # the pages load only their own scripts and styles: an injected <script> or inline handler does not run,
        # and no other site may frame a page to click through it for a participant
        response.headers["Content-Security-Policy"] = CONTENT_SECURITY_POLICY
        response.headers["X-Frame-Options"] = "DENY"  # frame-ancestors for browsers without CSP 2
        return response

    def static_page(name: str) -> HTMLResponse:
        return HTMLResponse((STATIC / name).read_text())

    def require_admin(authorization: Optional[str]) -> None:
        given = (authorization or "").removeprefix("Bearer ").strip()
        if not given or not secrets.compare_digest(given.encode(), runtime.admin_token.encode()):  # bytes: any text
            raise HTTPException(401, "admin token missing or wrong")

    @app.get("/healthz")
    def healthz():
        return {"ok": True, "live_games": len(runtime.live)}

    @app.get("/")
    @app.get("/join")
    def join_page(pid: Optional[str] = None):
        """The landing page and its enrolment form (a panel's link: /join?pid=ID). A GET enrols nobody: an <img>, a
        link preview or a prefetch creates no participant. The form carries a token that must come back with the POST beside the same token in a SameSite cookie,
        which a page of another site cannot read or send (a double-submit token)."""
        participants.check_join(pid)
        csrf = secrets.token_urlsafe(24)
        title = html.escape(runtime.config.study.title)
        page = (STATIC / "landing.html").read_text().replace("Overcooked study", title)
        response = HTMLResponse(page.replace("{{pid}}", html.escape(pid or "")).replace("{{csrf}}", csrf))
        response.set_cookie(JOIN_COOKIE, csrf, max_age=3600, path="/join", httponly=True, samesite="strict")
        return response

    @app.post("/join")
    async def join(request: Request):
        form = parse_qs((await request.body()).decode("utf-8", "replace"), max_num_fields=4)
        csrf, cookie = form.get("csrf", [""])[0], request.cookies.get(JOIN_COOKIE, "")
        if games.full():
            raise HTTPException(503, STUDY_FULL)
        forged = not csrf or not secrets.compare_digest(csrf.encode(), cookie.encode())
        if forged or not same_origin(request.headers, opaque_ok=True):
            raise HTTPException(403, "this form did not come from the study's own page: open the study's link again")
        return RedirectResponse(f"/s/{participants.join(form.get('pid', [''])[0] or None).token}", status_code=303)

    @app.get("/s/{token}")
    def session_page(token: str):
        participants.require(token)
        return static_page("index.html")

    @app.get("/api/s/{token}")
    def session_state(token: str):
        return participants.page(participants.require(token))

    @app.post("/api/s/{token}/submit")
    def submit(token: str, body: SubmitBody, x_csrf_token: Optional[str] = Header(None)):
        return participants.submit(token, x_csrf_token, body.step, body.answers)

    @app.get("/static/{name}")
    def static_file(name: str):
        if name not in {"app.js", "style.css", "admin.js"}:  # a fixed set: no path ever reaches the filesystem
            raise HTTPException(404, "not found")
        media = "text/javascript" if name.endswith(".js") else "text/css"
        return Response((STATIC / name).read_text(), media_type=media)

    # one session's open sockets and its one message budget, shared by all of them: more tabs or sockets give
    # neither more messages nor more of the server's time
    sockets: collections.Counter = collections.Counter()
    rates: dict[int, RateLimit] = {}
    flooded_until: dict[str, float] = {}  # token -> when a session closed for flooding may connect again

    def cooling_down(token: str) -> bool:
        return time.monotonic() < flooded_until.get(token, 0.0)

    @app.websocket("/ws/{token}")
    async def game_socket(ws: WebSocket, token: str):
        if not same_origin(ws.headers):  # a page of another site opening a participant's socket
            await ws.close(code=4403, reason="cross-origin socket refused")
            return
        if cooling_down(token):  # refused before any other work
            await ws.close(code=SLOW_DOWN, reason=COOLING_DOWN)
            return
        participant = await asyncio.to_thread(participants.get, token)
        if participant is None:
            await ws.close(code=4403, reason="unknown session")
            return
        study = runtime.config.study
        # asked again, with no await until the count goes up: another socket of this session may have been closed
        # for flooding during the lookup, freeing its place
        if cooling_down(token):
            await ws.close(code=SLOW_DOWN, reason=COOLING_DOWN)
            return
        if sockets[participant.id] >= study.max_sockets_per_session:
            await ws.close(code=REFUSED, reason="too many connections for this session")
            return
        sockets[participant.id] += 1
        try:
            await _serve_socket(ws, participant, rates.setdefault(participant.id, RateLimit(study.max_messages_per_s)),
                                token)
        finally:
            sockets[participant.id] -= 1
            if not sockets[participant.id]:
                del sockets[participant.id], rates[participant.id]

    async def _serve_socket(ws: WebSocket, participant: Participant, limit: RateLimit, token: str):
        await ws.accept()
        outbox = Outbox()
        attach = asyncio.create_task(games.attach_or_refuse(participant, outbox))
        sender = asyncio.create_task(_send_loop(ws, outbox))
        refused_in_a_row = 0
        try:
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                live, seat = (attach.result() if attach.done() else None) or (None, None)
                if not limit.allow():
                    refused_in_a_row += 1
                    if refused_in_a_row > FLOOD_MESSAGES:  # no browser does this: stop reading it
                        now = time.monotonic()
                        for expired in [t for t, until in flooded_until.items() if until < now]:
                            del flooded_until[expired]
                        flooded_until[token] = now + FLOOD_COOLDOWN_SHARE * runtime.config.study.abandon_after_s
                        await ws.close(code=SLOW_DOWN, reason=COOLING_DOWN)
                        break
                    if refused_in_a_row == 1:  # told once per burst, not once per message
                        games.reject(live, outbox, "too many messages")
                    else:
                        games.count_rejected(live)
                    continue
                refused_in_a_row = 0
                try:
                    action = parse_client_message(message.get("text") or message.get("bytes"))
                except BadMessage as err:
                    games.reject(live, outbox, str(err))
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
            participant_count = s.scalar(select(func.count()).select_from(Participant))
            finished = s.scalar(select(func.count()).select_from(Participant)
                                .where(Participant.finished_at.is_not(None)))
            by_status = dict(s.execute(select(GameRecord.status, func.count()).group_by(GameRecord.status)).all())
            by_agent = [list(r) for r in s.execute(
                select(GameRecord.agent, GameRecord.layout, func.count(), func.avg(GameRecord.score))
                .where(GameRecord.status == COMPLETE, GameRecord.kind == "game")
                .group_by(GameRecord.agent, GameRecord.layout))]
        return {"participants": participant_count, "finished": finished, "games": by_status, "by_agent": by_agent,
                "status": runtime.status_line()}

    @app.post("/api/admin/invite")
    def admin_invite(request: Request, authorization: Optional[str] = Header(None), pid: Optional[str] = None):
        require_admin(authorization)
        p = participants.invite(pid)
        return {"url": str(request.base_url).rstrip("/") + f"/s/{p.token}"}

    @app.get("/api/admin/export")
    def admin_export(authorization: Optional[str] = Header(None)):
        require_admin(authorization)
        from gamma_coop.study.export import export_games   # its NoGamesError is a StudyError: a 404
        folder = Path(tempfile.mkdtemp(prefix="study-export-"))
        try:
            export = export_games(runtime.db, folder / "study_games.npz")
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        # the games left out (damaged: steps missing) are named in the file's header too
        return FileResponse(folder / "study_games.npz", filename="study_games.npz",
                            media_type="application/octet-stream",
                            headers={"X-Games": str(export.games), "X-Damaged-Games-Left-Out": str(len(export.damaged))},
                            background=BackgroundTask(shutil.rmtree, folder, ignore_errors=True))  # once sent

    app.state.runtime = runtime
    return app
