"""Simulated partner populations: self-play / FCP, MEP, CoMeDi, and their on-disk artifacts."""

from gamma_coop.partners.population import Member, Population, load_population, save_population

__all__ = ["Member", "Population", "load_population", "save_population"]
