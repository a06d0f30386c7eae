"""Debounce independence of the online gait-event dates (python -m studies.debounce_dates)."""
