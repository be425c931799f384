"""`gamma grid --backend ray` on a local Ray cluster: a tiny grid of two layouts writes results identical digit
for digit to the in-process backend's, even when the worker running a stage is SIGKILLed in the middle of it
(Ray retries the task, which continues from the stage's last checkpoint); a stage's own error fails at once with
its message, without retries."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from rich.console import Console  # noqa: E402

from gamma_coop.execution import LocalExecutor, RayExecutor, StageFailed, StageTask  # noqa: E402
from gamma_coop.grid import GridConfig, run_grid  # noqa: E402
from gamma_coop.presets import selfplay_config  # noqa: E402

ENVS = 8  # PPO's parallel envs: a quarter of the quick preset's, a quarter of the work per call
CALL = ENVS * selfplay_config("quick").num_steps * selfplay_config("quick").updates_per_call
TINY = dict(ppo_envs=ENVS, fcp_seeds=2, heldout=1, population_steps=3 * CALL, bc_epochs=2, cooperator_steps=1,
            eval_episodes=2, curve_episodes=2, curve_points=2, coverage=False)
GRID = GridConfig(layouts=("cramped_room", "asymmetric_advantages"), methods=("FCP",), seeds=2, sizes=TINY)
VICTIM = "cramped_room/population-fcp"


def _worker_pids(label: str) -> list[int]:
    """The processes whose title names the Ray task `label` (a worker shows "ray::TASK NAME" while it runs)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if title.startswith("ray::") and label in title:
                pids.append(int(entry.name))
    return pids


def _kill_after_first_checkpoint(out: Path, killed: list, stop: threading.Event) -> None:
    """SIGKILL the worker of VICTIM once its stage folder holds a checkpoint (the first self-play call done)."""
    folder = out / "cramped_room" / "populations" / "fcp"
    while not stop.is_set():
        if any(folder.rglob("checkpoint*.npz")):
            pids = _worker_pids(VICTIM)
            if pids:
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
                killed.extend(pids)
                return
        time.sleep(0.2)


def _finals(grid: dict) -> dict:
    return {r["layout"]: {m: (v["final"], v["curve"]) for m, v in r["methods"].items()} for r in grid["layouts"]}


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_ray_grid_equals_the_in_process_one_even_after_a_worker_is_killed(tmp_path, cluster):
    console = Console(stderr=True, quiet=True)
    local, _ = run_grid(GRID, tmp_path / "local", executor=LocalExecutor(console))

    killed, stop = [], threading.Event()
    killer = threading.Thread(target=_kill_after_first_checkpoint, args=(tmp_path / "ray", killed, stop))
    killer.start()
    try:
        remote, report = run_grid(GRID, tmp_path / "ray", executor=RayExecutor(console))
    finally:
        stop.set()
        killer.join()
    assert killed, "the population stage finished before its worker could be killed"
    victim = json.loads((tmp_path / "ray" / "cramped_room" / "stages" / "population-fcp.json").read_text())
    assert victim["attempts"] == 2  # the killed attempt's time up to its checkpoint is in the record's wall_s
    assert _finals(remote) == _finals(local)  # digit for digit
    for layout in GRID.layouts:
        a = json.loads((tmp_path / "local" / layout / "results.json").read_text())
        b = json.loads((tmp_path / "ray" / layout / "results.json").read_text())
        assert a["methods"]["FCP"]["final"] == b["methods"]["FCP"]["final"]
    assert report.is_file() and set(remote["layouts"][0]["stages"]) == set(local["layouts"][0]["stages"])
    # the records are the one cache: the in-process backend keeps every stage Ray made
    again, _ = run_grid(GRID, tmp_path / "ray", executor=LocalExecutor(console))
    assert all(set(r["cached_stages"]) == set(r["stages"]) for r in again["layouts"])


@pytest.mark.slow
def test_a_stage_that_fails_on_its_own_fails_at_once_with_its_message(tmp_path, cluster):
    attempts = tmp_path / "attempts"

    def build(path, resume, console):
        with open(attempts, "a") as f:
            f.write("x")
        raise ValueError("bad data in the trajectory file")

    executor = RayExecutor(Console(stderr=True, quiet=True))
    executor.submit(StageTask("L/broken", tmp_path / "artifact", tmp_path / "stages" / "broken.json", "f", {}, build,
                              resumable=True))
    with pytest.raises(StageFailed, match="L/broken: bad data in the trajectory file"):
        executor.wait()
    assert attempts.read_text() == "x"  # not retried: only a dead worker is
    assert not (tmp_path / "stages" / "broken.json").exists()
