"""GAMMA: Generative Agent Modeling for Multi-agent Adaptation (NeurIPS 2024), a reference implementation."""

__version__ = "0.1.0"
