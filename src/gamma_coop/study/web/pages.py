"""The participant's pages: the landing page and its enrolment form, the session page, its state and form
submissions, the static files, and the health check."""

from __future__ import annotations

import html
import secrets
from typing import Optional, Union
from urllib.parse import parse_qs

from fastapi import APIRouter, Depends, Header, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import BaseModel

from gamma_coop.study.games import STUDY_FULL
from gamma_coop.study.web.shared import STATIC, runtime_of, same_origin, static_page

JOIN_COOKIE = "gamma_join"  # the enrolment form's double-submit token
router = APIRouter()


class SubmitBody(BaseModel):
    step: int
    answers: dict[str, Union[bool, int, str, None]] = {}


@router.get("/healthz")
def healthz(runtime=Depends(runtime_of)):
    return {"ok": True, "live_games": len(runtime.live)}


@router.get("/")
@router.get("/join")
def join_page(pid: Optional[str] = None, runtime=Depends(runtime_of)):
    """The landing page and its enrolment form (a panel's link: /join?pid=ID). A GET enrols nobody: an <img>, a
    link preview or a prefetch creates no participant. The form carries a token that must come back with the
    POST beside the same token in a SameSite cookie, which a page of another site cannot read or send (a
    double-submit token)."""
    runtime.participants.check_join(pid)
    csrf = secrets.token_urlsafe(24)
    title = html.escape(runtime.config.study.title)
    page = (STATIC / "landing.html").read_text().replace("Overcooked study", title)
    response = HTMLResponse(page.replace("{{pid}}", html.escape(pid or "")).replace("{{csrf}}", csrf))
    response.set_cookie(JOIN_COOKIE, csrf, max_age=3600, path="/join", httponly=True, samesite="strict")
    return response


@router.post("/join")
async def join(request: Request, runtime=Depends(runtime_of)):
    form = parse_qs((await request.body()).decode("utf-8", "replace"), max_num_fields=4)
    csrf, cookie = form.get("csrf", [""])[0], request.cookies.get(JOIN_COOKIE, "")
    if runtime.games.full():
        raise HTTPException(503, STUDY_FULL)
    forged = not csrf or not secrets.compare_digest(csrf.encode(), cookie.encode())
    if forged or not same_origin(request.headers, opaque_ok=True):
        raise HTTPException(403, "this form did not come from the study's own page: open the study's link again")
    participant = runtime.participants.join(form.get("pid", [""])[0] or None)
    return RedirectResponse(f"/s/{participant.token}", status_code=303)


@router.get("/s/{token}")
def session_page(token: str, runtime=Depends(runtime_of)):
    runtime.participants.require(token)
    return static_page("index.html")


@router.get("/api/s/{token}")
def session_state(token: str, runtime=Depends(runtime_of)):
    return runtime.participants.page(runtime.participants.require(token))


@router.post("/api/s/{token}/submit")
def submit(token: str, body: SubmitBody, x_csrf_token: Optional[str] = Header(None), runtime=Depends(runtime_of)):
    return runtime.participants.submit(token, x_csrf_token, body.step, body.answers)


@router.get("/static/{name}")
def static_file(name: str):
    if name not in {"app.js", "style.css", "admin.js"}:  # a fixed set: no path ever reaches the filesystem
        raise HTTPException(404, "not found")
    media = "text/javascript" if name.endswith(".js") else "text/css"
    return Response((STATIC / name).read_text(), media_type=media)


@router.get("/admin")
def admin_page():
    return static_page("admin.html")
