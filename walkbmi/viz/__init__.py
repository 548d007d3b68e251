"""Plots (matplotlib) and, later, the Meshcat replay."""
