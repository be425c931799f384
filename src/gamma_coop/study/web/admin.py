"""The admin API: every route needs the admin token as a Bearer header (`require_admin`, the router's
dependency); the counts come from the storage layer."""

from __future__ import annotations

import secrets
import shutil
import tempfile
from pathlib import Path
from typing import Optional

from fastapi import APIRouter, Depends, Header, HTTPException, Request
from fastapi.responses import FileResponse
from starlette.background import BackgroundTask

from gamma_coop.study.web.shared import runtime_of


def require_admin(request: Request, authorization: Optional[str] = Header(None)) -> None:
    given = (authorization or "").removeprefix("Bearer ").strip()
    expected = runtime_of(request).admin_token
    if not given or not secrets.compare_digest(given.encode(), expected.encode()):  # bytes: any text compares
        raise HTTPException(401, "admin token missing or wrong")


router = APIRouter(prefix="/api/admin", dependencies=[Depends(require_admin)])


@router.get("/summary")
def summary(runtime=Depends(runtime_of)):
    return {**runtime.db.summary(), "status": runtime.status_line()}


@router.post("/invite")
def invite(request: Request, pid: Optional[str] = None, runtime=Depends(runtime_of)):
    participant = runtime.participants.invite(pid)
    return {"url": str(request.base_url).rstrip("/") + f"/s/{participant.token}"}


@router.get("/export")
def export(runtime=Depends(runtime_of)):
    from gamma_coop.study.export import export_games   # its NoGamesError is a StudyError: a 404
    folder = Path(tempfile.mkdtemp(prefix="study-export-"))
    try:
        result = export_games(runtime.db, folder / "study_games.npz")
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    # the games left out (damaged: steps missing) are named in the file's header too
    return FileResponse(folder / "study_games.npz", filename="study_games.npz", media_type="application/octet-stream",
                        headers={"X-Games": str(result.games), "X-Damaged-Games-Left-Out": str(len(result.damaged))},
                        background=BackgroundTask(shutil.rmtree, folder, ignore_errors=True))  # once sent
