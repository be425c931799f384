"""Where the stages of `gamma run` / `gamma grid` execute: in this process, one after another (the default), or as
Ray tasks on a cluster (`gamma grid --backend ray`), each with its declared resources, after the stages it reads.

A stage is a `StageTask`: its folder, its record file and a `build(path, resume, console)` that writes the
artifact. `execute` runs one wherever it lands: where the folder already exists (a stage interrupted before, or a
Ray task retried after its worker died) it continues from the last checkpoint, or starts over for the short stages
that cannot; the record is written last, atomically, so a record means a finished artifact. Both backends run
this same function on the same files, so a grid started on one can be finished on the other.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import shutil
import socket
import time
from pathlib import Path
from typing import Callable, Optional

from rich.console import Console

from gamma_coop import allocator
from gamma_coop.artifacts import atomic_write_bytes


COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                  "/jax/core/compile/backend_compile_duration")  # tracing, lowering, XLA's compile
_compile_s = 0.0  # this process's compile seconds so far (a persistent-cache hit skips XLA's compile)


def _count_compile(event: str, seconds: float, **_) -> None:
    global _compile_s
    if event in COMPILE_EVENTS:
        _compile_s += seconds


@functools.cache
def _listen_for_compiles() -> None:
    import jax.monitoring
    jax.monitoring.register_event_duration_secs_listener(_count_compile)


def compile_seconds() -> float:
    """Seconds this process has spent tracing, lowering and compiling jitted programs (listening from the first
    call on)."""
    _listen_for_compiles()
    return _compile_s


def memory_maps() -> tuple[int, int]:
    """(memory regions this process has mapped, the most the kernel allows it: vm.max_map_count); (0, 1) where
    /proc does not tell."""
    try:
        with open("/proc/self/maps") as maps, open("/proc/sys/vm/max_map_count") as limit:
            return sum(1 for _ in maps), int(limit.read())
    except OSError:
        return 0, 1


def release_programs_if_crowded(share: float = 0.5) -> bool:
    """Drop JAX's compiled programs when this process has used `share` of its memory maps; True if it did.

    Every compiled XLA:CPU program keeps its code in mapped sections of its own, so a process that runs many
    stages (a local grid, a Ray worker) maps more with each one until mmap fails: a six-layout grid died in its
    third layout at 65,530 maps ("LLVM ERROR: Unable to allocate section memory"). A later stage that needs a
    dropped program gets it again from XLA's persistent cache; short runs never get here and compile nothing twice.
    """
    used, limit = memory_maps()
    if used <= share * limit:
        return False
    import jax
    jax.clear_caches()
    return True


class StageFailed(Exception):
    """A stage raised an error of its own (bad configuration, bad data): the run stops with its message."""


@dataclasses.dataclass(frozen=True)
class StageTask:
    label: str                          # "LAYOUT/NAME" in a grid, NAME in one run: what progress shows
    path: Path                          # the artifact (a folder or a file)
    record_path: Path                   # OUT/stages/NAME.json, written when the artifact is complete
    fingerprint: str
    config: dict
    build: Callable[[Path, bool, Console], None]
    resumable: bool                     # continues from its checkpoint; else an unfinished artifact is removed
    deps: tuple[Path, ...] = ()         # record paths of the stages it reads


def execute(task: StageTask, console: Console) -> dict:
    """Run one stage to completion and write its record; returns the record. The record's `wall_s` counts every
    attempt whose work the artifact keeps: an interrupted attempt up to its last checkpoint, then the one that
    finished (an attempt of a stage that starts over counts nothing)."""
    resume = False
    if task.path.exists():
        if task.resumable:
            resume = True
        elif task.path.is_dir():
            shutil.rmtree(task.path)
        else:
            task.path.unlink()
    earlier = _earlier_attempts(task, resume)
    start, compiled = time.perf_counter(), compile_seconds()
    try:
        task.build(task.path, resume, console)
    finally:
        release_programs_if_crowded()
    wall_s = sum(a["seconds"] for a in earlier) + time.perf_counter() - start
    record = {"fingerprint": task.fingerprint, "path": str(task.path), "wall_s": wall_s,
              "compile_s": compile_seconds() - compiled,  # the last attempt's; in one process at a time
              "host": socket.gethostname(), "allocator": allocator.in_use(), "attempts": len(earlier) + 1,
              "config": task.config}
    atomic_write_bytes(task.record_path, json.dumps(record, indent=1, default=str).encode())
    _attempts_path(task).unlink(missing_ok=True)
    return record


def _earlier_attempts(task: StageTask, resume: bool) -> list[dict]:
    """The attempts before this one, each with the seconds it kept, and this one's start noted in
    OUT/stages/NAME.attempts.json. An interrupted attempt kept the time from its start to the newest file it
    left in the artifact (its last checkpoint); when this attempt starts over, none is kept."""
    path = _attempts_path(task)
    attempts = json.loads(path.read_text()) if path.exists() else []
    if attempts and attempts[-1].get("seconds") is None:
        newest = max((f.stat().st_mtime for f in _files(task.path)), default=attempts[-1]["start"])
        attempts[-1]["seconds"] = max(0.0, newest - attempts[-1]["start"])
    earlier = attempts if resume else []
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps(earlier + [{"start": time.time(), "host": socket.gethostname(),
                                                     "seconds": None}], indent=1).encode())
    return earlier


def _attempts_path(task: StageTask) -> Path:
    return task.record_path.with_suffix(".attempts.json")


def _files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return [f for f in path.rglob("*") if f.is_file()] if path.is_dir() else []


class LocalExecutor:
    """Runs each stage when it is submitted, in this process (dependencies are submitted first)."""

    def __init__(self, console: Console):
        self.console = console

    def submit(self, task: StageTask) -> None:
        self.console.rule(task.label)
        execute(task, self.console)

    def wait(self) -> None:
        pass


@dataclasses.dataclass(frozen=True)
class RayResources:
    cpus: float = 1.0                   # per stage
    gpus: float = 0.0                   # per stage (every stage runs JAX; 1 at the paper preset on a GPU cluster)
    max_retries: int = 3                # for a worker that died (a stage's own error is not retried)


class RayExecutor:
    """Submits every stage as a Ray task as soon as it is known; a task starts when the stages it reads have
    finished, so independent stages and layouts run in parallel. `wait` shows progress as tasks finish and stops
    the run at the first stage that fails with an error of its own."""

    def __init__(self, console: Console, address: Optional[str] = None, resources: RayResources = RayResources()):
        import ray
        self.ray, self.console, self.resources = ray, console, resources
        if not ray.is_initialized():
            # JAX on workers: no preallocation of the whole GPU, so a worker holds only what its stage needs
            env = {"env_vars": {"XLA_PYTHON_CLIENT_PREALLOCATE": "false"}}
            ray.init(address=address, runtime_env=env, log_to_driver=True, configure_logging=False)
        self.remote = ray.remote(_run_task)
        self.pending: dict = {}         # ObjectRef -> task
        self.refs: dict[Path, object] = {}

    def submit(self, task: StageTask) -> None:
        ref = self.remote.options(name=task.label, num_cpus=self.resources.cpus, num_gpus=self.resources.gpus,
                                  max_retries=self.resources.max_retries, retry_exceptions=False).remote(
            task, *[self.refs[d] for d in task.deps if d in self.refs])
        self.refs[task.record_path] = ref
        self.pending[ref] = task
        self.console.print(f"[dim]queued {task.label}[/]")

    def wait(self) -> None:
        ray = self.ray
        done = 0
        total = len(self.pending)
        while self.pending:
            ready, _ = ray.wait(list(self.pending), num_returns=1, timeout=None)
            for ref in ready:
                task = self.pending.pop(ref)
                try:
                    record = ray.get(ref)
                except ray.exceptions.RayError as err:
                    for other in self.pending:
                        ray.cancel(other, force=True)
                    self.pending.clear()
                    cause = getattr(err, "cause", None)
                    raise StageFailed(f"{task.label}: {cause if cause is not None else err}") from err
                done += 1
                self.console.print(f"[green]done[/] {task.label} ({record['wall_s']:.0f} s on {record['host']}; "
                                   f"{done}/{total}, {len(self.pending)} running or waiting)")


def _run_task(task: StageTask, *deps) -> dict:
    """The Ray task: `deps` are the records of the stages it reads (Ray starts it once they exist)."""
    return execute(task, Console(stderr=True, force_terminal=False, width=120))
