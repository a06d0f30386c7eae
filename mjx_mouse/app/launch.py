"""``mjx-mouse launch``: a sweep as a job array through submitit (Slurm, or processes here)."""

from __future__ import annotations

import json

from mjx_mouse import launch as L
from mjx_mouse.config.errors import UsageError


def main(args) -> int:
  params = {}
  for kv in args.param:
    k, eq, v = kv.partition("=")
    if not eq or not k:
      raise UsageError(f"--param = {kv!r}: must be KEY=VALUE (a submitit parameter)")
    try:
      params[k] = json.loads(v)
    except json.JSONDecodeError:
      params[k] = v
  if args.tasks < 1:
    raise UsageError(f"--tasks = {args.tasks!r}: must be an integer >= 1")
  if args.timeout_min is not None:
    params["timeout_min"] = args.timeout_min
  jobs = L.submit(args.config, args.tasks, args.folder, cluster=args.cluster,
                  resume=args.resume, **params)
  print(f"submitted {len(jobs)} task(s): " + ", ".join(j.job_id for j in jobs)
        + f" (logs in {args.folder})")
  if args.wait:
    for j in jobs:
      print(f"task {j.job_id}: {j.result()}")
  return 0
