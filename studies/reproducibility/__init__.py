"""Batch composition against seed spread (python -m studies.reproducibility)."""
