"""A run's stages: their ids, their random streams, and the records that make a rerun keep what is done.

Every stage writes its artifact and then a record OUT/stages/ID.json holding the fingerprint of its
configuration and of the stages it read. A rerun skips a stage whose record matches; a stage whose record is
missing but whose folder exists was interrupted and continues from its last checkpoint with `--resume`. A stage
whose configuration changed is refused rather than silently overwritten.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from pathlib import Path
from typing import Callable

from rich.console import Console

from gamma_coop.artifacts import fingerprint, method_slug
from gamma_coop.execution import LocalExecutor, StageTask

KINDS = ("population", "bc", "dataset", "vae", "coverage", "cooperator", "evaluation", "figures")


@dataclasses.dataclass(frozen=True)
class StageId:
    """A stage's id, as its record is named: KIND-OF (population-fcp, vae-fcp-dft, cooperator-fcp_gamma, ...)."""
    kind: str
    of: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"a stage kind is one of {', '.join(KINDS)}, not {self.kind!r}")

    @classmethod
    def of_method(cls, kind: str, method: str) -> "StageId":
        """A method's stage (cooperator, evaluation), named by the method's slug."""
        return cls(kind, method_slug(method))

    def __str__(self) -> str:
        return f"{self.kind}-{self.of}" if self.of else self.kind


class PipelineError(Exception):
    """A stage cannot run as asked (changed configuration, unfinished stage without --resume, missing data)."""


def stage_seed(seed: int, stream: str) -> int:
    """The seed of one random stream of a run: a 31-bit hash of (seed, stream name). Every population, dataset,
    VAE, fine-tuning, BC fit and novelty measure draws from its own stream (named after its stage), so that e.g.
    MEP member i does not start from FCP seed i's parameters. Two streams are shared on purpose: "cooperator"
    (seed i of every method starts from the same parameters and env noise) and "evaluation" (every method meets
    each partner in the same episodes), common random numbers that make the methods' differences paired."""
    digest = hashlib.sha256(f"{int(seed)}/{stream}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


class Stages:
    """One run's stages: each is kept when its record matches, else handed to the executor (which runs it now, or
    as a Ray task after the stages it reads); `absorb` reads the records of those it ran, once they have finished."""

    def __init__(self, out: Path, resume: bool, console: Console, executor=None, label: str = ""):
        self.out, self.resume, self.console = out, resume, console
        self.executor = executor or LocalExecutor(console)
        self.label = label                    # the layout's name in a grid, shown before each stage
        self.records: dict[StageId, dict] = {}  # every stage kept or run (once absorbed), in order
        self.fingerprints: dict[StageId, str] = {}
        self.submitted: dict[StageId, Path] = {}  # stage -> record path, not yet absorbed
        self.count = 0

    def run(self, stage: StageId, path: Path, config: dict, build: Callable[[Path, bool, Console], None],
            resumable: bool = True, derived: bool = False, deps: tuple[StageId, ...] = ()) -> Path:
        """derived: a cheap product of other stages (the figures), rebuilt when they change instead of refused.
        deps: the stages whose artifacts it reads."""
        name = str(stage)
        record_path = self._record_path(stage)
        fp = fingerprint(config)
        self.fingerprints[stage] = fp
        self.count += 1
        if record_path.exists():
            record = json.loads(record_path.read_text())
            if record["fingerprint"] != fp and derived:
                record_path.unlink()
                shutil.rmtree(path, ignore_errors=True)
            elif record["fingerprint"] != fp and record["path"] != str(path):
                raise PipelineError(f"stage {name}: {path} was made at {record['path']}, and its configuration names "
                                    f"the artifacts it read by that path; finish this run where it was made, or "
                                    f"delete {path} and {record_path} to redo the stage here")
            elif record["fingerprint"] != fp:
                raise PipelineError(f"stage {name}: {path} was made with another configuration; use another --out "
                                    f"or delete {path} and {record_path}")
            else:
                self.console.print(f"[dim]({self.count}) {self.label}{name}: done before ({record['wall_s']:.0f} s), "
                                   f"kept[/]")
                self.records[stage] = {**record, "cached": True}
                return path
        if path.exists() and derived:
            shutil.rmtree(path)
        elif path.exists() and not self.resume:
            raise PipelineError(f"stage {name}: {path} holds an unfinished run; pass --resume to continue it")
        self.executor.submit(StageTask(f"({self.count}) {self.label}{name}", path, record_path, fp, config, build,
                                       resumable, tuple(self._record_path(d) for d in deps)))
        self.submitted[stage] = record_path
        return path

    def absorb(self) -> None:
        """After the executor's `wait`: the records of the stages run since the last call."""
        for stage, record_path in self.submitted.items():
            self.records[stage] = {**json.loads(record_path.read_text()), "cached": False}
        self.submitted = {}

    def fp(self, stage: StageId) -> str:
        """The fingerprint of a stage submitted before (what a stage that reads it puts in its configuration)."""
        return self.fingerprints[stage]

    def _record_path(self, stage: StageId) -> Path:
        return self.out / "stages" / f"{stage}.json"
