"""Sweeps: evaluation grids and training seeds as jobs, run one by one or on Ray."""
