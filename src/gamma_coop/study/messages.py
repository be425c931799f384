"""The game websocket's messages: a client's action, parsed and bounded; the rate limit on what a client sends;
and the outbox of what the server sends each browser."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Union

from gamma_coop.overcooked.state import NUM_ACTIONS

MAX_MESSAGE_BYTES = 256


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
    """A token bucket: `rate` messages a second on average, bursts of up to `rate` (at least one message: a rate
    below one a second lets one through every 1/rate seconds, not none ever)."""

    def __init__(self, rate: float, clock=time.monotonic):
        self.rate, self.burst, self.clock = rate, max(1.0, rate), clock
        self.tokens, self.last = self.burst, clock()

    def allow(self) -> bool:
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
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
