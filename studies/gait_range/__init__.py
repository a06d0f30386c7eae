"""The gait over the belt-speed range: runs, speed table, docs/gait_range.md (python -m studies.gait_range)."""
