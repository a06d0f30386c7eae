"""The one table of bounds for every numeric option and config value.

Command-line options (``mjx-mouse run --duration``), config keys (``[protocol] duration_s``) and
sweepable parameters (``protocol.ratio`` in ``[fixed]`` / ``[axes]``) are checked against the
same :data:`BOUNDS` entry with :func:`check`, which raises the one-line error
``"KEY = VALUE: must be ALLOWED"`` (a :class:`~mjx_mouse.config.errors.UsageError`, or the
``error`` given, e.g. ``ConfigError`` for config files). NaN is never inside a bound; +inf only
where the upper bound is inf and closed (``e_max_s``: the linear learning rule).

:data:`PARAMS` maps dotted parameter names to bounds in the parameters' SI units, derived from
:data:`BOUNDS` (``protocol.base_speed`` in m/s from ``belt_speed_m_per_min``). Parameters not
listed there need only be finite. :data:`PARAMETER_FILES` bounds the other keys of the controller
and muscle files.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjx_mouse.config.errors import UsageError

INF = math.inf


@dataclasses.dataclass(frozen=True)
class Bound:
  """Allowed values: ``lo`` <(=) x <(=) ``hi`` in ``unit``, elementwise for lists."""
  lo: float
  hi: float
  unit: str = ""
  doc: str = ""             # what it is, and which options / keys use it
  lo_open: bool = False     # lo itself not allowed
  hi_open: bool = False     # hi itself not allowed (hi = inf with hi_open: finite only)
  integer: bool = False     # Python / TOML integers only (no bool, no 2.0)
  even: bool = False

  def ok(self, value) -> bool:
    """True if ``value`` (a number or a list / array of numbers) lies inside, elementwise."""
    if isinstance(value, (bool, str, type(None), dict)):
      return False
    try:
      a = np.asarray(value)
    except (TypeError, ValueError):  # ragged lists
      return False
    if a.dtype == bool or a.dtype.kind not in ("iuf" if not self.integer else "iu"):
      return False
    a = a.astype(float)
    inside = (a > self.lo if self.lo_open else a >= self.lo) & (
        a < self.hi if self.hi_open else a <= self.hi)
    if self.even:
      inside &= np.mod(a, 2) == 0
    return bool(np.all(inside))  # NaN compares False

  def allowed(self) -> str:
    """What is allowed, in words: ``'> 0 and <= 0.002 s'``, ``'an integer >= 1'``."""
    conds = []
    if self.lo > -INF:
      conds.append(f"{'>' if self.lo_open else '>='} {_num(self.lo)}")
    if self.hi < INF:
      conds.append(f"{'<' if self.hi_open else '<='} {_num(self.hi)}")
    kind = ("an even integer" if self.even else "an integer" if self.integer else
            "a finite number" if self.hi == INF and self.hi_open or self.lo == -INF else "")
    text = " ".join(filter(None, [kind, " and ".join(conds), self.unit]))
    return text + (", or inf" if self.hi == INF and not self.hi_open else "")

  def scaled(self, factor: float, unit: str) -> "Bound":
    """The same bound in another unit (x_new = factor * x)."""
    return dataclasses.replace(self, lo=self.lo * factor, hi=self.hi * factor, unit=unit)


def _num(x: float) -> str:
  return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


BOUNDS: dict[str, Bound] = {
    # times: up to 30 min, so that a mouse split-belt session (25 min: configs/carey.toml) fits;
    # below 2048 s a float32 time resolves 0.12 ms, half the model's 0.25 ms timestep
    "duration_s": Bound(0, 1800, "s", "simulated length: run --duration, [protocol] "
                        "duration_s, bench --duration", lo_open=True),
    "time_s": Bound(0, 1800, "s", "a time in the trial: run --settle, [protocol] t_split_s / "
                    "t_post_s, [tune] settle_s, [sim] truncate_s, render --t-split / "
                    "--t-post / --start / --end"),
    "timestep_s": Bound(0, 2e-3, "s", "physics timestep: run --timestep, [model] timestep_s, "
                        "bench --variant timestep=; above 2 ms contacts and muscles are not "
                        "resolved", lo_open=True),
    # belts
    "belt_speed_m_per_min": Bound(0, 120, "m/min", "tied belt speed: run / render "
                                  "--belt-speed, [protocol] base_speed_m_per_min, [tune] "
                                  "belt_speeds_m_per_min", lo_open=True),
    "speed_ratio": Bound(1, 10, "", "fast / slow belt speed: render --ratio, [runs] ratio, "
                         "[protocol] ratio"),
    # learning rule
    "alpha_rad_per_s": Bound(0, 100, "rad/s", "learning rate alpha: render --alpha, "
                             "[learning] alpha / alpha_slow"),
    "y_max_rad": Bound(0, 10, "rad", "bound of the cerebellar output y: [learning] y_max",
                       lo_open=True),
    "e_max_s": Bound(0, INF, "s", "bound of the teaching signal: [learning] e_max (inf or "
                     "omitted: the paper's linear rule)", lo_open=True),
    "retention": Bound(0, 1, "", "retention a of a learning process per update (1: no "
                       "forgetting): [learning] retention / retention_slow / "
                       "spatial_retention", lo_open=True),
    "t_ref_s": Bound(0, 10, "s", "reference stride period of the normalised error: "
                     "[learning] t_ref", lo_open=True),
    "spatial_alpha_rad_per_m": Bound(0, 1000, "rad/m", "rate of the spatial channel: hip-"
                                     "threshold shift per m of step-length asymmetry per "
                                     "stride: [learning] spatial_alpha"),
    "split_share": Bound(-2, 2, "", "share of the cerebellar output y added to the flexion "
                         "duration / E1 onset: [learning] split_flexion / split_e1"),
    # numerics
    "muscle_substeps": Bound(1, 64, "", "l_CE sub-steps per physics step: [sim] "
                             "muscle_substeps, bench --variant muscle_substeps=", integer=True),
    "scan_unroll": Bound(1, 256, "", "lax.scan unroll: [sim] scan_unroll, bench --variant "
                         "unroll=", integer=True),
    "solver_iterations": Bound(1, 100, "", "constraint solver (line-search) iterations: [model] "
                               "solver_iterations / ls_iterations, bench --variant iterations= / "
                               "ls_iterations=", integer=True),
    "chunk_memory_mb": Bound(0, INF, "MiB", "memory budget per sweep chunk: [sweep] "
                             "chunk_memory_mb", lo_open=True, hi_open=True),
    "max_chunk_cells": Bound(1, 2**24, "", "largest sweep chunk in cells: [sweep] "
                             "max_chunk_cells", integer=True),
    "batch": Bound(1, 2**24, "", "worlds per batch: bench --batches / --cpu-batch / "
                   "--variant-batch", integer=True),
    "repeats": Bound(1, 1000, "", "timed runs: bench --repeats", integer=True),
    # video
    "fps": Bound(0, 120, "frames/s", "video frame rate: render --fps", lo_open=True),
    "playback": Bound(0, 10, "simulated s per video s", "render --playback", lo_open=True),
    "pixels": Bound(32, 3840, "px", "video size: render --width / --height", integer=True,
                    even=True),
    # gradient tuning
    "steps": Bound(1, 10**6, "", "optimiser steps: tune --steps, [tune] steps", integer=True),
    "starts": Bound(1, 64, "", "parallel starts: [tune] starts", integer=True),
    "start_spread": Bound(0, INF, "", "jitter of the starts in z: [tune] start_spread",
                          hi_open=True),
    "seed": Bound(0, 2**32 - 1, "", "random seed: [tune] seed, [individuals] seeds, the sweep "
                  "axis seed",
                  integer=True),
    "seeds": Bound(1, 65536, "", "individuals (seeds) per condition: experiment --seeds, "
                   "[individuals] n", integer=True),
    "individual_sd": Bound(0, 0.2, "", "relative SD of an individual's parameter jitter "
                           "(cpg.omega, cpg.onset, muscle.f_max scaled by N(1, sd)): "
                           "[individuals] sd"),
    "learning_rate": Bound(0, INF, "", "[tune] learning_rate", lo_open=True, hi_open=True),
    "clip_norm": Bound(0, INF, "", "global gradient-norm clip: [tune] clip_norm",
                       lo_open=True, hi_open=True),
    "population": Bound(4, 4096, "", "CMA-ES points per generation and start: [tune] "
                        "population", integer=True),
    "es_sigma": Bound(0, 10, "", "CMA-ES initial step size in z: [tune] sigma", lo_open=True),
    "smooth_samples": Bound(2, 1024, "", "perturbed points per smoothed gradient (antithetic "
                            "pairs): [tune] smooth_samples", integer=True, even=True),
    "smooth_sigma": Bound(0, 10, "", "SD of the smoothing perturbation in z: [tune] "
                          "smooth_sigma", lo_open=True),
    "es_generations": Bound(1, 10**5, "", "CMA-ES generations before the gradient polish of "
                            "tune.method = 'hybrid': [tune] es_generations", integer=True),
    "check_candidates": Bound(1, 64, "", "lowest-loss points per start judged against "
                              "[success] in the ordinary rollout: [tune] check_candidates",
                              integer=True),
    "temperature_m": Bound(0, INF, "m", "soft contact / toe-order temperatures: [tune] "
                           "contact_temperature_m / order_temperature_m", lo_open=True,
                           hi_open=True),
}

# Sweepable parameters by dotted name ([fixed] / [axes] of a sweep), in their SI units.
PARAMS: dict[str, Bound] = {
    "protocol.base_speed": BOUNDS["belt_speed_m_per_min"].scaled(1 / 60, "m/s"),
    "protocol.ratio": BOUNDS["speed_ratio"],
    "protocol.t_split": BOUNDS["time_s"],
    "protocol.t_post": BOUNDS["time_s"],
    "protocol.fast_side": Bound(0, 1, "", "0 = left, 1 = right", integer=True),
    "protocol.split_speeds": Bound(0, 1, "", "0 = slow belt at the base speed, 1 = the belts' "
                                   "mean at it", integer=True),
    "cerebellum.alpha": BOUNDS["alpha_rad_per_s"],
    "cerebellum.y_max": BOUNDS["y_max_rad"],
    "cerebellum.e_max": BOUNDS["e_max_s"],
    "cerebellum.retention": BOUNDS["retention"],
    "cerebellum.retention_slow": BOUNDS["retention"],
    "cerebellum.alpha_slow": BOUNDS["alpha_rad_per_s"],
    "cerebellum.t_ref": BOUNDS["t_ref_s"],
    "cerebellum.spatial_alpha": BOUNDS["spatial_alpha_rad_per_m"],
    "cerebellum.spatial_retention": BOUNDS["retention"],
    "cerebellum.split_flexion": BOUNDS["split_share"],
    "cerebellum.split_e1": BOUNDS["split_share"],
    "cerebellum.y0": Bound(-10, 10, "rad", "initial cerebellar output"),
    "cpg.omega": Bound(1e-3, 200, "rad/s", "CPG intrinsic frequency"),
    "cpg.k_phi": Bound(0, 200, "rad/s", "CPG phase coupling"),
    "cpg.hip_threshold": Bound(-1, 1, "rad", "hip angle of the phase reset"),
    "muscle.f_max": Bound(0, 100, "N", "maximal isometric muscle force"),
}

# Keys of the controller and muscle files (config/parameter_files.py) that the tables above do
# not bound, by the parameter they set, in the files' units; each with the reason for its range.
# Keys listed nowhere need only be finite (cpg.onset, cpg.reset_phase, cpg.reset_window: phases
# taken mod 2 pi; [weights]; [knobs]).
TWO_PI = 2 * math.pi
PARAMETER_FILES: dict[str, Bound] = {
    # a pulse covers an arc of the cycle: 0 is never on, 2 pi always
    "cpg.duration": Bound(0, TWO_PI, "rad", "CPG pulse durations"),
    # the smooth pulses divide by it; more than a cycle is no edge
    "cpg.edge_width": Bound(0, TWO_PI, "rad", "sigmoid edge width of the smooth pulses",
                            lo_open=True),
    # lengths and speeds are magnitudes, and the muscle equations divide by each
    "muscle.l_opt": Bound(0, INF, "m", "optimal CE length", lo_open=True, hi_open=True),
    "muscle.l_slack": Bound(0, INF, "m", "tendon slack length", lo_open=True, hi_open=True),
    "muscle.v_max": Bound(0, INF, "l_opt/s", "maximal CE shortening speed (a magnitude)",
                          lo_open=True, hi_open=True),
    # the share of a joint's arc-length change the MTU sees (pennation): at most all of it
    "muscle.rho": Bound(0, 1, "", "Geyer's rho", lo_open=True),
    # a moment arm is a length; its sign is the muscle's direction (cw / ccw)
    "muscle.r0": Bound(0, INF, "m", "peak moment arm of a crossed joint", lo_open=True,
                       hi_open=True),
    # one turn either way in the joint convention of models/hindlimb.xml
    "muscle.theta_deg": Bound(-360, 360, "deg", "theta_ref_deg / theta_max_deg of a crossed "
                              "joint"),
    # dA/dt = (S - A) / tau_act
    "muscle.tau_act": Bound(0, INF, "s", "activation time constant", lo_open=True,
                            hi_open=True),
    # the stimulation is clipped to [s_min, 1]
    "muscle.s_min": Bound(0, 1, "", "lower clip of the stimulation", hi_open=True),
    # f_l = exp(c |(l - 1) / w|^3): w divides, c < 0 makes the curve fall off its optimum
    "muscle.w": Bound(0, INF, "", "force-length width", lo_open=True, hi_open=True),
    "muscle.c": Bound(-INF, 0, "", "force-length exponent (ln 0.05)", lo_open=True,
                      hi_open=True),
    # the inverse force-velocity curve divides by N - 1: lengthening is stronger than isometric
    "muscle.n_ecc": Bound(1, INF, "", "eccentric force plateau N", lo_open=True, hi_open=True),
    # Hill's hyperbola; 0 is the linear relation
    "muscle.k_curv": Bound(0, INF, "", "force-velocity curvature K", hi_open=True),
    # f_se = (strain / eps_ref)^2
    "muscle.eps_ref": Bound(0, INF, "", "tendon strain at F_max", lo_open=True, hi_open=True),
    # a blend of the constant (0) and the variable (1) moment arm
    "muscle.arm_shape": Bound(0, 1, "", "moment-arm model"),
}

# Cells of one grid (a sweep's axes, a BatchSpec): the product of the axis lengths is checked
# against it before anything is allocated. Every cell costs host memory up front (its axis
# indices and coordinates, one int64 / float64 per axis, and its rows of the store's per-cell
# arrays), so 10^7 cells stay within about a GB; a 10^9-cell grid grew to 16.7 GB and was killed.
GRID_CELLS = Bound(1, 10**7, "", "cells of one sweep grid: the product of the [axes] lengths",
                   integer=True)


def bound(name: str) -> Bound:
  """The bound of a :data:`BOUNDS`, :data:`PARAMS` or :data:`PARAMETER_FILES` name (KeyError for
  an unknown name)."""
  for table in (BOUNDS, PARAMS, PARAMETER_FILES):
    if name in table:
      return table[name]
  raise KeyError(name)


def check(name: str, value, key: str | None = None, error: type = UsageError):
  """Returns ``value`` if it lies inside the bound ``name``; else raises ``error`` with the one
  line ``"KEY = VALUE: must be ALLOWED"`` (``key`` defaults to ``name``)."""
  b = bound(name)
  if not b.ok(value):
    raise error(f"{key or name} = {value!r}: must be {b.allowed()}")
  return value


def markdown() -> str:
  """The table as Markdown (the "Bounds" section of docs/configs.md is this text)."""
  lines = ["| name | allowed | what, used by |", "|---|---|---|"]
  for name, b in BOUNDS.items():
    lines.append(f"| `{name}` | {b.allowed()} | {b.doc} |")
  for name, b in PARAMS.items():
    src = [n for n, q in BOUNDS.items() if q.doc == b.doc]  # derived from a BOUNDS entry
    doc = f"sweep parameter, as `{src[0]}`" if src else f"sweep parameter: {b.doc}"
    lines.append(f"| `{name}` | {b.allowed()} | {doc} |")
  return "\n".join(lines)
