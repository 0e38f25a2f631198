"""Validation: held-out metrics, baselines, residual tests, plots and the report."""
