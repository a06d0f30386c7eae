"""Clean-swing and gait numbers of controller files at tied belt speeds (tuning problem 3).

Each controller runs at every ``--speeds`` belt speed with its own ``[sim]`` table (smooth
pulses for tuned files), 1 ms traces; the per-trial numbers are those of
``studies/controller_search/search_range.py`` (``metrics``): stride frequency, duty factor, phase, toe
speed ratio, contact runs < 8 ms per stride (``flk``, worst leg; ``gait.flickers``), the lowest toe
height in the middle half of the swings (``clearance_min_mm``; tests/test_gait_range.py asks
> 1 mm), the shortest time from a flexion onset to the liftoff that follows (``lead_min_ms``,
negative: the toe left first; the test asks 5-50 ms) and hip-reflex resets per stride.

  python -m studies.tuning.clean_swing models/controller.toml runs/x/tuned.toml --out cs.json
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from mjx_mouse.core import model, params as P, protocol, rollout as R
from studies.controller_search import search_range as SR

KEYS = ("stride_frequency_hz", "duty_factor_left", "duty_factor_right", "relative_phase_rad",
        "stance_toe_speed_ratio_left", "stance_toe_speed_ratio_right", "flickers_per_stride",
        "clearance_min_mm", "lead_min_ms", "resets_per_stride")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("controllers", nargs="+")
  ap.add_argument("--speeds", default="3,6,9,12,15", help="tied belt speeds, m/min")
  ap.add_argument("--duration", type=float, default=5.0)
  ap.add_argument("--settle", type=float, default=2.0)
  ap.add_argument("--out", default=None)
  a = ap.parse_args(argv)
  speeds = [float(v) for v in a.speeds.split(",")]
  hl = model.load()
  every = max(1, int(round(1e-3 / hl.timestep)))
  toe = hl.mj_model.geom("toe_l").id
  consts = dict(settle=a.settle, flicker_from=0.5, radius=float(hl.mj_model.geom_size[toe, 0]),
                joint_lo=np.asarray(hl.joint_range)[0, :, 0],
                joint_hi=np.asarray(hl.joint_range)[0, :, 1])
  out = {}
  for f in a.controllers:
    base, sim = P.default_params(controller_file=f)
    cfg = R.SimConfig.from_table(sim, duration=a.duration, record_every=every)
    batch = P.stack([base._replace(protocol=protocol.tied(v / 60)) for v in speeds])
    t0 = time.time()
    st, tr = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))(batch)
    sims_batch = SR.trace_batch(consts, st, tr)
    rows = {}
    for k, v in enumerate(speeds):
      g = SR.metrics(sims_batch, k)
      rows[f"{v:g}"] = {n: g.get(n) for n in KEYS} | {"finite": bool(g.get("finite", True))}
    out[f] = {"smooth_pulses": bool(cfg.smooth_pulses), "wall_s": time.time() - t0, "speeds": rows}
    print(f"{f} ({'smooth' if cfg.smooth_pulses else 'rectangular'} pulses, "
          f"{time.time() - t0:.0f} s):")
    for v, g in rows.items():
      print(f"  {v:>4} m/min: {g['stride_frequency_hz']:.3f} Hz, duty {g['duty_factor_left']:.3f}/"
            f"{g['duty_factor_right']:.3f}, phase {g['relative_phase_rad']:.3f}, toe "
            f"{g['stance_toe_speed_ratio_left']:.3f}/{g['stance_toe_speed_ratio_right']:.3f}, flk "
            f"{g['flickers_per_stride']:.2f}, clearance {g['clearance_min_mm']:.2f} mm, lead "
            f"{g['lead_min_ms']:.1f} ms, resets/stride {g['resets_per_stride']:.2f}", flush=True)
  if a.out:
    Path(a.out).write_text(json.dumps({"argv": sys.argv[1:], "duration_s": a.duration,
                                       "settle_s": a.settle, "controllers": out}, indent=1,
                                      default=float))
  return 0


if __name__ == "__main__":
  sys.exit(main())
