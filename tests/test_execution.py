"""A stage's record counts the time of every attempt its artifact keeps: an attempt interrupted after a checkpoint
counts up to that checkpoint, so a grid resumed across sessions reports what each stage cost."""

import json
import os

import jax
import jax.numpy as jnp
import pytest
from rich.console import Console

from gamma_coop import execution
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


@pytest.mark.parametrize("maps,released", [(40_000, True), (1_000, False)])
def test_a_stage_drops_its_compiled_programs_when_the_process_runs_short_of_memory_maps(tmp_path, monkeypatch,
                                                                                       maps, released):
    # a long grid's process kept every program, until mmap ran out of maps (vm.max_map_count) in its third layout
    monkeypatch.setattr(execution, "memory_maps", lambda: (maps, 65_530))
    double = jax.jit(lambda x: 2 * x)

    def build(path, resume, console):
        path.mkdir()
        assert double(jnp.ones(3)).sum() == 6 and double._cache_size() == 1

    execute(_stage(tmp_path, build), CONSOLE)
    assert double._cache_size() == (0 if released else 1)
    with pytest.raises(Interrupted):  # an interrupted stage too
        execute(_stage(tmp_path / "again", lambda path, resume, console: (double(jnp.ones(2)), _raise())), CONSOLE)
    assert double._cache_size() == (0 if released else 2)


def test_memory_maps_reads_this_process():
    used, limit = execution.memory_maps()
    assert 0 < used < limit or (used, limit) == (0, 1)


def _raise():
    raise Interrupted
