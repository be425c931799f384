"""Evaluation: Cooperators against evaluation partners with learning curves, cross-play reports, partner-model
checks, diversity measures, statistics (Welch, Holm-Bonferroni), plots and the HTML / Markdown report. The
rollout that pairs agents lives below, in `gamma_coop.partners.rollout`."""
