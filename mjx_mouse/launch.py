"""A sweep as a job array on a scheduler, through submitit (Slurm; its local executor for a
test or one workstation).

Task I of N runs ``sweep.run(..., process=(I, N), resume=True)``: exactly the share that
``mjx-mouse sweep --process I/N`` takes (chunks k with k % N == I), writing its regions of the
one Zarr store in the shared output directory; whichever task finishes last writes the final
attributes. ``resume=True`` inside the tasks because a task that Slurm preempts or requeues
(``Checkpointable``) must continue, not refuse; whether a *new* launch may continue an output
that has results is decided once, at submission, like ``mjx-mouse sweep`` does without
``--resume``.

Past one machine without a scheduler array (or with several GPUs per process),
``mjx-mouse sweep --distributed`` runs one JAX process per host (``jax.distributed``); see
``docs/performance.md``.
"""

from __future__ import annotations

from pathlib import Path

import submitit

from mjx_mouse import sweep as S
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.jaxsetup import enable_compilation_cache


class SweepTask(submitit.helpers.Checkpointable):
  """One array task; on preemption or timeout submitit requeues it with the same arguments
  (``Checkpointable``), and the rerun computes only the chunks without a marker."""

  def __call__(self, config: str, index: int, count: int) -> str:
    cfg = S.load_config(config)
    enable_compilation_cache()
    return str(S.run(cfg, resume=True, progress=False, process=(index, count)))


def submit(config: str | Path, tasks: int, folder: str | Path, cluster: str | None = None,
           resume: bool = False, **parameters) -> list:
  """Validates the config, then submits ``tasks`` array tasks; returns the submitit jobs.

  ``cluster``: ``None`` (Slurm if available, else local, submitit's choice), ``"slurm"``,
  ``"local"`` (one process per task on this machine) or ``"debug"`` (in this process).
  ``parameters`` go to ``executor.update_parameters`` (e.g. ``timeout_min=60,
  slurm_partition="gpu", gpus_per_node=1, cpus_per_task=8, slurm_array_parallelism=16``).
  """
  if not (isinstance(tasks, int) and tasks >= 1):
    raise ConfigError(f"tasks = {tasks!r}: must be an integer >= 1")
  config = str(Path(config).resolve())
  cfg = S.load_config(config)  # errors before anything is submitted
  S.check_output(cfg, S.plan(cfg), resume)
  executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
  parameters.setdefault("name", cfg.name)
  executor.update_parameters(**parameters)
  return executor.map_array(SweepTask(), [config] * tasks, list(range(tasks)), [tasks] * tasks)
