"""The study commands: export and report on a small study played in-process, Holm's correction, and one clear
error for bad input."""

import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
from fastapi.testclient import TestClient  # noqa: E402

from gamma_coop.cli import app  # noqa: E402
from gamma_coop.data import load_trajectories  # noqa: E402
from gamma_coop.study.report import build_report, holm  # noqa: E402
from gamma_coop.study.server import create_app  # noqa: E402
from gamma_coop.study.storage import Database  # noqa: E402
from study_support import join, make_runtime, play_over_socket, study_data, submit  # noqa: E402

runner = CliRunner()


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    """Four participants, two rounds each (random, stay), 12 steps a round; one fails the attention check."""
    tmp_path = tmp_path_factory.mktemp("study")
    data = study_data(tmp_path / "study.db", tick_ms=20, horizon=12)
    for key in ("consent", "instructions", "practice", "final"):
        data.pop(key)
    runtime = make_runtime(data, tmp_path)
    with TestClient(create_app(runtime)) as client:
        for k in range(4):
            token = join(client, None)
            while (page := client.get(f"/api/s/{token}").json())["kind"] != "done":
                if page["kind"] == "game":
                    play_over_socket(client, token, action=5)
                elif page["kind"] == "survey":
                    rating = 5 if page["round"] == 0 else 1
                    submit(client, token, {"coordination": rating, "adapted": 3, "humanlike": 2, "frustrating": k % 5 + 1})
                else:
                    submit(client, token, {"attention": 2 if k else 4})
    return runtime.config.database_url, tmp_path


def test_export_command(played, tmp_path):
    url, _ = played
    out = tmp_path / "human_study.npz"
    r = runner.invoke(app, ["study", "export", "--db", url, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "8 games, 96 steps" in r.output and "8/8 reproduce their recorded rewards" in r.output
    trajectories = load_trajectories(out)
    assert len(trajectories) == 8 and all(t.meta["source"] == "study" for t in trajectories)
    r = runner.invoke(app, ["study", "export", "--db", url, "--out", str(out), "--attentive-only"])
    assert "6 games" in r.output


def test_report_command(played, tmp_path):
    url, _ = played
    r = runner.invoke(app, ["study", "report", "--db", url, "--out", str(tmp_path / "report")])
    assert r.exit_code == 0, r.output
    text = (tmp_path / "report" / "report.md").read_text()
    assert "| cramped_room | random | 3 |" in text and "| cramped_room | stay | 3 |" in text
    assert "random vs stay" in text and "4 participants; 1 left out" in text
    for key in ("coordination", "adapted", "humanlike", "frustrating"):
        assert (tmp_path / "report" / f"likert_cramped_room_{key}.png").stat().st_size > 5000
    import csv
    import json
    with open(tmp_path / "report" / "answers.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    as_json = json.loads((tmp_path / "report" / "answers.json").read_text())
    assert len(as_json) == len(rows) and [str(a["answer"]) for a in as_json] == [r["answer"] for r in rows]
    ratings = [r for r in rows if r["question"] == "coordination"]
    assert len(ratings) == 6 and {r["attention_passed"] for r in rows} == {"True"}  # the attentive 3 x 2 rounds
    assert sorted(r["answer"] for r in ratings) == ["1", "1", "1", "5", "5", "5"]
    assert {r["kind"] for r in rows} >= {"survey", "attention"}
    report = build_report(Database(url), attentive_only=False)
    assert sum(r.n for r in report.scores) == 8
    assert len([a for a in report.answers if a["question"] == "coordination"]) == 8
    assert {k: int(v.sum()) for k, v in report.likert["cramped_room", "coordination"].items()} == {"random": 4, "stay": 4}


def test_holm():
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(holm([0.5, 0.001]), [0.5, 0.002])
    np.testing.assert_allclose(holm([0.9, 0.8]), [1.0, 1.0])          # monotone, capped at 1


def test_bad_input_gets_one_clear_message(tmp_path):
    cases = [
        (["study", "serve", "--config", str(tmp_path / "none.toml")], "no such config file"),
        (["study", "serve", "--config", str(tmp_path / "[bold]none.toml")], "[bold]none.toml: no such config"),
        (["study", "export", "--out", "x.npz"], "give either --config STUDY.toml or --db URL"),
        (["study", "export", "--db", f"sqlite:///{tmp_path}/none.db", "--out", "x.npz"], "no such database"),
        (["play", "--agent", "pickle:x", "--no-open", "--db", str(tmp_path / "p.db")], "unknown kind 'pickle'"),
        (["play", "--layout", "../etc", "--no-open", "--db", str(tmp_path / "p.db")], "unknown layout '../etc'"),
        (["play", "--agent", "population:/etc", "--no-open", "--db", str(tmp_path / "p.db")],
         "outside the allowed agent roots"),
    ]
    for args, message in cases:
        r = runner.invoke(app, args)
        assert r.exit_code == 2 and message in r.output, (args, r.output)


def test_answers_csv_neutralises_formulas_and_json_keeps_them(tmp_path):
    import csv
    import json

    from gamma_coop.study.report import ANSWER_COLUMNS, _write_answers
    typed = ['=HYPERLINK("http://x.invalid","click")', "+cmd", "-2+3", "@SUM(A1)", "fine, thanks", 4]
    answers = [{**dict.fromkeys(ANSWER_COLUMNS, ""), "question": "free", "answer": a} for a in typed]
    _write_answers(answers, tmp_path)
    with open(tmp_path / "answers.csv", newline="") as f:
        cells = [r["answer"] for r in csv.DictReader(f)]
    assert cells == ["'" + a for a in typed[:4]] + ["fine, thanks", "4"]
    assert [a["answer"] for a in json.loads((tmp_path / "answers.json").read_text())] == typed


def test_bad_databases_and_outputs_are_one_error_line_each(played, tmp_path):
    """Each input a study command cannot use ends in one error line (exit 2), not a traceback."""
    from study_support import write_config
    url, _ = played
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"this is not a database" * 100)

    def serve_with(database: str) -> list[str]:
        folder = tmp_path / f"config{abs(hash(database))}"
        folder.mkdir()
        return ["study", "serve", "--config", str(write_config(folder, database=database)), "--port", "8799"]

    cases = [(["bench", "study", "--layout", "nope", "--games", "1"], "unknown layout 'nope'"),
             (serve_with("postgresql://user@localhost/study"), "no database driver"),
             (serve_with("notaurl"), "is not a database URL"),
             (serve_with(f"sqlite:///{tmp_path}"), "cannot be used as the study database"),
             (serve_with(f"sqlite:///{garbage}"), "file is not a database"),
             # a folder no one may write in, and a missing parent under it (/proc: refused even to root, who may
             # write in any read-only folder of its own)
             (serve_with("sqlite:////proc/study.db"), "cannot be used as the study database"),
             (serve_with("sqlite:////proc/nope/study.db"), "cannot be used as the study database"),
             (["study", "export", "--db", "notaurl", "--out", str(tmp_path / "x.npz")], "is not a database URL"),
             (["study", "export", "--db", f"sqlite:///{garbage}", "--out", str(tmp_path / "x.npz")],
              "file is not a database"),
             (["study", "export", "--db", url, "--out", "/proc/x.npz"], "/proc/x.npz: cannot be written"),
             (["study", "report", "--db", f"sqlite:///{garbage}", "--out", str(tmp_path / "rep")],
              "file is not a database"),
             (["study", "report", "--db", url, "--out", "/proc/rep"], "/proc/rep: cannot be written")]
    for args, message in cases:
        r = runner.invoke(app, args)
        assert r.exit_code == 2 and message in r.output, (args, r.output, r.exception)
        assert "Traceback" not in r.output and isinstance(r.exception, SystemExit), args


def test_export_leaves_out_a_damaged_game_names_it_and_exports_the_rest(played, tmp_path):
    import shutil

    from sqlalchemy import delete, select

    from gamma_coop.study.storage import Database, GameRecord, StepRow
    url, folder = played
    copy = tmp_path / "damaged.db"
    shutil.copy(url.removeprefix("sqlite:///"), copy)
    db = Database(f"sqlite:///{copy}")
    with db.session.begin() as s:
        damaged = s.scalars(select(GameRecord.id).where(GameRecord.status == "complete")).first()
        s.execute(delete(StepRow).where(StepRow.game_id == damaged, StepRow.t == 5))
    db.close()
    r = runner.invoke(app, ["study", "export", "--db", f"sqlite:///{copy}", "--out", str(tmp_path / "x.npz")])
    assert r.exit_code == 0 and "Traceback" not in r.output, r.output
    assert f"game {damaged}: steps 5 are missing" in r.output and "7 games" in r.output and "1 damaged" in r.output
