"""Statistical analyses: PB ANOVA, response-surface fits, optimisation."""
