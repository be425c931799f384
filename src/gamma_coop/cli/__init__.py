"""The `gamma` command line (`python -m gamma_coop.cli` runs it too)."""

import sys

from gamma_coop.cli.app import app, compilation_cache_dir


def main() -> None:
    """The `gamma` console script: a command starts again under the memory allocator GAMMA_ALLOCATOR chooses
    (`gamma_coop.allocator`: tcmalloc where it is installed), then runs. `app` itself (tests, embedding) never
    restarts its process."""
    from gamma_coop.allocator import restart_with_allocator
    argv = sys.argv[1:]
    if argv and not argv[0].startswith("-"):  # a command, not `gamma --help`
        try:
            restart_with_allocator(argv, sys.executable, program=sys.argv[0])
        except ValueError as e:
            sys.exit(f"error: {e}")
    app(prog_name="gamma")


__all__ = ["app", "compilation_cache_dir", "main"]
