"""Experiments run by evaluate.py: each writes figures (PNG), trajectories (CSV) and a JSON summary."""
