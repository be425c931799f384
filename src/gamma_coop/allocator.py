"""The memory allocator a `gamma` process runs under.

XLA on CPU gives every call of a compiled program its temporaries as fresh blocks of tens of MB and frees them at
the end; glibc serves such blocks with mmap and unmaps them on free, so each call faults its pages in again
(21,400 minor faults per quick VAE training step, docs/profile.md). tcmalloc (gperftools' minimal build) keeps
freed memory in per-thread caches, without the lock contention of one glibc arena: the same programs, the same
numbers, less kernel time. An allocator has to be loaded when the process starts, so the `gamma` command starts
itself again with it in LD_PRELOAD when it is installed (as PyTorch's CPU launcher `torch.backends.xeon.run_cpu`
does with tcmalloc or jemalloc); GAMMA_ALLOCATOR=system keeps glibc's.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from pathlib import Path
from typing import Callable, Mapping, Optional

ALLOCATOR_VARIABLE = "GAMMA_ALLOCATOR"
CHOICES = ("tcmalloc", "system")
LIBRARIES = {"tcmalloc": ("tcmalloc_minimal", "tcmalloc")}   # ctypes.util.find_library names, first found wins
KNOWN = ("tcmalloc", "jemalloc", "mimalloc")                   # preloaded allocators `in_use` recognises
RESTARTED = "_GAMMA_ALLOCATOR_RESTARTED"                         # set on the restart, so it happens at most once


def choice(environ: Mapping[str, str]) -> str:
    value = environ.get(ALLOCATOR_VARIABLE, "tcmalloc").strip().lower()
    if value not in CHOICES:
        raise ValueError(f"{ALLOCATOR_VARIABLE} must be one of {', '.join(CHOICES)}, not {value!r}")
    return value


def restart_environment(environ: Mapping[str, str],
                        find: Callable[[str], Optional[str]] = ctypes.util.find_library,
                        platform: str = sys.platform) -> Optional[dict]:
    """The environment to start the process again with, its LD_PRELOAD naming the chosen allocator; None when the
    process should go on as it is: glibc's allocator chosen, not Linux (LD_PRELOAD is the Linux loader's), the
    library not installed, an allocator already preloaded, or this process being that restart."""
    name = choice(environ)
    preload = environ.get("LD_PRELOAD", "")
    if name == "system" or platform != "linux" or RESTARTED in environ or any(k in preload for k in KNOWN):
        return None
    library = next((found for lib in LIBRARIES[name] if (found := find(lib))), None)
    if library is None:
        return None
    return {**environ, "LD_PRELOAD": f"{library} {preload}".strip(), RESTARTED: "1"}


def in_use(maps: Optional[str] = None) -> str:
    """The allocator this process runs under, from the libraries mapped into it (Linux): a KNOWN name, else
    "system"."""
    if maps is None:
        path = Path("/proc/self/maps")
        maps = path.read_text() if path.exists() else ""
    return next((known for known in KNOWN if f"lib{known}" in maps), "system")


def restart_with_allocator(argv: list[str], executable: str, environ: Mapping[str, str] = os.environ,
                           module: str = "gamma_coop.cli", program: Optional[str] = None) -> None:
    """Replace this process, under the chosen allocator when `restart_environment` asks for it (otherwise return),
    by `program ARGV...` when `program` (the console script that started it) can be run, so the process keeps its
    command line (`pgrep -f "gamma run"` still finds it); else by `executable -m MODULE ARGV...`."""
    env = restart_environment(environ)
    if env is None:
        return
    if program is not None and os.path.isfile(program) and os.access(program, os.X_OK):
        os.execve(program, [program, *argv], env)
    os.execve(executable, [executable, "-m", module, *argv], env)


if __name__ == "__main__":  # `python -m gamma_coop.allocator`: the allocator this process got
    print(in_use())
