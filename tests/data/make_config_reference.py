"""Writes tests/data/config_reference.json: for every shipped config (configs/, configs/tuning/,
benchmarks/), what its loader builds, as plain data: the base RunSpec (``to_dict`` without file
hashes, paths relative to the repository), the axes, and a SHA-256 of the resolved params and
SimConfig of cells (sweeps: every cell, or the first and last of more than 64; experiments:
every cell; tune: every belt speed's run spec, with the TuneSpec's protocol, method, objective
and free parameters; controller files: the default run spec with that controller).
tests/test_config_schema.py compares the loaders of today against it.

Regenerate (the reference is what the loaders of d6653fd, the commit before the one-schema
change, build from the files of that commit; on a 2-core x86-64 CPU machine, ~30 s):
  git worktree add --detach /tmp/ref d6653fd
  cd /tmp/ref && PYTHONPATH=$PWD python /path/to/h8-schema/tests/data/make_config_reference.py \
    > /path/to/h8-schema/tests/data/config_reference.json
"""

import dataclasses
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

import mjx_mouse
from mjx_mouse import experiment as X, sweep as S
from mjx_mouse.config import spec as SP
from mjx_mouse.core import params as P
from mjx_mouse.tuning import TuneSpec

ROOT = Path(mjx_mouse.__file__).resolve().parent.parent
SWEEPS = ["configs/alpha_scan.toml", "configs/cpg.toml", "configs/learning_fit_human.toml",
          "configs/learning_fit_mouse.toml", "configs/learning_rules.toml",
          "configs/learning_rules_short.toml", "configs/learning_sensitivity.toml",
          "configs/learning_sensitivity_dense.toml", "configs/learning_sensitivity_gpu.toml",
          "configs/ratio_x_learning_rate.toml", "configs/ratio_x_learning_rate_100k.toml",
          "configs/ratio_x_learning_rate_4096.toml", "configs/ratio_x_learning_rate_short.toml",
          "benchmarks/gpu_check.toml", "benchmarks/sweep_4096_5s.toml"]
EXPERIMENTS = ["configs/paper.toml", "configs/paper_individuals.toml"]
CONTROLLERS = ["models/controller.toml",
               *sorted(f"models/controllers/{p.name}" for p in (ROOT / "models/controllers").glob("*.toml")),
               "studies/controller_search/start_search.toml"]
TUNES = ["configs/tune_gait.toml", "configs/tune_symmetry.toml",
         *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "configs/tuning").glob("**/*.toml"))]


def rel(v):
  """Absolute paths inside the repository as repository-relative ones (recursively)."""
  if isinstance(v, dict):
    return {k: rel(x) for k, x in v.items()}
  if isinstance(v, (list, tuple)):
    return [rel(x) for x in v]
  if isinstance(v, str) and v.startswith(str(ROOT) + "/"):
    return v[len(str(ROOT)) + 1:]
  if isinstance(v, float) and not np.isfinite(v):
    return repr(v)
  return v


# Spec fields (RunSpec.to_dict) and params leaves the reference's commit lacks, each with the
# value that reproduces its behaviour: left out at that value (any other value stays in, so a
# changed run still differs from the reference).
NEWER_FIELDS = {"protocol.split_speeds": "slow_at_base", "learning.spatial_alpha": None,
                "learning.spatial_retention": None}
NEWER_LEAVES = {"protocol.split_speeds": 0,  # 0: the slow belt at the base speed
                "cerebellum.spatial_alpha": 0.0,  # the spatial channel off
                "cerebellum.spatial_retention": 1.0}


def spec_dict(spec) -> dict:
  d = spec.to_dict()
  d.pop("files_sha256")
  for name, v in NEWER_FIELDS.items():
    part, key = name.split(".")
    if key in d[part] and d[part][key] == v:
      del d[part][key]
  return rel(d)


def resolved_sha(spec) -> str:
  """SHA-256 of a RunSpec's resolved params (every leaf's dtype, shape, bytes; the
  :data:`NEWER_LEAVES` at their old behaviour's value excepted) and SimConfig."""
  r = SP.resolve(spec)
  h = hashlib.sha256()
  for n in P.leaf_names(r.params):
    a = np.asarray(P.get(r.params, n))
    if n in NEWER_LEAVES and np.array_equal(a, NEWER_LEAVES[n]):
      continue
    h.update(f"{n}:{a.dtype}:{a.shape}:".encode() + a.tobytes())
  h.update(repr(r.sim).encode())
  return h.hexdigest()


def sweep_entry(cfg) -> dict:
  b = cfg.batch
  cells = range(b.n_cells) if b.n_cells <= 64 else (0, b.n_cells - 1)
  return {"base": spec_dict(b.base), "axes": rel({k: list(v) for k, v in b.axes.items()}),
          "name": cfg.name, "output": cfg.output, "chunk_memory_mb": cfg.chunk_memory_mb,
          "max_chunk_cells": cfg.max_chunk_cells,
          "resolved": {str(i): resolved_sha(b.cell(i)) for i in cells}}


def tune_entry(t) -> dict:
  """A TuneSpec as plain data: its parts, and every belt speed's run spec and resolved sha."""
  free = {n: {"lo": p.lo.tolist(), "hi": p.hi.tolist(), "x0": p.x0.tolist()}
          for n, p in t.free.items()}
  return rel({"output": t.output, "sim": dataclasses.asdict(t.sim),
              "method": dataclasses.asdict(t.method),
              "objective": {"name": t.objective.name, "targets": dict(t.objective.targets),
                            "weights": dict(t.objective.weights),
                            "scales": dict(t.objective.scales)},
              "success": dict(t.success), "free": free, "starts": t.starts,
              "start_spread": t.start_spread, "seed": t.seed, "precision": t.precision,
              "controller": t.controller, "solver_iterations": t.solver_iterations,
              "run_specs": [spec_dict(t.run_spec(speed=v)) for v in t.sim.speeds],
              "resolved": [resolved_sha(t.run_spec(speed=v)) for v in t.sim.speeds]})


def main():
  out = {}
  for f in SWEEPS:
    out[f] = sweep_entry(S.load_config(ROOT / f))
  for f in EXPERIMENTS:
    with tempfile.TemporaryDirectory() as tmp:
      e = sweep_entry(X.sweep_config(X.load_config(ROOT / f), tmp))
    out[f] = {"resolved": e["resolved"], "axes": e["axes"], "n_cells": len(e["resolved"])}
  for f in TUNES:
    out[f] = tune_entry(TuneSpec.from_toml(ROOT / f))
  for f in CONTROLLERS:
    out[f] = {"resolved": resolved_sha(SP.RunSpec(controller=SP.ControllerSpec(file=str(ROOT / f))))}
  json.dump(out, sys.stdout, indent=1, sort_keys=True)
  print()


if __name__ == "__main__":
  main()
