"""Keep freed memory in the process, so XLA's per-call buffers stop faulting their pages in on every call.

XLA on CPU gives each call of a compiled program its temporaries as a few large blocks (tens of MB for a VAE
training step). glibc's malloc serves blocks that large with mmap and unmaps them on free (a worker thread's
arena, capped at 64 MB, cannot hold them either), so every call page-faults all of them in again: on a 2-core
machine a quick VAE training step took 21k page faults and ~45 ms of kernel time per ~75 ms step. Three mallopt
settings serve them from one heap that keeps freed memory for the next call: one arena, and mmap and trim
thresholds of 1 GiB. The computation is unchanged (the same programs on the same data); the process keeps its
peak memory instead of returning it between calls (`gamma bench vae` prints the page faults per step).

Applied when `gamma_coop` is imported, on glibc only; GAMMA_SYSTEM_MALLOC=1 leaves malloc as it is.
"""

from __future__ import annotations

import ctypes
import os
import platform

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD, M_ARENA_MAX = -1, -3, -8  # glibc's malloc.h
RETAINED_BYTES = 1 << 30
OPT_OUT = "GAMMA_SYSTEM_MALLOC"


def keep_freed_memory(environ=os.environ) -> bool:
    """Apply the settings above; True when they took effect."""
    if environ.get(OPT_OUT, "") not in ("", "0") or platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return all(mallopt(option, value) == 1 for option, value in
               ((M_ARENA_MAX, 1), (M_MMAP_THRESHOLD, RETAINED_BYTES), (M_TRIM_THRESHOLD, RETAINED_BYTES)))
