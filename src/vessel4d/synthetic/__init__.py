"""Synthetic ICA/MCA phantom with known motion."""
