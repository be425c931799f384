"""Artifacts on disk, for every layer: checkpoints (any pytree of arrays plus JSON metadata in one .npz),
manifests, CSV metrics, configuration fingerprints and the code version. Every file is written atomically
(temp file, fsync, rename), so a kill at any moment leaves either the old file or the new one, never a torn one."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from typing import Optional

import jax
import numpy as np

import gamma_coop

FORMAT = "gamma-checkpoint-v1"


class CheckpointError(Exception):
    """A checkpoint that is missing, corrupt, or does not belong to this run."""


def fingerprint(config: dict) -> str:
    """A short hash of a configuration: a checkpoint resumes only the run it was written by, a cached stage is
    kept only for the configuration it was made with."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def method_slug(name: str) -> str:
    """A method's folder name: FCP+GAMMA -> fcp-gamma (a run's cooperators/ and the zoo's agents/LAYOUT/)."""
    return name.lower().replace("+", "-")


def code_version() -> str:
    """The package version, with the git revision when run from a checkout (recorded in every manifest)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"{gamma_coop.__version__}+{rev}" if rev else gamma_coop.__version__


def _leaves(tree):
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(path), np.asarray(leaf)) for path, leaf in flat]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk, Ctrl-C: no half-written temporary file left behind
        tmp.unlink(missing_ok=True)
        raise


def check_writable(folder: Path, needed_bytes: int = 0) -> None:
    """Before the work, not at its save: files can be written in `folder` (or, while it does not exist yet, in
    the nearest folder above it, where it will be made), and the disk has room for a file of `needed_bytes`
    twice over (an atomic write holds the old file and the new one for a moment). Creates nothing."""
    folder = existing = Path(folder).absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise CheckpointError(f"cannot write to {folder}: {existing} is a file, not a folder")
    probe = existing / f".write-test{os.getpid()}"
    try:
        atomic_write_bytes(probe, b"")
        probe.unlink()
        free = shutil.disk_usage(existing).free
    except OSError as err:
        raise CheckpointError(f"cannot write to {folder}: {err.strerror or err}") from None
    if free < 2 * needed_bytes:
        raise CheckpointError(f"{folder} has {free / 2**20:.1f} MiB free; this run's checkpoints need about "
                              f"{2 * needed_bytes / 2**20:.1f} MiB")


def config_changes(old, new, prefix: str = "") -> list[str]:
    """The options that differ between two configurations, as 'a.b: old -> new' (nested dicts by key)."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [change for key in sorted(set(old) | set(new), key=str)
                for change in config_changes(old.get(key), new.get(key), f"{prefix}{key}.")]
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} -> {new!r}"]


MANIFEST = "manifest.json"


def write_manifest(folder: Path, manifest: dict) -> None:
    """An artifact directory's manifest.json, written atomically (last: a directory with one is complete)."""
    atomic_write_bytes(Path(folder) / MANIFEST, json.dumps(manifest, indent=1, default=str).encode())


def read_manifest(folder: Path, what: str, parse):
    """(manifest, parse(manifest)) of an artifact directory; a missing or malformed manifest (also one that
    `parse` fails on) is a CheckpointError naming it."""
    path = Path(folder) / MANIFEST
    if not path.exists():
        raise CheckpointError(f"{folder}: not a {what} (no {MANIFEST}; was its training finished?)")
    try:
        manifest = json.loads(path.read_text())
        return manifest, parse(manifest)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        kind = _artifact_kind(locals().get("manifest"))
        if kind is not None and kind != what:
            raise CheckpointError(f"{folder}: holds a {kind}, not a {what}") from None
        raise CheckpointError(f"{path}: malformed manifest ({type(e).__name__}: {e})") from None


def _artifact_kind(manifest) -> Optional[str]:
    """What an artifact's manifest says it is ("VAE", "population"), or None when it cannot tell."""
    if not isinstance(manifest, dict):
        return None
    if str(manifest.get("format", "")).startswith("gamma-vae"):
        return "VAE"
    return "population" if "members" in manifest or "method" in manifest else None


def atomic_write_csv(path: Path, rows: list[dict]) -> None:
    """rows as a CSV file, written atomically. Columns: every key of any row, in the order first seen (a run
    resumed from an older version may add a column; its earlier rows leave it empty)."""
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for row in rows for k in row)))
        writer.writeheader()
        writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def save_checkpoint(path: Path, tree, meta: dict, compress: bool = False) -> None:
    buf = io.BytesIO()
    arrays = {f"leaf{i:05d}": value for i, (_, value) in enumerate(_leaves(tree))}
    header = {"format": FORMAT, "paths": [p for p, _ in _leaves(tree)], "meta": meta}
    write = np.savez_compressed if compress else np.savez
    write(buf, __header__=np.frombuffer(json.dumps(header).encode(), np.uint8), **arrays)
    atomic_write_bytes(path, buf.getvalue())


def read_checkpoint(path: Path) -> tuple[dict, list[np.ndarray], list[str]]:
    """(meta, leaves, leaf paths) of a checkpoint file, or CheckpointError naming what is wrong."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["__header__"]).decode())
            if header.get("format") != FORMAT:
                raise CheckpointError(f"{path}: not a gamma checkpoint (format {header.get('format')!r})")
            leaves = [z[f"leaf{i:05d}"] for i in range(len(header["paths"]))]
    except CheckpointError:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(e).__name__}: {e})") from None
    return header["meta"], leaves, header["paths"]


def load_checkpoint(path: Path, template, expect: dict | None = None, finite: bool = False):
    """The checkpoint's tree, restored into `template`'s structure, and its metadata. Every key of `expect`
    must equal the saved metadata (e.g. the config fingerprint), and every leaf must match in shape and dtype.
    finite: every floating-point value must be finite (a model's parameters: NaN weights play as one action,
    which an evaluation would report as a score)."""
    meta, leaves, paths = read_checkpoint(path)
    for key, value in (expect or {}).items():
        if meta.get(key) != value:
            raise CheckpointError(f"{path}: checkpoint {key} {meta.get(key)!r} does not match this run's {value!r}")
    wanted = _leaves(template)
    if [p for p, _ in wanted] != paths:
        raise CheckpointError(f"{path}: checkpoint holds a different structure ({len(paths)} arrays, "
                              f"expected {len(wanted)})")
    for (name, want), got in zip(wanted, leaves):
        if want.shape != got.shape or want.dtype != got.dtype:
            raise CheckpointError(f"{path}: {name} is {got.dtype}{list(got.shape)}, "
                                  f"expected {want.dtype}{list(want.shape)}")
        if finite and np.issubdtype(got.dtype, np.floating) and not np.isfinite(got).all():
            raise CheckpointError(f"{path}: {name} holds {int((~np.isfinite(got)).sum())} NaN or infinite values; "
                                  f"the model diverged in training or the file was damaged")
    treedef = jax.tree_util.tree_structure(template)
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in leaves]), meta
