"""``mjx-mouse sweep``: a batched parameter sweep from a TOML config, chunk by chunk into a Zarr
store (``--resume`` computes what is missing; ``--dry-run`` plans and estimates only)."""

from __future__ import annotations

import sys

import jax

from mjx_mouse import sweep as S
from mjx_mouse.app import ResultError
from mjx_mouse.config.errors import ConfigError, UsageError
from mjx_mouse.config.output import check_dir
from mjx_mouse.jaxsetup import enable_compilation_cache


# Rough throughput used by --dry-run (closed-loop env-steps/s, batched), measured on the 2-core
# CPU machine: configs/ratio_x_learning_rate_short.toml, 512 cells x 36000 steps in 7 min 57 s
# (chunks of ~100 cells); no GPU calibration yet.
CPU_STEPS_PER_S = 3.8e4
# Cold compilation (empty cache) of a sweep's closed loop, measured on that machine: 382 s for
# the 4-cell, 5 s sweep of tests/conftest.py (SWEEP_CONFIG: init and a 4000-step segment), with
# the machine shared (load average about 12 on its 2 cores). Long protocols and other segment
# lengths compile more; from the persistent compilation cache it takes seconds.
CPU_COMPILE_S = 382


def main(args) -> int:
  process = None
  if args.process is not None:
    i, _, n = args.process.partition("/")
    if not (i.isdigit() and n.isdigit() and 0 <= int(i) < int(n)):
      raise UsageError(f"--process = {args.process!r}: must be INDEX/COUNT with 0 <= INDEX < COUNT")
    process = (int(i), int(n))
  if args.distributed:  # before anything touches JAX: loading a config already creates arrays
    jax.distributed.initialize()  # cluster auto-detection (SLURM, Open MPI, ...) or JAX_* env
  cfg = S.load_config(args.config)  # ConfigError is a UsageError
  out = check_dir("sweep.output", cfg.output, ConfigError)
  enable_compilation_cache()
  pl = S.plan(cfg)
  msg = sys.stderr if args.json else sys.stdout
  print(f"{cfg.name}: {pl['n_cells']} cells ("
        + " x ".join(f"{len(v)} {k}" for k, v in cfg.axes.items()) + f"), chunks of "
        f"{pl['chunk']} on {pl['devices']} device(s): {pl['n_chunks']} chunks; about "
        f"{pl['bytes_per_cell'] / 2**20:.2f} MiB per cell, {pl['chunk'] * pl['bytes_per_cell'] / 2**30:.2f} "
        f"GiB per chunk (budget {pl['budget_bytes'] / 2**30:.2f} GiB: {pl['budget_source']}); "
        f"{pl['steps']} steps per cell", file=msg)
  if args.max_chunks is not None and args.max_chunks < 1:
    raise UsageError(f"--max-chunks = {args.max_chunks!r}: must be an integer >= 1")
  if args.dry_run:
    S.check_output(cfg, pl, resume=True)  # refuses an output holding another config's sweep
    done, n_chunks = S.chunks_done(out, pl)
    print(f"output {out}: writable; " + (f"{done} of {n_chunks} chunks there (--resume "
          "computes the rest)" if done else "no chunks yet"), file=msg)
    if jax.default_backend() == "cpu":
      eta = pl["n_cells"] * pl["steps"] / CPU_STEPS_PER_S
      print(f"estimated time on this CPU: {eta / 60:.1f} min, from {CPU_STEPS_PER_S:.3g} "
            "steps/s (calibrated on a 2-core CPU machine); compile: about "
            f"{CPU_COMPILE_S / 60:.0f} min on a 2-core CPU with a cold compilation cache "
            "(measured on a shared machine), more for long protocols, seconds from the cache",
            file=msg)
    else:
      print("estimated time: no calibration for this backend yet", file=msg)
    return 0
  path = S.run(cfg, resume=args.resume, progress=not args.no_progress, process=process, pl=pl,
               stop_after=args.max_chunks, log=print)
  if path.name != S.STORE_NAME:
    print(f"this process's chunks are in {path / S.STORE_NAME}; chunks of other processes (or a "
          "later --resume) are still missing")
    return 0
  print(f"wrote {path}")
  if args.netcdf:
    print(f"wrote {S.export_netcdf(path)}")
  counts = S.status_counts(path)
  n = sum(counts.values())
  failed = {k: v for k, v in counts.items() if k != "ok" and v}
  if failed:
    what = ", ".join(f"{v} {k}" for k, v in failed.items())
    if counts.get("ok", 0) == 0:
      raise ResultError(f"status: all {n} cells failed ({what}); see {path}")
    print(f"note: {sum(failed.values())} of {n} cells not ok ({what}); their metrics are NaN",
          file=sys.stderr)
  return 0
