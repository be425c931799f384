"""A stage's record counts the time of every attempt its artifact keeps: an attempt interrupted after a checkpoint
counts up to that checkpoint, so a grid resumed across sessions reports what each stage cost."""

import json
import os

import pytest
from rich.console import Console

from gamma_coop.execution import StageTask, execute

CONSOLE = Console(stderr=True, quiet=True)


class Interrupted(Exception):
    pass


def _stage(tmp_path, build, resumable=True):
    return StageTask("L/stage", tmp_path / "artifact", tmp_path / "stages" / "stage.json", "f", {}, build, resumable)


def _interrupt_after_a_checkpoint(path, resume, console):
    path.mkdir()
    (path / "checkpoint.npz").write_bytes(b"step 1")
    raise Interrupted


def _finish(path, resume, console):
    path.mkdir(exist_ok=True)
    (path / "done").write_text(str(resume))


def _interrupted_100_s_after_its_start(tmp_path, resumable):
    with pytest.raises(Interrupted):
        execute(_stage(tmp_path, _interrupt_after_a_checkpoint, resumable), CONSOLE)
    (start,) = [a["start"] for a in json.loads((tmp_path / "stages" / "stage.attempts.json").read_text())]
    os.utime(tmp_path / "artifact" / "checkpoint.npz", (start + 100.0, start + 100.0))


def test_a_resumed_stage_counts_its_interrupted_attempt_up_to_the_last_checkpoint(tmp_path):
    _interrupted_100_s_after_its_start(tmp_path, resumable=True)
    record = execute(_stage(tmp_path, _finish), CONSOLE)
    assert (tmp_path / "artifact" / "done").read_text() == "True"
    assert record["attempts"] == 2 and 100.0 <= record["wall_s"] < 110.0
    assert json.loads((tmp_path / "stages" / "stage.json").read_text())["wall_s"] == record["wall_s"]
    assert not (tmp_path / "stages" / "stage.attempts.json").exists()


def test_a_stage_that_starts_over_counts_only_the_attempt_that_finished(tmp_path):
    _interrupted_100_s_after_its_start(tmp_path, resumable=False)
    record = execute(_stage(tmp_path, _finish, resumable=False), CONSOLE)
    assert (tmp_path / "artifact" / "done").read_text() == "False"
    assert record["attempts"] == 1 and record["wall_s"] < 10.0
