"""Lead of the F pulse onset (phase crossing cpg.onset[0]) against each liftoff after 2 s, from
mjx-mouse run traces: t_liftoff - t_last_onset_before (the xfail test asks 5-50 ms) and the time
from each liftoff to the next onset (positive: the toe leaves before F starts).

  python -m studies.flexion_lead runs/run_V/trace.npz [...]
"""
import sys

import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.core import params as P


def liftoff_to_next(path, crossings):
  """ms from each liftoff after 2 s to the next index of ``crossings(phase of one leg)``."""
  d = np.load(path); t, c, ph = d['time'], d['contact'], d['phase']
  after = []
  for leg in range(2):
    at, new = gait.transitions(c[:, leg], 10)
    on = crossings(ph[:, leg])
    for lo in at[~new][t[at[~new]] >= 2.0]:
      nxt = on[on >= lo]
      if nxt.size: after.append(t[nxt[0]] - t[lo])
  return np.array(after) * 1e3


def main(paths) -> None:
  f_on = float(np.asarray(P.default_params()[0].cpg.onset)[0])
  for path in paths:
    a = liftoff_to_next(path, lambda p: np.flatnonzero((p[:-1] < f_on) & (p[1:] >= f_on)) + 1)
    print(path, f"f_on={f_on:.3f} liftoff-to-F-onset ms: min {a.min():.1f} max {a.max():.1f} median {np.median(a):.1f} n {a.size}")
  # also: liftoff to the next phase reset/wrap (phase back to 0), as clean_swing.py's lead
  for path in paths:
    a = liftoff_to_next(path, lambda p: np.flatnonzero(np.diff(p) < -np.pi) + 1)
    print(path, f"liftoff-to-reset ms: min {a.min():.1f} max {a.max():.1f} n {a.size}")


if __name__ == "__main__":
  main(sys.argv[1:])
