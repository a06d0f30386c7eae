"""Per-cell analysis of a batch of runs on the host: recorder buffers -> status, split-belt
metrics and per-stride parameters. The one analysis path of ``sweep`` (hence of ``experiment``)
and ``studies/reproducibility``.

Every cell is analysed by :func:`gait.recorder_strides`, :func:`status` and
:func:`gait.split_metrics` (float64, scipy's least squares for the adaptation fits), the same
analysis for every caller; :func:`analyse_batch` takes a whole chunk as arrays, so the sweep can
split a chunk over worker processes (``spawn``: this module imports
NumPy, SciPy and ``gait`` only, never JAX) while the device computes the next chunk.
"""

from __future__ import annotations

import time
import types

import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.core import recorder

# new statuses go at the end: stored datasets hold the index
STATUS = ("ok", "diverged", "no_gait", "buffer_overflow", "too_short")
MIN_STRIDES = 2  # complete strides (touchdown to touchdown) per leg a trial needs to be measured
STATUS_MEANING = {"ok": "a gait to the end", "diverged": "the state became non-finite (the "
                  "simulation diverged)", "no_gait": "a leg without touchdown for 1 s",
                  "buffer_overflow": "more strides than the recorder holds",
                  "too_short": f"a leg with fewer than {MIN_STRIDES} complete strides (touchdown "
                  "to touchdown) in the measured time: too short to measure a gait"}
# results that make `mjx-mouse run` / `experiment` exit 3
FAILED = ("diverged", "no_gait", "too_short")
NO_GAIT_S = 1.0  # a leg without touchdown for this long (s) means the gait broke down
METRICS = ("early_split_asym_s", "late_split_asym_s", "strides_to_adapt", "tau_adapt_strides",
           "aftereffect_s", "strides_to_deadapt", "baseline_asym_s", "late_post_asym_s",
           "n_split_strides", "n_post_strides",
           # fits that say why they give no value (gait.TAU_CODES), the bounded rule's model
           "tau_adapt_code", "tau_sat_strides", "tau_sat_ci_low", "tau_sat_ci_high",
           "tau_sat_code",
           # period-2 gaits per period (gait.lag1_autocorrelation of DS), stance per limb
           "ds_lag1_baseline", "ds_lag1_split", "ds_lag1_post",
           "period2_baseline", "period2_split", "period2_post",
           "late_split_stance_slow_s", "late_split_stance_fast_s")
STRIDE_VARS = gait.STRIDE_FIELDS
# the recorder buffers the analysis reads (recorder.RecorderState fields), (n, 2, K) each
RECORDER_FIELDS = recorder.BUFFERS


def status(finite: bool, rec, duration: float, t_start: float = 0.0) -> int:
  """Status index (:data:`STATUS`) of one run from its finiteness and (unbatched, NumPy)
  recorder; ``duration`` in s; the gait is measured from ``t_start`` (s) on."""
  if not finite:
    return STATUS.index("diverged")
  if bool(rec.overflow):
    return STATUS.index("buffer_overflow")
  touchdowns = [np.asarray(rec.td_t[leg]) for leg in range(2)]
  touchdowns = [t[np.isfinite(t)] for t in touchdowns]
  for t in touchdowns:
    if np.max(np.diff(np.concatenate([[0.0], t, [duration]]))) > NO_GAIT_S:
      return STATUS.index("no_gait")
  if any(np.sum(t >= t_start) - 1 < MIN_STRIDES for t in touchdowns):
    return STATUS.index("too_short")
  return STATUS.index("ok")


def run_status(finite: bool, rec, duration: float, t_start: float = 0.0) -> str:
  """Status name (:data:`STATUS`) of one run (:func:`status`): ``mjx-mouse run`` and scripts."""
  return STATUS[status(finite, rec, duration, t_start)]


def analyse_batch(rec: dict, finite: np.ndarray, fast: np.ndarray, t_split: np.ndarray,
                  t_post: np.ndarray, e_max: np.ndarray, duration: float) -> dict:
  """Status, metrics and per-stride parameters of n runs.

  ``rec``: the recorder buffers :data:`RECORDER_FIELDS` (n, 2, K) and ``overflow`` (n,);
  ``finite`` (n,) bool; per run its fast leg, split and post onsets (s) and teaching-signal
  bound (s). Returns ``status`` (n,) int8, every :data:`METRICS` (n,) float64 and every
  :data:`STRIDE_VARS` (n, 2, K) float64 with legs (slow, fast); metrics and strides NaN unless
  the status is ok.
  """
  n = len(finite)
  res = {name: np.full(n, np.nan) for name in METRICS}
  st_all = np.zeros(n, np.int8)
  strides = {}
  for c in range(n):
    one = types.SimpleNamespace(overflow=rec["overflow"][c],
                                **{k: rec[k][c] for k in RECORDER_FIELDS})
    s = gait.recorder_strides(one, fast=int(fast[c]))
    st = status(bool(finite[c]), one, duration)
    st_all[c] = st
    m = gait.split_metrics(s, 1, float(t_split[c]), float(t_post[c]), e_max=float(e_max[c]))
    for name in STRIDE_VARS:
      if name not in strides:
        strides[name] = np.full((n,) + np.shape(s[name]), np.nan)
    if st != 0:
      continue
    for name in METRICS:
      res[name][c] = m[name]
    for name in STRIDE_VARS:
      strides[name][c] = s[name]
  return {"status": st_all, **res, **strides}


def warm_up() -> None:
  """A first task for a worker process started early: unpickling it imports this module and,
  through :mod:`~mjx_mouse.analysis.gait`, SciPy's least squares and statistics, so that the
  worker is ready for the first chunk."""


def timed_analyse_batch(*args) -> tuple[dict, float]:
  """(:func:`analyse_batch` of ``args``, its CPU seconds): what a worker process runs (defined
  here, so that unpickling it imports this module, never JAX)."""
  t = time.process_time()
  return analyse_batch(*args), time.process_time() - t


def merge(parts: list[dict]) -> dict:
  """:func:`analyse_batch` results of consecutive slices -> one result."""
  return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def slices(n: int, parts: int) -> list[tuple[int, int]]:
  """[lo, hi) of ``parts`` near-equal consecutive slices of n cells (none empty)."""
  parts = max(1, min(parts, n))
  edges = [round(i * n / parts) for i in range(parts + 1)]
  return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]
