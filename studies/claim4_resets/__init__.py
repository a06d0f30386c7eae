"""Claim 4 per leg: stance, swing and stride times and the hip-reflex resets at y = 0 and adapted y (python -m studies.claim4_resets)."""
