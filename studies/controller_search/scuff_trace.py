"""The contact edges around liftoff of one tied trial (left leg), with the joint angles, the CPG
phase and the toe's clearance and position at each edge, and the F-pulse onsets (phase wraps
or resets to 0): where the toe leaves the belt, comes back and leaves again.

  python -m studies.controller_search.scuff_trace 6 > studies/controller_search/records/scuff_default_6.txt
  python -m studies.controller_search.scuff_trace 6 --controller models/controllers/stance_hold_3_15.toml
"""

import argparse
import functools

import jax
import numpy as np

from mjx_mouse.core import model, params as P, protocol, rollout as R


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("speed", type=float, help="tied belt speed, m/min")
  ap.add_argument("--controller", default=None)
  ap.add_argument("--duration", type=float, default=3.0)
  ap.add_argument("--from-s", type=float, default=1.5)
  a = ap.parse_args(argv)
  hl = model.load()
  base, sim = P.default_params(controller_file=a.controller)
  p = base._replace(protocol=protocol.tied(a.speed / 60))
  cfg = R.SimConfig.from_table(sim, duration=a.duration, record_every=1)
  st, tr = jax.jit(functools.partial(R.rollout, hl, cfg))(p)
  tr = jax.tree.map(np.asarray, tr)
  t, c, ph, ang = tr.time, tr.contact[:, 0].astype(int), tr.phase[:, 0], tr.angles[:, 0]
  print(f"controller {a.controller or 'models/controller.toml'}, tied {a.speed:g} m/min, left leg, "
        f"every physics step ({hl.timestep * 1e3:g} ms), from {a.from_s:g} s; resets {tr.n_resets[-1]}")
  e = np.flatnonzero(np.diff(c)) + 1
  e = e[t[e] > a.from_s]
  w = np.flatnonzero(np.diff(ph) < -np.pi) + 1
  w = w[t[w] > a.from_s]
  print("F onsets (phase back to 0), ms:", " ".join(f"{1e3 * t[k]:.2f}" for k in w[:6]))
  for k in e[:12]:
    print(f"t {1e3 * t[k]:8.2f} ms  contact {c[k]}  hip {np.rad2deg(ang[k, 0]):6.1f}  knee "
          f"{np.rad2deg(ang[k, 1]):7.1f}  ankle {np.rad2deg(ang[k, 2]):6.1f} deg  phase {ph[k]:.3f} rad  "
          f"clearance {1e3 * tr.clearance[k, 0]:7.3f} mm  toe x {1e3 * tr.toe[k, 0, 0]:6.1f} mm")


if __name__ == "__main__":
  main()
