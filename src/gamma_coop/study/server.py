"""The study server: a FastAPI app that owns every game.

Participants reach their session only through an unguessable token (`/s/TOKEN`); every POST also carries the
session's CSRF token. A game runs as one asyncio task per game on the server (see games.py and game.py); each
browser holds a websocket to it (`web.sockets`). Admin endpoints need the admin token as a Bearer header
(`web.admin`). The routes live in `gamma_coop.study.web`; this module holds the Runtime they serve and composes
the app: its lifespan, the headers every answer carries, and the error handlers.

The study's own refusals (errors.StudyError: an unknown session, a wrong CSRF token, a stale form, ...) become
HTTP answers here, in one place: their status and their message as the detail.
"""

from __future__ import annotations

import contextlib
import logging
import secrets
from typing import Optional

from fastapi import FastAPI, HTTPException, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import PlainTextResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from gamma_coop.study.config import StudyConfig
from gamma_coop.study.errors import StudyError
from gamma_coop.study.games import Games, LiveGame
from gamma_coop.study.participants import Participants
from gamma_coop.study.pool import AgentPool
from gamma_coop.study.storage import Database, Participant
from gamma_coop.study.web import admin, pages, sockets

log = logging.getLogger("gamma_coop.study")

MAX_BODY_BYTES = 64 * 1024
CONTENT_SECURITY_POLICY = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                           "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'")
BODYLESS_POSTS = {"/api/admin/invite"}  # POST routes whose input is the query string only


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


def _carries_body(request: Request) -> bool:
    return request.headers.get("content-length", "0") not in ("", "0") or "transfer-encoding" in request.headers


def create_app(runtime: Runtime) -> FastAPI:
    @contextlib.asynccontextmanager
    async def lifespan(app):
        runtime.start()
        yield
        await runtime.shutdown()

    # max_body_size counts a body's bytes as they stream in, whether or not it declares a Content-Length (a
    # chunked one does not): past the limit the request is answered 413 and nothing more is read or parsed
    app = FastAPI(title=runtime.config.study.title, lifespan=lifespan, docs_url=None, redoc_url=None,
                  openapi_url=None, max_body_size=MAX_BODY_BYTES)
    app.state.runtime, app.state.sockets = runtime, sockets.SocketGate()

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

    for part in (pages, sockets, admin):
        app.include_router(part.router)
    return app
