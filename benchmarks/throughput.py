"""Closed-loop throughput against batch size (a first cut of the issue-5 benchmark).

Runs the full closed loop (muscles + CPG + cerebellum + recorder + MJX) of a 1.5x split-belt
protocol for ``--duration`` seconds at each batch size and prints one table: compile time,
wall time, simulated env-steps per second. Writes the table as JSON with --out.

  python benchmarks/throughput.py --batches 1 4 16 --duration 0.5          # CPU smoke
  python benchmarks/throughput.py --batches 1 64 1024 4096 --duration 2    # GPU
"""

import argparse
import functools
import json
import time

import jax
import jax.numpy as jnp

from mjx_mouse import model, params as P, protocol, rollout as R


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
  ap.add_argument("--duration", type=float, default=0.5, help="simulated s per world")
  ap.add_argument("--out", default=None)
  a = ap.parse_args(argv)
  hl = model.load()
  base, sim = P.default_params()
  base = base._replace(protocol=protocol.split_belt(0.1, 1.5, 0.1, 1e6))
  cfg = R.SimConfig.from_table(sim, duration=a.duration, record_every=0)
  n_steps = cfg.n_steps(hl.timestep)
  rows = []
  print(f"device {jax.devices()[0].device_kind} | {n_steps} steps of {hl.timestep * 1e3:g} ms per world")
  print(f"{'batch':>6} {'compile s':>10} {'run s':>8} {'steps/s':>12} {'realtime x':>11}")
  for b in a.batches:
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (b,) + jnp.shape(x)), base)
    batch = P.replace(batch, "cpg.omega", jnp.linspace(18.5, 19.5, b)) if b > 1 else batch
    f = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))
    t0 = time.time()
    f = f.lower(batch).compile()
    t_compile = time.time() - t0
    jax.block_until_ready(f(batch))  # warm-up
    t0 = time.time()
    s, _ = f(batch)
    jax.block_until_ready(s)
    t_run = time.time() - t0
    sps = b * n_steps / t_run
    rows.append({"batch": b, "compile_s": t_compile, "run_s": t_run, "steps_per_s": sps,
                 "realtime_factor": b * a.duration / t_run, "finite": int(s.finite.sum())})
    print(f"{b:6d} {t_compile:10.1f} {t_run:8.2f} {sps:12.3g} {b * a.duration / t_run:11.1f}")
  if a.out:
    with open(a.out, "w") as fh:
      json.dump({"device": jax.devices()[0].device_kind, "timestep_s": hl.timestep,
                 "duration_s": a.duration, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
  main()
