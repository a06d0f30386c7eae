"""``mjx-mouse bench``: throughput of the closed loop against bare MJX and MuJoCo C; a table,
bench.csv / bench.json (written after every row) and a plot."""

from __future__ import annotations

from mjx_mouse import bench as BN
from mjx_mouse.config import bounds as B, spec as SP
from mjx_mouse.config.errors import UsageError
from mjx_mouse.config.output import check_dir
from mjx_mouse.jaxsetup import enable_compilation_cache


def main(args) -> int:
  for opt, values in (("--batches", args.batches), ("--cpu-batch", [args.cpu_batch]),
                      ("--variant-batch", [args.variant_batch])):
    for b in values:
      B.check("batch", b, opt)
  B.check("duration_s", args.duration, "--duration")
  B.check("repeats", args.repeats, "--repeats")
  kinds = args.kinds
  backends = [SP.check_backend("--backend", b) for b in args.backend]
  variants = [BN.Variant()]
  for text in args.variant:
    try:
      v = BN.Variant.parse(text)
    except ValueError as e:
      raise UsageError(f"--variant = {text!r}: {e}") from None
    for field, name in (("iterations", "solver_iterations"), ("ls_iterations", "solver_iterations"),
                        ("muscle_substeps", "muscle_substeps"), ("timestep", "timestep_s"),
                        ("unroll", "scan_unroll")):
      if getattr(v, field) is not None:
        B.check(name, getattr(v, field), f"--variant {v.name}:{field}")
    variants.append(v)
  out = check_dir("--out", args.out)
  enable_compilation_cache()
  env = BN.environment()
  env.update({"duration_s": args.duration, "repeats": args.repeats})
  print(f"{env['device']} ({env['backend']}, {env['n_devices']} device(s)), jax {env['jax']}, "
        f"mujoco {env['mujoco']}, {env['host_cpus']} host CPUs; {args.duration:g} s simulated "
        f"per world at dt = {env['timestep_s'] * 1e3:g} ms", flush=True)
  rows = []

  def add(r):
    rows.append(r)
    print(BN.format_table([r]).splitlines()[1], flush=True)
    BN.write(rows, env, out)  # keep what is done if the run is cut short

  print(BN.format_table([]), flush=True)
  if "mujoco_c" in kinds:
    add(BN.mujoco_c(args.cpu_batch, args.duration, repeats=args.repeats))
  for v in variants:
    for b in (args.batches if v.name == "default" else [args.variant_batch]):
      for be in backends:
        if "bare" in kinds:
          add(BN.bare_mjx(b, args.duration, v, args.repeats, be))
        if "replay" in kinds:
          add(BN.replay_mjx(b, args.duration, v, args.repeats, be))
        if "closed" in kinds:
          add(BN.closed_loop(b, args.duration, v, args.repeats, be))
  if args.memory_check and "closed" in kinds:
    for d in (args.duration, 4 * args.duration):
      r = BN.closed_loop(args.variant_batch, d, BN.Variant(name=f"mem {d:g}s"), 1, backends[0])
      add(r)
  print("\n" + BN.format_table(rows))
  BN.write(rows, env, out)
  png = BN.plot(rows, env, out / "throughput")
  print(f"wrote {out / 'bench.csv'}, {out / 'bench.json'}, {png}")
  return 0
