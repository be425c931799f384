"""The study server's HTTP front door: the limits a production server sets before any request reaches the app.

uvicorn's own parser choice (httptools, when installed) has no limit on the size of a request line or of its
headers, and no server option bounds how long a client may take to send them. So the server runs uvicorn's h11
protocol with:

- request line + headers at most `max_header_kb` (h11's incomplete-event limit): larger gets 400 and is closed;
- the headers complete within `header_timeout_s` of the connection opening or of the previous response (slowloris:
  a connection that never finishes its headers is closed, so it cannot hold a file descriptor for long);
- at most `max_connections` open connections, websockets included: one past that is closed as it arrives, before
  it costs more than an accept;
- a request answered before its body was read (a refusal: too large, or a route that takes none) has its
  connection closed, instead of the server reading the rest of the body to discard it.

Behind a reverse proxy (nginx, Caddy), the proxy should add TLS, its own header and body limits and timeouts, a
per-address connection and request rate limit, and pass `Host` unchanged (the websocket Origin check compares to
it).
"""

from __future__ import annotations

import asyncio
import logging
import time

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

log = logging.getLogger("gamma_coop.study")


class _Refusals:
    """Connections closed at the limit, logged at most once per `every_s` (a flood writes a line, not a line each)."""

    def __init__(self, every_s: float = 5.0):
        self.every_s, self.count, self.logged_at = every_s, 0, -float("inf")

    def note(self, limit: int) -> None:
        self.count += 1
        now = time.monotonic()
        if now - self.logged_at >= self.every_s:
            log.warning("%d connections closed on arrival: %d were open already (the limit)", self.count, limit)
            self.count, self.logged_at = 0, now


def front_door_protocol(header_timeout_s: float, max_connections: int) -> type[H11Protocol]:
    """uvicorn's h11 protocol class, bounded as the module says."""
    refused = _Refusals()

    class FrontDoor(H11Protocol):
        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._header_timer = None
            if len(self.connections) > max_connections:
                refused.note(max_connections)
                transport.close()
                return
            self._await_headers()

        def _await_headers(self) -> None:
            self._stop_waiting()
            self._header_timer = self.loop.call_later(header_timeout_s, self._headers_too_slow)

        def _stop_waiting(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _headers_too_slow(self) -> None:
            self._header_timer = None
            if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
                self.transport.close()

        def handle_events(self) -> None:
            super().handle_events()
            if self.conn.their_state is not h11.IDLE:  # a whole request line and headers have arrived
                self._stop_waiting()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if self.transport.is_closing():
                return
            if self.conn.their_state is h11.SEND_BODY:  # answered without reading all of its body (a refusal):
                self.transport.close()                   # closed rather than reading the rest to discard it
            elif self.conn.their_state is h11.IDLE:
                self._await_headers()  # the next request on this kept-alive connection

        def connection_lost(self, exc) -> None:
            self._stop_waiting()
            super().connection_lost(exc)

    return FrontDoor


def uvicorn_config(app, host: str, port: int, study, **options):
    """The study server's uvicorn configuration: the front door above, and the websockets' size and pings."""
    import uvicorn
    return uvicorn.Config(app, host=host, port=port, log_level="warning",
                          http=front_door_protocol(study.header_timeout_s, study.max_connections),
                          h11_max_incomplete_event_size=study.max_header_kb * 1024,
                          ws_max_size=64 * 1024, ws_ping_interval=study.ping_interval_s,
                          ws_ping_timeout=study.ping_timeout_s, ws_per_message_deflate=False, **options)
