"""Fits of the retention and two-rate rules to the reference curves, and their check by simulation (python -m studies.learning_fits)."""
