"""The sweep's per-cell analysis on the host (mjx_mouse.analysis.cells), on hand-made recorder
buffers: status, metrics NaN unless ok, and slices of a chunk that merge back to it."""

import types

import numpy as np

from mjx_mouse.analysis import cells

K = 64  # strides per leg in the buffers


def _rec(n):
  """Recorder buffers of n runs without a stride."""
  rec = {k: np.full((n, 2, K), np.nan) for k in cells.RECORDER_FIELDS}
  rec["overflow"] = np.zeros(n, bool)
  return rec


def test_status_names_the_failure():
  ok = types.SimpleNamespace(overflow=False, td_t=np.tile(np.arange(0.3, 5.0, 0.3), (2, 1)))
  assert cells.STATUS[cells.status(True, ok, 5.0)] == "ok"
  assert cells.STATUS[cells.status(False, ok, 5.0)] == "diverged"
  full = types.SimpleNamespace(overflow=True, td_t=ok.td_t)
  assert cells.STATUS[cells.status(True, full, 5.0)] == "buffer_overflow"
  gap = ok.td_t.copy()
  gap[1, 5:] = np.nan  # the right leg stops stepping after 1.5 s
  assert cells.STATUS[cells.status(True, types.SimpleNamespace(overflow=False, td_t=gap),
                                   5.0)] == "no_gait"


def test_failed_cells_have_nan_metrics_and_slices_merge_back():
  n = 3
  rec = _rec(n)
  finite = np.array([False, True, True])
  args = (rec, finite, np.ones(n, int), np.full(n, 2.0), np.full(n, 4.0), np.full(n, 0.05), 5.0)
  whole = cells.analyse_batch(*args)
  assert [cells.STATUS[s] for s in whole["status"]] == ["diverged", "no_gait", "no_gait"]
  assert whole["status"].dtype == np.int8
  for m in cells.METRICS:
    assert whole[m].shape == (n,) and np.all(np.isnan(whole[m])), m
  for v in cells.STRIDE_VARS:
    assert whole[v].shape[:2] == (n, 2) and np.all(np.isnan(whole[v])), v
  assert cells.slices(5, 2) == [(0, 2), (2, 5)] and cells.slices(2, 8) == [(0, 1), (1, 2)]
  parts = [cells.analyse_batch(*({k: v[a:b] for k, v in rec.items()}, finite[a:b],
                                 *(x[a:b] for x in args[2:6]), 5.0))
           for a, b in cells.slices(n, 2)]
  merged = cells.merge(parts)
  assert merged.keys() == whole.keys()
  for k in whole:
    np.testing.assert_array_equal(merged[k], whole[k], err_msg=k)
