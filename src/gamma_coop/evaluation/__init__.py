"""Evaluation: pair agents (both seats), cross-play matrices, diversity measures, heat-maps and GIFs."""

from gamma_coop.evaluation.play import Agent, crossplay, evaluate_pair, mean_se, play, selfplay_returns

__all__ = ["Agent", "crossplay", "evaluate_pair", "mean_se", "play", "selfplay_returns"]
