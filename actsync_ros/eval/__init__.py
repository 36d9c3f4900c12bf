"""Experiment grids that regenerate the paper's tables."""
