"""The `gamma` command line (`python -m gamma_coop.cli` runs it too)."""

from gamma_coop.cli.app import app, compilation_cache_dir

__all__ = ["app", "compilation_cache_dir"]
