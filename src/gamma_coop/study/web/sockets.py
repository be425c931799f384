"""The game socket: one websocket per browser tab to its session's live game. Messages are validated one by one
(a bad one is answered with an error, counted, and changes nothing). A session's sockets share one message
budget; a socket that floods past it is closed and its session cools down before it may connect again."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import time

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from gamma_coop.study.messages import BadMessage, Outbox, RateLimit, parse_client_message
from gamma_coop.study.storage import Participant
from gamma_coop.study.web.shared import runtime_of, same_origin

FLOOD_MESSAGES = 200    # messages refused in a row by the rate limit, after which a socket is closed
FLOOD_COOLDOWN_SHARE = 0.5  # ... and its session may not open another one for this share of the abandon limit
#                             (no reconnect storm, and the page is back before its round is abandoned)
SLOW_DOWN = 4430        # the close code of a flood and of a reconnect while cooling down: the page retries later
REFUSED = 4429          # too many sockets for the session: the page does not retry
COOLING_DOWN = "too many messages; reconnecting shortly"
router = APIRouter()


class SocketGate:
    """Per session: its open sockets, its one message budget (shared by all of them: more tabs or sockets give
    neither more messages nor more of the server's time), and until when it cools down after a flood."""

    def __init__(self):
        self.sockets: collections.Counter = collections.Counter()
        self.rates: dict[int, RateLimit] = {}
        self.flooded_until: dict[str, float] = {}  # token -> when a session closed for flooding may connect again

    def cooling_down(self, token: str) -> bool:
        return time.monotonic() < self.flooded_until.get(token, 0.0)

    def flooded(self, token: str, cooldown_s: float) -> None:
        now = time.monotonic()
        for expired in [t for t, until in self.flooded_until.items() if until < now]:
            del self.flooded_until[expired]
        self.flooded_until[token] = now + cooldown_s

    @contextlib.contextmanager
    def opened(self, participant: Participant, messages_per_s: float):
        """One more socket of the session while it is open: yields the session's rate limit."""
        self.sockets[participant.id] += 1
        try:
            yield self.rates.setdefault(participant.id, RateLimit(messages_per_s))
        finally:
            self.sockets[participant.id] -= 1
            if not self.sockets[participant.id]:
                del self.sockets[participant.id], self.rates[participant.id]


@router.websocket("/ws/{token}")
async def game_socket(ws: WebSocket, token: str):
    runtime = runtime_of(ws)
    gate = ws.app.state.sockets
    if not same_origin(ws.headers):  # a page of another site opening a participant's socket
        await ws.close(code=4403, reason="cross-origin socket refused")
        return
    if gate.cooling_down(token):  # refused before any other work
        await ws.close(code=SLOW_DOWN, reason=COOLING_DOWN)
        return
    participant = await asyncio.to_thread(runtime.participants.get, token)
    if participant is None:
        await ws.close(code=4403, reason="unknown session")
        return
    study = runtime.config.study
    # asked again, with no await until the count goes up: another socket of this session may have been closed
    # for flooding during the lookup, freeing its place
    if gate.cooling_down(token):
        await ws.close(code=SLOW_DOWN, reason=COOLING_DOWN)
        return
    if gate.sockets[participant.id] >= study.max_sockets_per_session:
        await ws.close(code=REFUSED, reason="too many connections for this session")
        return
    with gate.opened(participant, study.max_messages_per_s) as limit:
        await _serve(ws, runtime, gate, participant, limit, token)


async def _serve(ws: WebSocket, runtime, gate: SocketGate, participant: Participant, limit: RateLimit, token: str):
    games = runtime.games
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
                    gate.flooded(token, FLOOD_COOLDOWN_SHARE * runtime.config.study.abandon_after_s)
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
