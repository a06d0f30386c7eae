"""The tuning benchmark, its reports and the measurements behind the differentiable rollout (python -m studies.tuning.SCRIPT)."""
