"""gamma_coop.allocator: importing the package keeps XLA's per-call blocks mapped (no page faults per call)."""

import json
import os
import platform
import subprocess
import sys

import pytest

from gamma_coop.allocator import OPT_OUT, keep_freed_memory

# A program whose outputs are two blocks of 85 MB (over glibc's mmap threshold), called repeatedly; prints the
# minor page faults of one call in steady state (the kept heap grows over the first few calls, while blocks are
# still in use when the next call allocates; after ten or so it serves every call from memory already mapped).
PROBE = """
import json, resource, threading
import gamma_coop
import jax, jax.numpy as jnp
f = jax.jit(lambda x: (jnp.sin(x), jnp.cos(x) * 2))
x = jnp.ones((4600, 4600))
out = []

def calls():  # on a thread of its own, as XLA's work is: a thread's own arena holds at most 64 MB
    for _ in range(15):
        jax.block_until_ready(f(x))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        jax.block_until_ready(f(x))
    out.append((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5)

thread = threading.Thread(target=calls)
thread.start()
thread.join()
print(json.dumps(out[0]))
"""

glibc = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                           reason="the settings are glibc's")


def faults_per_call(**env) -> float:
    environ = {**os.environ, "JAX_PLATFORMS": "cpu", **env}
    out = subprocess.run([sys.executable, "-c", PROBE], env=environ, capture_output=True, text=True, timeout=120,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@glibc
def test_importing_the_package_stops_the_page_faults_of_every_call():
    system, kept = faults_per_call(**{OPT_OUT: "1"}), faults_per_call(**{OPT_OUT: ""})
    assert system > 20000  # two 85-MB blocks faulted in again on every call: the cost the settings remove
    assert kept < system / 20


@glibc
def test_the_settings_apply_on_glibc_and_the_opt_out_leaves_malloc_alone():
    assert keep_freed_memory({}) is True
    assert keep_freed_memory({OPT_OUT: "1"}) is False
