"""Batched searches for the controller (CPG weights and timings) and their reports (python -m studies.controller_search.SCRIPT)."""
