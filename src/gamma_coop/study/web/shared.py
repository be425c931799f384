"""What the routers share: the Runtime they serve, the static pages, and the same-origin rule."""

from __future__ import annotations

from importlib import resources
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

from fastapi.responses import HTMLResponse
from starlette.requests import HTTPConnection

if TYPE_CHECKING:
    from gamma_coop.study.server import Runtime

STATIC = resources.files("gamma_coop.study") / "static"


def runtime_of(connection: HTTPConnection) -> "Runtime":
    """The Runtime the app serves (a dependency of the routes; a request or a websocket)."""
    return connection.app.state.runtime


def static_page(name: str) -> HTMLResponse:
    return HTMLResponse((STATIC / name).read_text())


def same_origin(headers, opaque_ok: bool = False) -> bool:
    """A browser names the page that opened a request (Origin): it must be one of ours, served at this Host.
    Clients that send no Origin are not browsers, which a page of another site could steer. `opaque_ok`: an
    Origin of "null" is let through to the checks after it (our pages' no-referrer policy makes a browser send
    "null" with their form POSTs)."""
    origin = headers.get("origin")
    return origin is None or (opaque_ok and origin == "null") or urlsplit(origin).netloc == headers.get("host")
