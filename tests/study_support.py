"""Shared pieces of the study tests: configs, an in-process server, and a participant that plays over websockets."""

from __future__ import annotations

import json
from pathlib import Path

from sqlalchemy import select

from gamma_coop.study.config import parse_config
from gamma_coop.study.storage import Answer, Database, GameRecord, Participant, StepRow

ADMIN = "test-admin-token"
SMALL_NET = dict(torso="mlp", obs="lossless", hidden=(32,), gru=16)   # a recurrent policy that compiles quickly


def study_data(db_path: Path, tick_ms: int = 20, horizon: int = 15, **study) -> dict:
    """A whole protocol (consent, instructions, practice, two rounds, attention check, final questions) on a fast
    tick and a short horizon."""
    return {"study": {"database": f"sqlite:///{db_path}", "tick_ms": tick_ms, "horizon": horizon, "countdown_s": 0,
                      "completion_code": "", **study},
            "agents": [{"name": "random", "source": "scripted:random"}, {"name": "stay", "source": "scripted:stay"}],
            "rounds": {"layouts": ["cramped_room"]},
            "consent": {"title": "Consent", "text": "You agree to play."},
            "instructions": {"title": "How to play", "text": "Arrows move, space interacts."},
            "practice": {"layout": "cramped_room", "agent": "stay", "horizon": 10},
            "attention": {"after_round": 1, "answer": 2},
            "final": {"questions": ["Which partner did you prefer?"]}}


def human_pair_data(tmp_path: Path, **study) -> dict:
    """Two people play each other: one human-human round on cramped_room, no other pages."""
    data = study_data(tmp_path / "study.db", **study)
    data["agents"].append({"name": "human", "source": "human"})
    data["rounds"] = {"layouts": ["cramped_room"], "agents": ["human"]}
    for key in ("consent", "instructions", "practice", "attention", "final"):
        data.pop(key)
    return data


def write_config(tmp_path: Path, tick_ms: int = 50, horizon: int = 400, **study) -> Path:
    """study.toml of `study_data` without the practice round, for a server in its own process."""
    data = study_data(tmp_path / "study.db", tick_ms=tick_ms, horizon=horizon, **study)
    data.pop("practice")
    lines = []
    for table in ("study", "rounds", "consent", "instructions", "attention", "final"):
        lines.append(f"[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in data[table].items()]
    for agent in data["agents"]:
        lines += ["[[agents]]", f'name = "{agent["name"]}"', f'source = "{agent["source"]}"']
    path = tmp_path / "study.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def make_runtime(data: dict, base: Path):
    from gamma_coop.study.server import Runtime
    runtime = Runtime(parse_config(data, base), ADMIN)
    runtime.prepare()
    return runtime


def join(client, pid: str | None = "p1") -> str:
    """Enrol as a person would: open /join (a panel's link), press Begin (the form's POST); the session token.
    `client`: a TestClient or an httpx.Client (both keep the form's cookie)."""
    page = client.get("/join", params={"pid": pid} if pid is not None else {})
    assert page.status_code == 200, page.text
    from gamma_coop.study.bench import form_token
    response = client.post("/join", data={"pid": pid or "", "csrf": form_token(page.text)}, follow_redirects=False)
    assert response.status_code == 303, response.text
    return response.headers["location"].rsplit("/", 1)[-1]


def join_server(url: str, pid: str) -> str:
    """`join` against a server in its own process."""
    import httpx
    with httpx.Client(base_url=url, timeout=10) as client:
        return join(client, pid)


def submit(client, token: str, answers: dict | None = None, csrf: str | None = None, step: int | None = None):
    page = client.get(f"/api/s/{token}").json()
    return client.post(f"/api/s/{token}/submit", json={"step": page["index"] if step is None else step,
                                                       "answers": answers or {}},
                       headers={"X-CSRF-Token": page["csrf"] if csrf is None else csrf})


def play_over_socket(client, token: str, action: int = 5, extra_messages=()) -> tuple[dict, list[dict]]:
    """Play the current game with the TestClient's websocket, sending `action` after every state (and the raw
    `extra_messages` once, first). Returns the end message and everything received."""
    received = []
    with client.websocket_connect(f"/ws/{token}") as ws:
        for raw in extra_messages:
            ws.send_text(raw)
        while True:
            message = ws.receive_json()
            received.append(message)
            if message["type"] == "state":
                ws.send_text(json.dumps({"type": "action", "action": action}))
            elif message["type"] == "end":
                return message, received


def play_within(client, token: str, seconds: float, **kwargs) -> tuple[dict, list[dict]]:
    """`play_over_socket`, failing the test (and stopping the live games, so everything unwinds) if the game has
    not ended within `seconds`."""
    import threading

    import pytest
    result = {}
    thread = threading.Thread(target=lambda: result.update(played=play_over_socket(client, token, **kwargs)),
                              daemon=True)
    thread.start()
    thread.join(seconds)
    if "played" not in result:
        for live in list(client.app.state.runtime.live.values()):
            live.game.stop()
        thread.join(10)
        pytest.fail(f"the game did not end within {seconds} s")
    return result["played"]


LIKERT = {"coordination": 4, "adapted": 3, "humanlike": 2, "frustrating": 1}


def database_rows(url: str) -> dict:
    db = Database(url)
    with db.session() as s:
        rows = {"participants": s.scalars(select(Participant)).all(), "games": s.scalars(select(GameRecord)).all(),
                "answers": s.scalars(select(Answer)).all(), "steps": s.scalars(select(StepRow)).all()}
    db.close()
    return rows
