"""Statistics over seeds ("individual mice"): mean, SD, bootstrap confidence intervals, exact
paired tests, and the reduction of a sweep dataset over its ``seed`` axis.

Everything is NaN-aware: a value that is NaN (a failed run, a metric undefined for that run) is
left out and the count ``n`` says how many values were used. Confidence intervals are
percentile bootstraps of the mean with a fixed random generator (:data:`BOOT_SEED`), so the
same numbers give the same interval on every machine.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import warnings

import numpy as np
import xarray as xr
from scipy import stats

CI_LEVEL = 0.95
N_BOOT = 10_000           # bootstrap resamples
BOOT_SEED = 20200214      # fixed generator of every bootstrap (the paper's arXiv date)
N_EXACT_MAX = 16          # sign-flip tests enumerate all 2^n flips up to this n
N_PERM = 200_000          # Monte Carlo flips above it (fixed generator)
STATS = ("mean", "sd", "ci_low", "ci_high", "n")


def finite(x) -> np.ndarray:
  x = np.asarray(x, float).ravel()
  return x[np.isfinite(x)]


def bootstrap_ci(x, level: float = CI_LEVEL, n_boot: int = N_BOOT, seed: int = BOOT_SEED,
                 stat=np.mean) -> tuple[float, float]:
  """Percentile bootstrap CI of ``stat`` (default the mean) of the finite values of ``x``.

  NaN with fewer than 2 values. With n values the resamples are drawn from
  ``numpy.random.default_rng(seed)``, so equal inputs give equal intervals. For very small n
  (< 5) a percentile bootstrap is narrower than the nominal level: read it with ``n``.
  """
  x = finite(x)
  if len(x) < 2:
    return float("nan"), float("nan")
  rng = np.random.default_rng(seed)
  idx = rng.integers(0, len(x), size=(n_boot, len(x)))
  boot = stat(x[idx], axis=1)
  a = (1.0 - level) / 2.0
  lo, hi = np.quantile(boot, [a, 1.0 - a])
  return float(lo), float(hi)


def describe(x, **kw) -> dict:
  """``{mean, sd, ci_low, ci_high, n}`` of the finite values of ``x`` (SD with ddof 1; NaN
  where undefined: no value, or one value for SD and CI)."""
  v = finite(x)
  n = len(v)
  lo, hi = bootstrap_ci(v, **kw)
  return {"mean": float(v.mean()) if n else float("nan"),
          "sd": float(v.std(ddof=1)) if n > 1 else float("nan"),
          "ci_low": lo, "ci_high": hi, "n": n}


def sign_flip_test(d, alternative: str = "two-sided", seed: int = BOOT_SEED) -> float:
  """p value of the mean of paired differences ``d`` (finite values) against 0 by flipping
  signs: exact (all 2^n flips) up to :data:`N_EXACT_MAX` values, else Monte Carlo with a fixed
  generator. ``alternative``: ``"greater"`` (mean > 0), ``"less"`` or ``"two-sided"``.
  Assumes d symmetric about 0 under the null. NaN without values; the smallest p is 2^-n.
  """
  d = finite(d)
  n = len(d)
  if n == 0:
    return float("nan")
  obs = d.mean()
  if n <= N_EXACT_MAX:
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
  else:
    rng = np.random.default_rng(seed)
    signs = np.vstack([np.ones(n), rng.choice((1.0, -1.0), size=(N_PERM - 1, n))])
  means = signs @ d / n
  tol = 1e-12 * max(1.0, float(np.abs(d).max()))
  if alternative == "greater":
    return float(np.mean(means >= obs - tol))
  if alternative == "less":
    return float(np.mean(means <= obs + tol))
  if alternative == "two-sided":
    return float(np.mean(np.abs(means) >= abs(obs) - tol))
  raise ValueError(f"alternative = {alternative!r}: one of 'greater', 'less', 'two-sided'")


def clopper_pearson(k: int, n: int, level: float = CI_LEVEL) -> tuple[float, float]:
  """Exact binomial CI of a proportion k / n (NaN for n = 0)."""
  if n == 0:
    return float("nan"), float("nan")
  ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="exact")
  return float(ci.low), float(ci.high)


def holm(p: list[float]) -> list[float]:
  """Holm-Bonferroni adjusted p values (NaN stays NaN and does not count)."""
  p = np.asarray(p, float)
  ok = np.flatnonzero(np.isfinite(p))
  out = np.full(p.shape, np.nan)
  order = ok[np.argsort(p[ok], kind="stable")]
  m = len(order)
  running = 0.0
  for i, j in enumerate(order):
    running = max(running, min(1.0, (m - i) * p[j]))
    out[j] = running
  return out.tolist()


# --- Sweep datasets ------------------------------------------------------------------------

def seed_metrics(metrics) -> list[str]:
  """The metrics worth a mean over seeds: all but the per-run fit codes and fit CIs."""
  return [m for m in metrics if not (m.endswith("_code") or m.endswith("_ci_low")
                                     or m.endswith("_ci_high"))]


def cell_metrics(ds) -> list[str]:
  """The per-cell variables of a sweep dataset (the dims of ``status``), except ``status``."""
  dims = set(ds["status"].dims)
  return [v for v in ds.data_vars if v != "status" and set(ds[v].dims) == dims]


def reduce_seeds(ds, metrics=None, dim: str = "seed"):
  """A sweep dataset reduced over its ``dim`` (seed) axis: for each metric ``NAME_mean``,
  ``NAME_sd``, ``NAME_ci_low``, ``NAME_ci_high`` (:func:`describe` of the ok seeds where the
  metric is defined) and ``NAME_n``; ``n_seeds`` (seeds run) and ``n_ok`` (status ok).
  Cells whose status is not ok never count (their metrics are NaN anyway)."""
  metrics = seed_metrics(metrics or cell_metrics(ds))
  if dim not in ds.dims:
    raise ValueError(f"dataset has no {dim!r} axis (axes: {list(ds.dims)})")
  ok = ds["status"] == 0
  rest = [d for d in ds["status"].dims if d != dim]
  shape = tuple(ds.sizes[d] for d in rest)
  coords = {d: ds[d] for d in rest}
  out = {}
  for m in metrics:
    da = ds[m].where(ok).transpose(*rest, dim)
    vals = np.asarray(da.values, float).reshape(-1, ds.sizes[dim])
    rows = [describe(v) for v in vals]
    for s in STATS:
      out[f"{m}_{s}"] = (rest, np.array([r[s] for r in rows], float).reshape(shape))
  out["n_seeds"] = (rest, np.full(shape, ds.sizes[dim]))
  out["n_ok"] = (rest, ok.sum(dim).transpose(*rest).values)
  red = xr.Dataset(out, coords=coords)
  red.attrs.update({k: v for k, v in ds.attrs.items() if isinstance(v, (str, int, float))})
  red.attrs["reduced_over"] = dim
  red.attrs["ci"] = (f"{int(100 * CI_LEVEL)} % percentile bootstrap of the mean over {dim}s, "
                     f"{N_BOOT} resamples, numpy default_rng({BOOT_SEED})")
  return red


def seed_table(ds, metrics=None, dim: str = "seed") -> str:
  """:func:`reduce_seeds` as a text table: one row per cell of the other axes, each metric as
  ``mean [ci_low, ci_high] n`` (asymmetries in ms)."""
  red = reduce_seeds(ds, metrics, dim)
  metrics = seed_metrics(metrics or cell_metrics(ds))
  rest = [d for d in ds["status"].dims if d != dim]
  lines = []
  head = [f"{d.split('.')[-1]:>8}" for d in rest] + ["ok/seeds"] + [
      (m[:-2] + "_ms" if m.endswith("_s") else m) for m in metrics]
  lines.append("  ".join(head))
  for idx in itertools.product(*[range(ds.sizes[d]) for d in rest]):
    sel = dict(zip(rest, idx))
    cell = red.isel(sel)
    row = [f"{float(ds[d].values[i]):8.4g}" for d, i in sel.items()]
    row.append(f"{int(cell['n_ok']):>3}/{int(cell['n_seeds']):<3}")
    for m in metrics:
      k = 1000.0 if m.endswith("_s") else 1.0
      mean, lo, hi, n = (float(cell[f"{m}_{s}"]) for s in ("mean", "ci_low", "ci_high", "n"))
      row.append(f"{k * mean:.3g} [{k * lo:.3g}, {k * hi:.3g}] n={int(n)}")
    lines.append("  ".join(row))
  lines.append(f"mean [{red.attrs['ci']}] n = ok seeds where the metric is defined")
  return "\n".join(lines)


# --- Per-stride series over seeds (figures) -------------------------------------------------

SPLIT_LABELS = ("early_split", "split", "late_split")
POST_LABELS = ("early_post", "post", "late_post")


def align_periods(values: list[np.ndarray], periods: list[np.ndarray],
                  times: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
  """Per-stride series of several seeds on one stride axis: the last baseline strides, the
  split strides from the first one and the post strides from the first one, each period cut to
  the shortest seed's (transition strides left out). ``values[i]``, ``periods[i]``,
  ``times[i]``: one limb's (K,) values, period labels (``experiment.period_labels``) and times
  (s) of seed i. Returns (mean time of each aligned stride over the seeds (s), (n_seeds, L)
  values)."""
  groups = (("baseline",), SPLIT_LABELS, POST_LABELS)
  pick = lambda arrs: [[np.asarray(a, float)[np.isin(p, g)] for a, p in zip(arrs, periods)]
                       for g in groups]
  pv, pt = pick(values), pick(times)
  nb, ns, npost = (min((len(a) for a in grp), default=0) for grp in pv)
  cut = lambda b, s, q: np.concatenate([b[len(b) - nb:], s[:ns], q[:npost]])
  rows = np.array([cut(*v) for v in zip(*pv)], float).reshape(len(values), nb + ns + npost)
  t = np.array([cut(*v) for v in zip(*pt)], float).reshape(rows.shape)
  with _quiet():
    return np.nanmean(t, axis=0), rows


def band(rows: np.ndarray, level: float = CI_LEVEL, n_boot: int = 2000) -> tuple:
  """Mean and percentile-bootstrap CI band of the mean over axis 0 (seeds), NaN-aware; one
  seed: the band is the line itself."""
  rows = np.asarray(rows, float)
  with _quiet():
    mean = np.nanmean(rows, axis=0)
  if rows.shape[0] < 2:
    return mean, mean.copy(), mean.copy()
  rng = np.random.default_rng(BOOT_SEED)
  idx = rng.integers(0, rows.shape[0], size=(n_boot, rows.shape[0]))
  with _quiet():
    boot = np.nanmean(rows[idx], axis=1)  # (n_boot, len)
    a = (1.0 - level) / 2.0
    lo, hi = np.nanquantile(boot, [a, 1.0 - a], axis=0)
  return mean, lo, hi


@contextlib.contextmanager
def _quiet():
  """No RuntimeWarning for all-NaN columns (a stride that no seed has)."""
  with warnings.catch_warnings():
    warnings.simplefilter("ignore", RuntimeWarning)
    yield


def fmt_ci(d: dict, scale: float = 1.0, digits: int = 3) -> str:
  """``mean [ci_low, ci_high]`` of a :func:`describe` dict (scaled), or ``n/a``."""
  if not d["n"] or not math.isfinite(d["mean"]):
    return "n/a"
  g = lambda v: f"{scale * v:.{digits}g}" if math.isfinite(v) else "nan"
  return f"{g(d['mean'])} [{g(d['ci_low'])}, {g(d['ci_high'])}]"
