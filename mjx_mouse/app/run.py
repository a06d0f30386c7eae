"""``mjx-mouse run``: one tied-belt trial; gait summary, 1 ms traces (trace.npz), a plot and
summary.json (with the run specification, to re-simulate the trial exactly)."""

from __future__ import annotations

import functools
import json
import time

import jax
import numpy as np

from mjx_mouse.analysis import cells as AC, gait, plots
from mjx_mouse.app import ResultError, options_named
from mjx_mouse.config import bounds as B, spec as SP
from mjx_mouse.config.errors import UsageError
from mjx_mouse.config.output import check_dir
from mjx_mouse.core import muscles, rollout as R
from mjx_mouse.jaxsetup import enable_compilation_cache

# what to do about a failed run (otherwise: read its outputs)
RUN_ADVICE = {"too_short": "lengthen --duration or shorten --settle (at ~3 Hz a gait needs "
              "about 1 s of measured time)"}


# the run specification's keys that come from options, named as the options in a refusal
OPTIONS = {"protocol.duration_s": "--duration", "protocol.base_speed_m_per_min": "--belt-speed",
           "model.timestep_s": "--timestep", "model.backend": "--backend",
           "controller.file": "--controller", "controller.muscles": "--muscles"}


def main(args) -> int:
  with options_named(OPTIONS):  # validated once, by the specification
    spec = SP.RunSpec(protocol=SP.ProtocolSpec.tied(args.belt_speed, args.duration),
                      model=SP.ModelSpec(timestep_s=args.timestep, backend=args.backend),
                      controller=SP.ControllerSpec(file=args.controller, muscles=args.muscles,
                                                   reset_enabled=not args.no_reset),
                      sim=SP.SimSpec(record_every_s=1e-3))  # 1 ms traces
  speed, duration = spec.protocol.base_speed_m_per_min, spec.protocol.duration_s
  settle = B.check("time_s", args.settle, "--settle")
  if settle >= duration:
    raise UsageError(f"--settle = {settle!r}: must be below --duration = {duration!r}")
  out = check_dir("--out", args.out)

  enable_compilation_cache()

  hl, cfg, params, _ = SP.resolve(spec)
  t0 = time.time()
  state, trace = jax.jit(functools.partial(R.rollout, hl, cfg))(params)
  jax.block_until_ready(state)
  wall = time.time() - t0
  status = AC.run_status(bool(state.finite), jax.tree.map(np.asarray, state.recorder), duration,
                         t_start=settle)
  summary = gait.summary_from_trace(trace, bool(state.finite), t_start=settle)
  summary.update({"status": status, "belt_speed_m_per_min": speed, "duration_s": duration,
                  "timestep_s": hl.timestep, "backend": hl.backend, "wall_time_s": round(wall, 2)})
  out.mkdir(parents=True, exist_ok=True)
  np.savez_compressed(out / "trace.npz", **{k: np.asarray(v) for k, v in trace._asdict().items()})
  _, names = muscles.load_params(spec.files()[2])
  png = plots.plot_trial(trace, names, out / "trial")
  # the file also holds the run specification, to re-simulate this trial exactly
  (out / "summary.json").write_text(json.dumps({**summary, "run_spec": spec.to_dict()}, indent=1))
  if args.json:
    print(json.dumps(summary))
  else:
    f = summary
    print(f"tied belts {speed:g} m/min, {duration:g} s (measured after {settle:g} s), {status}")
    print(f"  stride frequency  {f['stride_frequency_hz']:.2f} Hz over {f['n_strides']} strides")
    print(f"  duty factor       left {f['duty_factor_left']:.2f}, right {f['duty_factor_right']:.2f}")
    print(f"  left-right phase  {f['relative_phase_rad']:.2f} rad (pi = alternation)")
    print(f"  step length       {1000 * f['step_length_m']:.1f} mm")
    print(f"  stance toe/belt   left {f['stance_toe_speed_ratio_left']:.2f}, "
          f"right {f['stance_toe_speed_ratio_right']:.2f}")
    print(f"  phase resets      {f.get('resets_per_stride', float('nan')):.2f} per stride")
    print(f"wrote {out / 'trace.npz'}, {png}, {out / 'summary.json'} ({wall:.1f} s)")
  if status in AC.FAILED:
    raise ResultError(f"status = {status!r}: {AC.STATUS_MEANING[status]}; " + RUN_ADVICE.get(
        status, f"the outputs in {out} show what happened"))
  return 0
