"""Simulated partner populations: self-play / FCP, MEP, CoMeDi, and their on-disk artifacts."""
