"""Fitting the retention and two-rate learning rules to reference curves (NumPy, outside jit).

The learning loop is a map per update: the error e_n = F(d_n) that the body produces with the
cerebellar output held at d = y_fast - y_slow (measured per ratio by
``configs/learning_sensitivity*.toml``: the plant), and the rule's update of the fast leg's
processes x_k <- a_k x_k + b_k e (the slow leg mirrors it, so d = 2 (x_1 + x_2);
``core/cerebellum.py``). :func:`simulate` runs that map for many parameter sets at once (the
surrogate of the full simulation; its validity is checked against full runs in
docs/learning.md), :func:`fit` grids the parameters and refines the best grid point by least
squares. Targets (``models/learning_targets.toml``): the human two-rate reference curve and a
mouse-like DS adaptation, both per stride and normalised by the first split error.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares

from mjx_mouse.paths import MODELS_DIR

TARGETS_FILE = MODELS_DIR / "learning_targets.toml"


def targets(path: str | Path = TARGETS_FILE) -> dict:
  with open(path, "rb") as f:
    return tomllib.load(f)


def human_reference(t: dict | None = None) -> dict:
  """The reference two-rate model's protocol (baseline p = 0, split p = 1, washout p = 0):
  ``e`` and ``learned`` (x_f + x_s) per stride, and the split / washout slices."""
  t = (t or targets())["human_two_rate"]
  nb, ns, nw = t["baseline_strides"], t["split_strides"], t["washout_strides"]
  p = np.concatenate([np.zeros(nb), np.ones(ns), np.zeros(nw)])
  xf = xs = 0.0
  e, x = np.empty_like(p), np.empty_like(p)
  for i, pi in enumerate(p):
    e[i] = pi - (xf + xs)
    xf = t["a_fast"] * xf + t["b_fast"] * e[i]
    xs = t["a_slow"] * xs + t["b_slow"] * e[i]
    x[i] = xf + xs
  return {"e": e, "learned": x, "split": slice(nb, nb + ns), "washout": slice(nb + ns, None),
          "fit": np.concatenate([e[nb:nb + ns], e[nb + ns:]]), "n_split": ns, "n_washout": nw}


def mouse_reference(t: dict | None = None, key: str = "mouse_ds") -> dict:
  """A mouse-like target (``key``: ``mouse_ds`` temporal, ``mouse_spatial`` spatial): split
  c + (1 - c) e^{-n / tau}, washout -(1 - c) e^{-n / tau}."""
  t = (t or targets())[key]
  ns, nw, tau, c = t["split_strides"], t["washout_strides"], t["tau_strides"], t["residual"]
  split = c + (1 - c) * np.exp(-np.arange(ns) / tau)
  wash = -(1 - c) * np.exp(-np.arange(nw) / tau)
  return {"fit": np.concatenate([split, wash]), "n_split": ns, "n_washout": nw,
          "ratio": t["ratio"]}


class Plant(NamedTuple):
  """e(d) (s) at the split ratio and at tied belts on a grid of d = y_fast - y_slow (rad)."""
  d: np.ndarray
  e_split: np.ndarray
  e_tied: np.ndarray
  ratio: float

  def e0(self) -> float:
    """The split error at d = 0 (s): the normaliser of the curves."""
    return float(np.interp(0.0, self.d, self.e_split))


def _interp(d: np.ndarray, grid: np.ndarray, e: np.ndarray) -> np.ndarray:
  """Linear interpolation of e(grid) at d, extended linearly past both ends."""
  out = np.interp(d, grid, e)
  lo = (e[1] - e[0]) / (grid[1] - grid[0])
  hi = (e[-1] - e[-2]) / (grid[-1] - grid[-2])
  out = np.where(d < grid[0], e[0] + lo * (d - grid[0]), out)
  return np.where(d > grid[-1], e[-1] + hi * (d - grid[-1]), out)


def plant_from_curves(curves: list[dict], ratio: float) -> Plant:
  """A Plant from ``sensitivity_curves.json`` curves (``studies/learning_tables``)."""
  by = {round(c["ratio"], 6): c for c in curves}
  s, t = by[round(ratio, 6)], by[1.0]
  d = np.asarray(s["d"], float)
  dt = np.asarray(t["d"], float)
  # the tied curve on the split grid, odd-extended to negative d (tied belts are symmetric)
  et = np.asarray(t["e_mean"], float)
  full_d = np.concatenate([-dt[::-1][:-1], dt]) if dt[0] == 0 else dt
  full_e = np.concatenate([-et[::-1][:-1], et]) if dt[0] == 0 else et
  return Plant(d=d, e_split=np.asarray(s["e_mean"], float),
               e_tied=_interp(d, full_d, full_e), ratio=ratio)


def simulate(plant: Plant, a1, b1, a2=1.0, b2=0.0, n_split: int = 400, n_washout: int = 400,
             updates_per_stride: int = 1, e_max: float = math.inf) -> np.ndarray:
  """Errors per stride (..., n_split + n_washout) / e0 for parameter arrays broadcast together
  (b in rad/s, a per update); the error of a stride is the one before its updates."""
  a1, b1, a2, b2 = np.broadcast_arrays(*(np.asarray(v, float) for v in (a1, b1, a2, b2)))
  x1 = np.zeros(a1.shape)
  x2 = np.zeros(a1.shape)
  out = np.empty(a1.shape + (n_split + n_washout,))
  e0 = plant.e0()
  for n in range(n_split + n_washout):
    e_of = plant.e_split if n < n_split else plant.e_tied
    for u in range(updates_per_stride):
      e = _interp(2 * (x1 + x2), plant.d, e_of)
      if u == 0:
        out[..., n] = e / e0
      s = e if not math.isfinite(e_max) else e_max * np.tanh(e / e_max)
      x1 = a1 * x1 + b1 * s
      x2 = a2 * x2 + b2 * s
  return out


RULES = ("retention", "two_rate")


def _unpack(kind: str, p) -> tuple:
  if kind == "retention":
    return p[0], p[1], 1.0, 0.0
  return tuple(p)


def fit(plant: Plant, target: np.ndarray, n_split: int, n_washout: int, kind: str = "two_rate",
        grid: dict | None = None, updates_per_stride: int = 1) -> dict:
  """Grid, then least squares from the best grid point, of the rule's parameters to ``target``
  (per stride, / e0): retention (a, b) or two-rate (a_fast, b_fast, a_slow, b_slow). Returns
  the parameters, the RMS error (units of e0) of the grid optimum and of the refined fit, and
  the model curve."""
  if grid is None:
    if kind == "retention":
      grid = {"a": 1 - np.geomspace(1e-5, 0.2, 24), "b": np.geomspace(1e-3, 3.0, 30)}
    else:
      grid = {"a_fast": 1 - np.geomspace(0.01, 0.5, 8), "b_fast": np.geomspace(0.02, 3.0, 10),
              "a_slow": 1 - np.geomspace(1e-4, 0.02, 8), "b_slow": np.geomspace(0.002, 0.5, 10)}
  names = list(grid)
  mesh = np.meshgrid(*grid.values(), indexing="ij")
  flat = [m.ravel() for m in mesh]
  model = simulate(plant, *_unpack(kind, flat), n_split=n_split, n_washout=n_washout,
                   updates_per_stride=updates_per_stride)
  rms = np.sqrt(np.nanmean((model - target) ** 2, axis=-1))
  rms = np.where(np.isfinite(rms), rms, np.inf)
  best = int(np.argmin(rms))
  p0 = np.array([f[best] for f in flat])
  lo = np.array([0.0 if n.startswith("a") else 0.0 for n in names])
  hi = np.array([1.0 if n.startswith("a") else 100.0 for n in names])

  def resid(p):
    m = simulate(plant, *_unpack(kind, p), n_split=n_split, n_washout=n_washout,
                 updates_per_stride=updates_per_stride)
    return m - target

  r = least_squares(resid, np.clip(p0, lo + 1e-12, hi - 1e-12), bounds=(lo, hi),
                    x_scale="jac", diff_step=1e-6)
  curve = resid(r.x) + target
  return {"kind": kind, "names": names, "grid_best": dict(zip(names, p0.tolist())),
          "grid_rms": float(rms[best]), "params": dict(zip(names, r.x.tolist())),
          "rms": float(np.sqrt(np.mean(r.fun ** 2))), "curve": curve,
          "grid_size": int(len(flat[0])), "ratio": plant.ratio, "e0_s": plant.e0()}


def loop_gain(b: float, g: float) -> float:
  """The per-update gain 2 b g of a process with rate b (rad/s) on a plant of slope g (s/rad)."""
  return 2.0 * b * g


def rule_keys(fitted: dict) -> dict:
  """``[learning]`` keys of a fitted rule (one update per stride, linear teaching signal)."""
  p = fitted["params"]
  if fitted["kind"] == "retention":
    return {"once_per_stride": True, "retention": p["a"], "alpha": p["b"]}
  return {"once_per_stride": True, "retention": p["a_fast"], "alpha": p["b_fast"],
          "retention_slow": p["a_slow"], "alpha_slow": p["b_slow"]}
