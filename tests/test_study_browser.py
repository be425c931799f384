"""End to end in a real browser: Debian's headless Chromium, driven by playwright, goes through the whole protocol
with scripted key presses (fast tick), then one game at the real 150 ms tick; the database and the export are
checked afterwards. A screenshot of the game page is written to tests/artifacts/study_game.png."""

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from gamma_coop.data import load_trajectories
from gamma_coop.study.bench import ServerProcess
from gamma_coop.study.export import check_replay, export_games
from gamma_coop.study.storage import COMPLETE, Database
from study_support import LIKERT, database_rows, study_data

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).parent / "artifacts"
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason=f"Debian chromium is not installed ({CHROMIUM}); .ci/run installs it")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
KEYS = ["ArrowLeft", "ArrowUp", " ", "ArrowRight", "ArrowDown", " "]


def _toml(data: dict, path: Path) -> Path:
    lines = []
    for table, values in data.items():
        if table == "agents":
            continue
        lines.append(f"[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    for agent in data["agents"]:
        lines += ["[[agents]]", f'name = "{agent["name"]}"', f'source = "{agent["source"]}"']
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def _play(page, until_selector: str, key_every_s: float, screenshot: Path | None = None):
    """Press the scripted keys until `until_selector` appears (the page after the game)."""
    page.wait_for_selector("canvas#game")
    i = 0
    while not page.query_selector(until_selector):
        page.keyboard.press(KEYS[i % len(KEYS)])
        i += 1
        if screenshot is not None and i == 12:
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(screenshot))
        time.sleep(key_every_s)
    return i


def test_a_participant_goes_through_the_whole_study(tmp_path, browser):
    data = study_data(tmp_path / "study.db", tick_ms=40, horizon=60, countdown_s=0.3)
    data["practice"]["horizon"] = 30
    with ServerProcess(_toml(data, tmp_path / "study.toml")) as server:
        page = browser.new_page()
        page.goto(f"{server.url}/")
        page.click("#begin")                                     # the landing page's form: its POST enrols
        page.wait_for_selector("text=You agree to play.")
        page.click("#continue")                                  # consent not ticked: refused
        page.wait_for_selector("text=please answer: I have read")
        page.check("input[name=agree]")
        page.click("#continue")
        page.wait_for_selector("text=Arrows move, space interacts.")
        page.click("#continue")
        pressed = _play(page, "#continue", 0.05)                 # the practice game, then round 1's survey
        for round_index in range(2):
            if round_index:
                pressed += _play(page, "#continue", 0.05)
            page.wait_for_selector("text=Please rate the partner")
            page.click("#continue")                              # nothing chosen: refused with a message
            page.wait_for_selector("text=please answer")
            for key, value in LIKERT.items():
                page.check(f"#{key}-{value}")
            page.click("#continue")
            if round_index == 0:
                page.wait_for_selector("text=A quick check")
                page.check("#attention-2")
                page.click("#continue")
        page.wait_for_selector("text=Last questions")
        page.fill("textarea[name=final0]", "the random one moved a lot")
        page.click("#continue")
        code = page.wait_for_selector("#completion-code").inner_text()
        token = page.url.rsplit("/", 1)[-1]
    assert pressed > 20 and len(code) == 8

    url = f"sqlite:///{tmp_path / 'study.db'}"
    rows = database_rows(url)
    (participant,) = rows["participants"]
    assert participant.token == token and participant.completion_code == code
    assert participant.finished_at is not None and participant.attention_passed
    assert [g.status for g in rows["games"]] == [COMPLETE] * 3
    answers = {(a.round, a.key): a.value for a in rows["answers"]}
    assert answers[(None, "agree")] is True and answers[(None, "final0")] == "the random one moved a lot"
    assert all(answers[(r, k)] == v for r in (0, 1) for k, v in LIKERT.items())
    human = np.array([s.action0 for s in rows["steps"]])
    assert len(human) == 30 + 2 * 60
    assert {0, 2, 3, 5} & set(human.tolist()) and (human != 4).sum() >= 10   # the browser's keys were played

    db = Database(url)
    export = export_games(db, tmp_path / "browser_export.npz")
    path, games, steps = export.path, export.games, export.steps
    db.close()
    assert (games, steps) == (2, 120) and check_replay(path) == []
    assert {t.meta["participant_ids"][0] for t in load_trajectories(path)} == {participant.id}
    ARTIFACTS.mkdir(exist_ok=True)  # kept, to try `gamma study export --db sqlite:///tests/artifacts/...` by hand
    shutil.copy(tmp_path / "study.db", ARTIFACTS / "browser_study.db")


def test_a_game_at_the_real_tick(tmp_path, browser):
    data = study_data(tmp_path / "study.db", tick_ms=150, horizon=40, countdown_s=0)
    for key in ("consent", "instructions", "practice", "attention", "final"):
        data.pop(key)
    data["rounds"].update(agents=["random"], survey=False)
    with ServerProcess(_toml(data, tmp_path / "study.toml")) as server:
        page = browser.new_page(viewport={"width": 900, "height": 760})
        page.goto(f"{server.url}/join?pid=realtick")
        page.click("#begin")
        _play(page, "#completion-code", 0.15, screenshot=ARTIFACTS / "study_game.png")
    rows = database_rows(f"sqlite:///{tmp_path / 'study.db'}")
    (game,) = rows["games"]
    at = np.array(sorted(s.at_ms for s in rows["steps"]))
    intervals = np.diff(at)
    assert game.status == COMPLETE and len(at) == 40
    assert abs(np.median(intervals) - 150) < 10 and abs(at[-1] - 39 * 150) < 150   # on schedule, no drift
    assert (np.array([s.action0 for s in rows["steps"]]) != 4).sum() >= 10
    assert (ARTIFACTS / "study_game.png").stat().st_size > 10_000


def test_a_dropped_connection_is_retried_and_the_participant_is_told(tmp_path, browser):
    """The server dies mid-round: the page says it is reconnecting (no frozen clock), and once the server is
    back the round starts again, which the page says; the game then plays on to its end."""
    data = study_data(tmp_path / "study.db", tick_ms=100, horizon=600, countdown_s=0)
    for key in ("consent", "instructions", "practice", "attention", "final"):
        data.pop(key)
    data["rounds"].update(agents=["random"], survey=False)
    server = ServerProcess(_toml(data, tmp_path / "study.toml")).start()
    try:
        # Playwright evaluates wait_for_function's string predicates with eval, which the pages' CSP forbids (the
        # tests above run the app itself under that CSP)
        page = browser.new_page(bypass_csp=True)
        page.goto(f"{server.url}/join?pid=reconnect")
        page.click("#begin")
        page.wait_for_function("document.querySelector('canvas#game') && Number("
                               "document.getElementById('time-left').textContent) < 58", timeout=20_000)
        server.kill()                                          # as a crash or a network cut looks to the page
        page.wait_for_function("document.getElementById('status').textContent.includes('reconnecting')",
                               timeout=10_000)
        server.start()                                         # the same port; the cut game is marked incomplete
        page.wait_for_function("document.getElementById('status').textContent.includes('Reconnected')",
                               timeout=60_000)
        assert "starts again" in page.inner_text("#status")
        page.wait_for_function("Number(document.getElementById('time-left').textContent) < 59", timeout=10_000)
    finally:
        server.kill()
    statuses = sorted(g.status for g in database_rows(f"sqlite:///{tmp_path / 'study.db'}")["games"])
    assert statuses == ["incomplete", "running"]               # the first cut, the second being played


def test_a_page_closed_for_flooding_waits_out_the_cool_down_and_plays_on(tmp_path, browser):
    """Key presses far over the session's message rate close the socket with 4430 (too many messages): the page
    says so, retries through the cool-down (half the abandon limit) and is put back into the same round, which
    plays on to its end. Before the page retried on 4430, it stopped at the close and the round was abandoned."""
    # pings far apart: on a starved CPU (a full suite beside a grid) a late pong closed the socket before the flood did;
    # one key let through, then none for 1000 s: no key the limit lets through breaks the flood however slowly it
    # is typed
    data = study_data(tmp_path / "study.db", tick_ms=50, horizon=300, countdown_s=0, max_messages_per_s=0.001,
                      abandon_after_s=6.0, max_absent_share=0.9, ping_interval_s=10.0, ping_timeout_s=30.0)
    for key in ("consent", "instructions", "practice", "attention", "final"):
        data.pop(key)
    data["rounds"].update(agents=["random"], survey=False)
    with ServerProcess(_toml(data, tmp_path / "study.toml")) as server:
        page = browser.new_page(bypass_csp=True)  # wait_for_function's string predicates need eval (see above)
        page.goto(f"{server.url}/join?pid=flooder")
        page.click("#begin")
        page.wait_for_selector("canvas#game")
        for i in range(600):                      # distinct key presses: each one is a message
            page.keyboard.press(KEYS[i % 4])
            # looked at after every press: the notice lasts until the page is back after its cool-down, which slow
            # presses (a starved CPU) outlasted when it was looked at every 50th
            if "Too many key presses" in page.inner_text("#status"):
                break
        assert "Too many key presses: reconnecting" in page.inner_text("#status")
        page.wait_for_function("document.getElementById('status').textContent.includes('Reconnected: the round "
                               "goes on')", timeout=20_000)
        page.wait_for_selector("#completion-code", timeout=30_000)
    (game,) = database_rows(f"sqlite:///{tmp_path / 'study.db'}")["games"]
    assert game.status == COMPLETE
