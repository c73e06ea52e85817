"""Surrogate models: PSO, the PSO-BP network, Gaussian process, cross-validation."""
