import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")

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
