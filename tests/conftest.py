import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")

# The suite's programs are tiny and each runs briefly, so compiling them is most of its time: with XLA's backend
# (LLVM) optimisations off, the two-layout Ray grid test's programs compile in 69 s instead of 243 s. Floats then
# differ in their last bits from an optimised build (RL amplifies that), so no test compares with numbers made
# outside the suite; `gamma` itself compiles with the defaults. Set before JAX starts; workers inherit it.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

# Many tests build the same small programs (a tiny trainer, a rollout) through fresh closures, which jit's
# in-memory cache cannot recognise; XLA's persistent cache keys on the program itself. One directory per pytest
# session, made by the main process before xdist starts its workers (they inherit the environment), so a run
# starts cold and shares compilations across workers. Compile time only: results are the same.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ and "PYTEST_XDIST_WORKER" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="gamma-test-xla-cache-")


def pytest_unconfigure(config):
    if _OWN_CACHE:
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
