"""GAMMA: Generative Agent Modeling for Multi-agent Adaptation (NeurIPS 2024), a reference implementation."""

from gamma_coop.allocator import keep_freed_memory

__version__ = "0.1.0"

keep_freed_memory()  # before JAX starts its threads: see gamma_coop.allocator
