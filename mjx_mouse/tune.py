"""``mjx-mouse tune CONFIG``: tuning of controller parameters towards gait targets.

A config (``sweeps/tune_gait.toml``, ``sweeps/tune_symmetry.toml``, ``sweeps/tuning/problems/``)
names the free parameters by dotted name (``params.leaf_names``; the per-leg knobs ``knob.y``,
``knob.flexion_duration``, ``knob.e1_onset`` are names of ``cerebellum.y0``,
``knobs.flexion_duration``, ``knobs.e1_onset``) with bounds; each is optimised in an unbounded
space z through x = lo + (hi - lo) sigmoid(z), from several starts at once (vmap).

``tune.method`` (:data:`METHODS`; default ``cma_es``, the winner of the benchmark in
``docs/tuning.md``):
- ``gradient``: optax (Adam or clipped SGD) on ``jax.grad`` (reverse, solver iterations 1) or
  ``jax.jacfwd`` (forward) of the loss, in float64 or float32;
- ``smoothed``: the same optimiser on the gradient of the Gaussian-smoothed loss
  (``optimizers.smoothed_value_and_grad``: ``smooth_samples`` perturbed gradients per step);
- ``cma_es``: CMA-ES (evosax), ``population`` rollouts per generation and start, no gradient;
- ``hybrid``: ``es_generations`` of CMA-ES, then ``steps`` gradient steps from each start's best.
A start whose loss or gradient turns non-finite is frozen and reported with the step; the best
parameters so far are rewritten atomically after every improvement (``tuned.toml``,
``best.json``). An optional ``[success]`` table states when the targets count as reached; the
tuned values are then judged in the ordinary rollout (``summary.json`` ``success``).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from mjx_mouse.config import bounds as B
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.experiment import _check, check_tables, read_toml
from mjx_mouse.analysis.objectives import GAIT_TERMS
from mjx_mouse.config.output import atomic_write

# Per-leg knobs (2,) rad by their tuning names: the cerebellum's output y held at y0 (F duration
# and E1 onset together, as the cerebellum moves them) and the two pattern offsets alone.
KNOBS = {"knob.y": "cerebellum.y0", "knob.flexion_duration": "knobs.flexion_duration",
         "knob.e1_onset": "knobs.e1_onset"}
OBJECTIVES = ("gait", "symmetry")
METHODS = ("gradient", "smoothed", "cma_es", "hybrid")
GRADIENT_METHODS = ("gradient", "smoothed", "hybrid")
# "sgd" after global-norm clipping is normalised gradient descent whenever the raw gradient
# norm exceeds clip_norm (through the full gait rollout it is 1e5-1e6: docs/tuning.md).
OPTIMIZERS = ("adam", "sgd")
MAX_NONFINITE = 5  # consecutive non-finite steps after which a backtracking start is frozen

_SCHEMA = {
    "tune": {"objective": str, "output": str, "steps": int, "learning_rate": float,
             "clip_norm": float, "starts": int, "start_spread": float, "seed": int,
             "mode": str, "precision": str, "optimizer": str, "backtrack": bool,
             "method": str, "population": int, "sigma": float, "smooth_samples": int,
             "controller": str,
             "smooth_sigma": float, "es_generations": int},
    "sim": {"duration_s": float, "settle_s": float, "belt_speed_m_per_min": float,
            "belt_speeds_m_per_min": list,
            "speed_ratio": float, "fast_side": str, "truncate_s": float, "checkpoint": bool,
            "solver_iterations": int, "contact_temperature_m": float,
            "order_temperature_m": float, "backend": str},
    "free": None, "perturb": None, "targets": None, "weights": None, "scales": None,
    "success": None,
}
_OPTIONAL = {"tune.start_spread", "tune.seed", "tune.mode", "tune.precision", "tune.optimizer",
             "tune.backtrack", "tune.method", "tune.population", "tune.sigma",
             "tune.smooth_samples", "tune.smooth_sigma", "tune.es_generations",
             "tune.controller",
             "sim.fast_side", "sim.belt_speed_m_per_min", "sim.belt_speeds_m_per_min",
             "sim.speed_ratio", "sim.truncate_s", "sim.checkpoint", "sim.solver_iterations",
             "sim.contact_temperature_m", "sim.order_temperature_m", "sim.backend"}
DEFAULTS = {"tune": {"start_spread": 0.0, "seed": 0, "mode": "reverse", "precision": "float64",
                     "optimizer": "adam", "backtrack": False, "method": "cma_es",
                     "population": 16, "sigma": 0.3, "smooth_samples": 8, "smooth_sigma": 0.1,
                     "es_generations": 10},
            "sim": {"fast_side": "right", "speed_ratio": 1.0, "truncate_s": 0.0,
                    "checkpoint": True, "contact_temperature_m": 2e-5,
                    "order_temperature_m": 1e-3, "backend": "jax"}}
SYMMETRY_TERMS = ("e_t_s",)
# [success] criteria: per gait term one of {abs = d} (|v - target| <= d), {rel = r}
# (|v - target| <= r |target|) or {range = [lo, hi]}; stance toe speed as the ratio to the belt.
SUCCESS_KINDS = ("abs", "rel", "range")


def _num_list(key: str, v) -> np.ndarray:
  """A finite number or a (nested) list of finite numbers, as float array."""
  ok = isinstance(v, (int, float, list)) and not isinstance(v, bool)
  _check(ok, key, v, "must be a number or a list of numbers")
  try:
    a = np.asarray(v, float)
  except (TypeError, ValueError):
    raise ConfigError(f"{key} = {v!r}: must be a number or a (rectangular) list of numbers") from None
  _check(np.all(np.isfinite(a)), key, v, "must be finite")
  return a


def _fit(key: str, a: np.ndarray, shape: tuple) -> np.ndarray:
  try:
    return np.broadcast_to(a, shape).astype(float)
  except ValueError:
    raise ConfigError(f"{key} = {a.tolist()!r}: shape {a.shape} does not fit the parameter's "
                      f"shape {shape}") from None


def param_shapes(controller: str | None = None) -> dict:
  """Dotted name -> (shape, start value) of every tunable (floating) leaf and knob; start
  values from the ``controller`` file (default models/controller.toml)."""
  import jax.numpy as jnp
  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import params as P
  base = SP.resolve(SP.RunSpec(controller=SP.ControllerSpec(file=controller))).params
  out = {}
  for n in P.leaf_names(base):
    v = jnp.asarray(P.get(base, n))
    if jnp.issubdtype(v.dtype, jnp.floating):
      out[n] = (tuple(v.shape), np.asarray(v, float))
  for n, leaf in KNOBS.items():
    out[n] = out[leaf]
  return out


def load_config(path: str | Path, overrides: dict | None = None) -> dict:
  """Reads and validates a tune TOML before anything is compiled.

  ``overrides`` ({"table.key": value}, e.g. ``{"tune.method": "cma_es"}``) replace or add keys
  before the checks, which judge them as if they were in the file.
  Raises ConfigError (a cli.UsageError) naming the key, the value and what is allowed.
  Returns the raw table with defaults filled in plus ``free`` (name -> lo, hi, x0 arrays).
  """
  raw, text = read_toml(path)
  for dotted, v in (overrides or {}).items():
    table, _, key = dotted.partition(".")
    _check(bool(key), dotted, v, "an override names TABLE.KEY")
    if table == "sim" and key.startswith("belt_speed"):  # one of the two speed keys at a time
      for k in ("belt_speed_m_per_min", "belt_speeds_m_per_min"):
        raw.get("sim", {}).pop(k, None)
    raw.setdefault(table, {})[key] = v
  for t in ("tune", "sim", "free"):
    _check(t in raw, t, None, "required table")
  check_tables(raw, _SCHEMA, optional=_OPTIONAL)
  for t, d in DEFAULTS.items():
    raw[t] = {**d, **raw[t]}
  t, s = raw["tune"], raw["sim"]
  _check(t["objective"] in OBJECTIVES, "tune.objective", t["objective"], f"one of {list(OBJECTIVES)}")
  for k, name in (("steps", "steps"), ("learning_rate", "learning_rate"),
                  ("clip_norm", "clip_norm"), ("starts", "starts"),
                  ("start_spread", "start_spread"), ("seed", "seed")):
    B.check(name, t[k], f"tune.{k}", ConfigError)
  _check(t["mode"] in ("reverse", "forward"), "tune.mode", t["mode"], "'reverse' or 'forward'")
  _check(t["optimizer"] in OPTIMIZERS, "tune.optimizer", t["optimizer"], f"one of {list(OPTIMIZERS)}")
  _check(t["method"] in METHODS, "tune.method", t["method"], f"one of {list(METHODS)}")
  for k, name in (("population", "population"), ("sigma", "es_sigma"),
                  ("smooth_samples", "smooth_samples"), ("smooth_sigma", "smooth_sigma"),
                  ("es_generations", "es_generations")):
    B.check(name, t[k], f"tune.{k}", ConfigError)
  if t["method"] in ("cma_es", "hybrid"):
    from mjx_mouse import optimizers
    _check(optimizers.has_evosax(), "tune.method", t["method"],
           "needs the evosax package, a dependency of mjx_mouse (pip install -e .), or use "
           "'gradient' / 'smoothed'")
  _check(t["method"] not in ("smoothed", "hybrid") or t["mode"] == "reverse", "tune.mode",
         t["mode"], f"tune.method = {t['method']!r} uses reverse mode; forward mode is for "
         "tune.method = 'gradient'")
  _check(t["precision"] in ("float64", "float32"), "tune.precision", t["precision"],
         "'float64' or 'float32'")
  one, many = "belt_speed_m_per_min" in s, "belt_speeds_m_per_min" in s
  _check(one != many, "sim.belt_speed_m_per_min", s.get("belt_speed_m_per_min"),
         "give exactly one of sim.belt_speed_m_per_min (one speed) and sim.belt_speeds_m_per_min "
         "(a list: one controller tuned at several tied speeds at once)")
  if many:
    v = s["belt_speeds_m_per_min"]
    _check(1 <= len(v) <= 16 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                     for x in v), "sim.belt_speeds_m_per_min", v,
           "must be a list of 1 to 16 numbers")
    B.check("belt_speed_m_per_min", v, "sim.belt_speeds_m_per_min", ConfigError)
  else:
    B.check("belt_speed_m_per_min", s["belt_speed_m_per_min"], "sim.belt_speed_m_per_min",
            ConfigError)
  s["speeds"] = [float(x) for x in (s["belt_speeds_m_per_min"] if many else
                                    [s["belt_speed_m_per_min"]])]
  for k, name in (("duration_s", "duration_s"), ("settle_s", "time_s"),
                  ("speed_ratio", "speed_ratio"), ("truncate_s", "time_s"),
                  ("contact_temperature_m", "temperature_m"),
                  ("order_temperature_m", "temperature_m")):
    B.check(name, s[k], f"sim.{k}", ConfigError)
  _check(s["settle_s"] < s["duration_s"] - 0.2, "sim.settle_s", s["settle_s"],
         f"must be >= 0 and leave >= 0.2 s of the {s['duration_s']} s rollout to measure")
  _check(s["fast_side"] in ("left", "right"), "sim.fast_side", s["fast_side"], "'left' or 'right'")
  if "solver_iterations" in s:
    B.check("solver_iterations", s["solver_iterations"], "sim.solver_iterations", ConfigError)
    _check(t["mode"] == "forward" or s["solver_iterations"] == 1, "sim.solver_iterations",
           s["solver_iterations"], "reverse mode needs 1 (lax.while_loop is not reverse-"
           "differentiable, mujoco issue #2259); use tune.mode = 'forward' for more")
  _check(s["backend"] == "jax", "sim.backend", s["backend"], "gradient tuning runs on the JAX "
         "backend only ('jax'): gradients are taken through MJX's JAX step, not Warp's")
  if t["objective"] == "symmetry":
    _check(s["speed_ratio"] > 1, "sim.speed_ratio", s["speed_ratio"],
           "the symmetry objective needs a split belt (> 1)")
    _check(not many, "sim.belt_speeds_m_per_min", s.get("belt_speeds_m_per_min"),
           "the symmetry objective takes one belt speed (sim.belt_speed_m_per_min)")

  if "controller" in t:  # the start's controller file, relative to the config
    f = (Path(path).parent / t["controller"]).resolve()
    _check(f.is_file(), "tune.controller", t["controller"],
           f"a controller TOML relative to the config ({f} is not a file)")
    t["controller"] = str(f)
  shapes = param_shapes(t.get("controller"))
  _check(len(raw["free"]) > 0, "free", raw["free"], "at least one free parameter")
  perturb = raw.get("perturb", {})
  free = {}
  for name, spec in raw["free"].items():
    key = f"free.{name}"
    _check(name in shapes, key, spec, f"unknown parameter; allowed: {sorted(shapes)}")
    _check(isinstance(spec, dict) and set(spec) == {"lo", "hi"}, key, spec,
           "must be a table {lo = ..., hi = ...} (numbers or lists matching the parameter)")
    shape, x0 = shapes[name]
    lo = _fit(f"{key}.lo", _num_list(f"{key}.lo", spec["lo"]), shape)
    hi = _fit(f"{key}.hi", _num_list(f"{key}.hi", spec["hi"]), shape)
    _check(bool(np.all(lo < hi)), key, spec, "need lo < hi for every entry")
    free[name] = {"lo": lo, "hi": hi, "x0": x0.copy()}
  for name, spec in perturb.items():
    key = f"perturb.{name}"
    _check(name in free, key, spec, f"only free parameters can be perturbed: {sorted(free)}")
    _check(isinstance(spec, dict) and len(spec) >= 1 and set(spec) <= {"shift", "scale"}, key,
           spec, "must be a table with 'shift' (added) and/or 'scale' (multiplied)")
    f = free[name]
    if "scale" in spec:
      f["x0"] = f["x0"] * _fit(f"{key}.scale", _num_list(f"{key}.scale", spec["scale"]),
                               f["x0"].shape)
    if "shift" in spec:
      f["x0"] = f["x0"] + _fit(f"{key}.shift", _num_list(f"{key}.shift", spec["shift"]),
                               f["x0"].shape)
  for name, f in free.items():
    inside = bool(np.all((f["x0"] > f["lo"]) & (f["x0"] < f["hi"])))
    _check(inside, f"free.{name}", {"start": np.round(f["x0"], 4).tolist()},
           f"the start value must lie strictly inside (lo, hi) = ({f['lo'].tolist()}, "
           f"{f['hi'].tolist()})")

  if t["objective"] == "gait":
    tg, wt, sc = raw.get("targets", {}), raw.get("weights", {}), raw.get("scales", {})
    for tab, d in (("targets", tg), ("weights", wt), ("scales", sc)):
      for k, v in d.items():
        _check(k in GAIT_TERMS, f"{tab}.{k}", v, f"unknown gait term; allowed: {list(GAIT_TERMS)}")
        num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
        per_speed = (tab == "targets" and isinstance(v, list) and len(v) == len(s["speeds"])
                     and all(num(x) for x in v))
        _check(num(v) or per_speed, f"{tab}.{k}", v, "must be a finite number" + (
            f" or a list of {len(s['speeds'])} (one per belt speed)" if tab == "targets" else ""))
    _check(any(wt.get(k, 0) > 0 for k in GAIT_TERMS), "weights", wt,
           "at least one positive weight")
    for k, v in wt.items():
      _check(v >= 0, f"weights.{k}", v, "must be >= 0")
      _check(v == 0 or k in tg, f"targets.{k}", None, "required (the term has a weight)")
    for k, v in sc.items():
      _check(v > 0, f"scales.{k}", v, "must be > 0")
    for k, v in raw.get("success", {}).items():
      key = f"success.{k}"
      _check(k in GAIT_TERMS, key, v, f"unknown gait term; allowed: {list(GAIT_TERMS)}")
      _check(k in tg or (isinstance(v, dict) and set(v) == {"range"}), key, v,
             f"needs targets.{k} (or a {{range = [lo, hi]}} criterion)")
      _check(isinstance(v, dict) and len(v) == 1 and next(iter(v)) in SUCCESS_KINDS, key, v,
             "must be one of {abs = d}, {rel = r}, {range = [lo, hi]}")
      kind, val = next(iter(v.items()))
      if kind == "range":
        _check(isinstance(val, list) and len(val) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in val)
            and val[0] < val[1], key, v, "range must be [lo, hi] with lo < hi")
      else:
        _check(isinstance(val, (int, float)) and not isinstance(val, bool) and val > 0, key, v,
               f"{kind} must be a number > 0")
  else:
    for tab in ("targets", "scales", "success"):
      _check(tab not in raw, tab, raw.get(tab), "not used by the symmetry objective")
    wt = raw.get("weights", {})
    for k, v in wt.items():
      _check(k in SYMMETRY_TERMS, f"weights.{k}", v, f"allowed: {list(SYMMETRY_TERMS)}")
      _check(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0, f"weights.{k}",
             v, "must be a number > 0")
  return {"raw": raw, "text": text, "free": free, "path": str(path)}


# --- Transform -----------------------------------------------------------------------------

def to_unbounded(x, lo, hi):
  """z = logit((x - lo) / (hi - lo)); inverse of :func:`to_bounded`."""
  import jax.numpy as jnp
  u = (x - lo) / (hi - lo)
  return jnp.log(u) - jnp.log1p(-u)


def to_bounded(z, lo, hi):
  """x = lo + (hi - lo) sigmoid(z), strictly inside (lo, hi) for finite z."""
  import jax
  return lo + (hi - lo) * jax.nn.sigmoid(z)


# --- Building the loss ---------------------------------------------------------------------

def build(cfg: dict) -> dict:
  """Model, base params, knobs and the jittable loss(z) of a validated config.

  Call inside ``jax.enable_x64(cfg precision == 'float64')``. ``loss(z)`` maps the unbounded
  free values {name: array} to (loss, terms).
  """
  import jax.numpy as jnp
  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import params as P, rollout as R
  from mjx_mouse.analysis import objectives as O

  import jax
  from mjx_mouse.core import protocol
  t, s = cfg["raw"]["tune"], cfg["raw"]["sim"]
  dtype = jnp.float64 if t["precision"] == "float64" else jnp.float32
  # reverse-mode gradients need 1 solver iteration (mujoco #2259); CMA-ES uses the file's solver
  reverse = t["mode"] == "reverse" and t["method"] in GRADIENT_METHODS
  iterations = s.get("solver_iterations", 1 if reverse else None)
  # the one closed loop with its differentiable switches (y held at cerebellum.y0 = knob.y)
  hl, sim, base, _ = SP.resolve(run_spec(cfg).replace(
      model=SP.ModelSpec(solver_iterations=iterations, x64=dtype == jnp.float64),
      sim=SP.SimSpec.differentiable(checkpoint=s["checkpoint"], truncate_s=s["truncate_s"])))
  fast = SP.FAST_SIDES.index(s["fast_side"])
  soft = O.Soft(contact_temperature=s["contact_temperature_m"],
                contact_threshold=sim.contact_threshold,
                order_temperature=s["order_temperature_m"])
  free = {n: {k: jnp.asarray(a, dtype) for k, a in f.items()} for n, f in cfg["free"].items()}
  settle = s["settle_s"]
  raw = cfg["raw"]
  speeds = s["speeds"]
  # one protocol per belt speed (leading axis K), the rollout vmapped over them
  prots = jax.tree.map(lambda *a: jnp.stack(a).astype(dtype),
                       *[protocol.tied(v * P.M_PER_MIN) for v in speeds])
  targets = {k: jnp.asarray(v if isinstance(v, list) else [v] * len(speeds), dtype)
             for k, v in raw.get("targets", {}).items()}

  def assemble(x: dict):
    """Params with the free values x (bounded space) applied."""
    p = base
    for n, val in x.items():
      p = P.replace(p, KNOBS.get(n, n), val)
    return p

  def bounded(z: dict) -> dict:
    return {n: to_bounded(z[n], free[n]["lo"], free[n]["hi"]) for n in z}

  def objective(out, target):
    if t["objective"] == "gait":
      return O.gait_loss(out, settle, target, raw["weights"], raw.get("scales"), soft)
    w = raw.get("weights", {}).get("e_t_s", 1.0)
    return O.symmetry_loss(out, settle, fast, w, soft)

  def loss(z: dict):
    p = assemble(bounded(z))
    if len(speeds) == 1:  # the split-belt protocol of run_spec (symmetry) stays as resolved
      state, out = R.rollout(hl, sim, p)
      value, terms = objective(out, {k: v[0] for k, v in targets.items()})
      finite = state.finite
    else:  # terms (K, ...) per speed; the loss is their mean
      state, out = jax.vmap(lambda pr: R.rollout(hl, sim, p._replace(protocol=pr)))(prots)
      values, terms = jax.vmap(objective)(out, targets)
      value, finite = jnp.mean(values), jnp.all(state.finite)
    # a world that diverged (frozen by the rollout) must not look like a good solution
    value = jnp.where(finite, value, jnp.nan)
    return value, terms

  z0 = {n: to_unbounded(f["x0"], f["lo"], f["hi"]) for n, f in free.items()}
  return {"hl": hl, "base": base, "sim": sim, "soft": soft, "loss": loss, "z0": z0,
          "bounded": bounded, "assemble": assemble, "dtype": dtype, "fast": fast,
          "iterations": iterations}


def run_spec(cfg: dict, duration: float | None = None, speed: float | None = None):
  """The run specification of a tune config's ``[sim]``: belts at ``speed`` (default the first
  of the config's belt speeds; split at ``speed_ratio`` from t = 0 to the end), learning off (y
  held at ``knob.y``)."""
  from mjx_mouse.config import spec as SP
  s = cfg["raw"]["sim"]
  duration = duration or s["duration_s"]
  split = s["speed_ratio"] > 1
  return SP.RunSpec(
      protocol=SP.ProtocolSpec(base_speed_m_per_min=speed or s["speeds"][0],
                               duration_s=duration, ratio=s["speed_ratio"], t_split_s=0.0,
                               t_post_s=duration if split else 0.0, fast_side=s["fast_side"]),
      learning=SP.LearningSpec(enabled=False),
      controller=SP.ControllerSpec(file=cfg["raw"]["tune"].get("controller")))


def value_and_grad(setup: dict, mode: str, method: str = "gradient", samples: int = 8,
                   sigma: float = 0.1):
  """Batched (over starts) value and gradient of the setup's loss, as the method computes it:
  (z, key) -> ((loss, terms), grad, point) (``optimizers``; ``point`` is the evaluated point the
  loss belongs to: z itself, or the best smoothing sample)."""
  from mjx_mouse import optimizers
  if method == "smoothed":
    return optimizers.smoothed_value_and_grad(setup["loss"], samples, sigma)
  return optimizers.plain_value_and_grad(setup["loss"], mode)


def starts(z0: dict, n: int, spread: float, seed: int) -> dict:
  """n starts (leading axis) in the unbounded space: start 0 is z0, the others z0 + N(0, spread)."""
  import jax.numpy as jnp
  rng = np.random.default_rng(seed)
  out = {}
  for k, z in z0.items():
    noise = rng.normal(0.0, spread, (n,) + tuple(z.shape))
    noise[0] = 0.0
    out[k] = jnp.asarray(np.asarray(z)[None] + noise, z.dtype)
  return out


def first_nonfinite(loss: np.ndarray, grad: dict) -> np.ndarray:
  """(starts,) bool: the loss or any gradient entry of that start is not finite."""
  bad = ~np.isfinite(np.asarray(loss))
  for g in grad.values():
    g = np.asarray(g)
    bad |= ~np.all(np.isfinite(g.reshape(g.shape[0], -1)), axis=1)
  return bad


# --- Output ---------------------------------------------------------------------------------

GAIT_CHECK_KEYS = ("finite", "stride_frequency_hz", "duty_factor_left", "duty_factor_right",
                   "relative_phase_rad", "phase_locking", "stance_toe_speed_ratio_left",
                   "stance_toe_speed_ratio_right", "step_length_m", "n_strides",
                   "resets_per_stride")


def hard_check(cfg: dict, x: dict, duration: float | None = None) -> dict:
  """The free values x (bounded, {name: array}) in the ordinary ``rollout``: :func:`hard_checks`
  of one point. One belt speed: its summary dict; several: ``{"per_speed": [...], "finite"}``."""
  return hard_checks(cfg, {n: np.asarray(v)[None] for n, v in x.items()}, duration)[0]


def hard_checks(cfg: dict, xs: dict, duration: float | None = None) -> list[dict]:
  """Points xs ({name: (N, ...)} bounded values) in the ordinary ``rollout`` (float32, the
  file's solver, smooth pulses, hard reset and contacts, event recorder on, cerebellum off so y
  stays at ``knob.y``), all N (x belt speeds) as one vmapped batch.

  Returns per point the ``gait.tied_summary`` keys (gait; with several belt speeds
  ``{"per_speed": [one dict per speed], "finite"}``) or the recorder's mean DS_s, DS_f and e_t
  over the strides after the settle time (symmetry).
  """
  import functools
  import jax
  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import params as P, rollout as R
  from mjx_mouse.analysis import gait

  s = cfg["raw"]["sim"]
  fast = SP.FAST_SIDES.index(s["fast_side"])
  n = len(next(iter(xs.values())))
  settle = s["settle_s"]
  batch = []  # speed-major: row j * n + i is point i at speed j; one compiled batch for all
  for speed in s["speeds"]:
    spec = run_spec(cfg, duration or max(4.0, s["duration_s"]), speed).replace(
        sim=SP.SimSpec(record_every=4, smooth_pulses=True))
    hl, cfg_sim, base, _ = SP.resolve(spec)
    for i in range(n):
      p = base
      for name, v in xs.items():
        p = P.replace(p, KNOBS.get(name, name), np.asarray(v[i], np.float32))
      batch.append(p)
  roll = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg_sim)))
  state, trace = jax.tree.map(np.asarray, roll(P.stack(batch)))
  out = []
  for i in range(n):
    per = []
    for j in range(len(s["speeds"])):
      st_i, tr_i = jax.tree.map(lambda a: a[j * n + i], (state, trace))
      if cfg["raw"]["tune"]["objective"] == "gait":
        g = gait.summary_from_trace(tr_i, bool(st_i.finite), t_start=max(1.0, settle))
        short, stances = gait.flickers(tr_i.time, tr_i.contact, t_start=max(1.0, settle))
        per.append({k: g[k] for k in GAIT_CHECK_KEYS}
                   | {"flickers_per_stride": float(np.max(short / np.maximum(stances, 1)))})
        continue
      st = gait.recorder_strides(st_i.recorder, fast=fast)  # rows (slow, fast)
      keep = np.isfinite(st["t_touchdown"]) & (st["t_touchdown"] >= max(1.0, settle))
      ds = st["double_support"]
      ds_s = float(np.nanmean(np.where(keep[0], ds[0], np.nan)))
      ds_f = float(np.nanmean(np.where(keep[1], ds[1], np.nan)))
      per.append({"finite": bool(st_i.finite), "ds_slow_s": ds_s, "ds_fast_s": ds_f,
                  "e_t_s": ds_s - ds_f, "n_strides": int(min(keep.sum(1)))})
    out.append(per[0] if len(per) == 1 else
               {"per_speed": per, "finite": all(d["finite"] for d in per)})
  return out


def _term_values(check: dict, term: str) -> list[float]:
  """The hard-check values of a gait term (per leg where the summary has two)."""
  if term in ("duty_factor", "stance_toe_speed_ratio"):
    return [check[f"{term}_left"], check[f"{term}_right"]]
  return [check[term]]


def success(cfg: dict, check: dict) -> dict:
  """Judges a :func:`hard_checks` result against the config's ``[success]`` table.

  Returns ``{"reached": bool, "terms": {term: {"values", "target", "ok"}}}`` (per belt speed
  with several); ``reached`` is None when the config states no criteria."""
  crit = cfg["raw"].get("success", {})
  if not crit:
    return {"reached": None, "terms": {}}
  checks = check["per_speed"] if "per_speed" in check else [check]
  tg = cfg["raw"].get("targets", {})
  terms, reached = {}, bool(check["finite"])
  for k, c in crit.items():
    kind, val = next(iter(c.items()))
    rows = []
    for j, ch in enumerate(checks):
      target = tg.get(k)
      target = target[j] if isinstance(target, list) else target
      vals = _term_values(ch, k)
      if kind == "range":
        ok = all(val[0] <= v <= val[1] for v in vals)
      else:
        d = val if kind == "abs" else val * abs(target)
        err = [abs((v - target + math.pi) % (2 * math.pi) - math.pi) if k == "relative_phase_rad"
               else abs(v - target) for v in vals]
        ok = all(e <= d for e in err)  # NaN fails
      rows.append({"values": vals, "target": target, "ok": bool(ok)})
      reached &= bool(ok)
    terms[k] = rows if len(rows) > 1 else rows[0]
  return {"reached": reached, "terms": terms}


class _Record:
  """Host-side bookkeeping shared by the methods: the loss of every start per iteration, the
  rollouts spent, non-finite events, and the best point so far (written atomically)."""

  def __init__(self, cfg, setup, names, out, progress):
    self.cfg, self.setup, self.names, self.out, self.progress = cfg, setup, names, out, progress
    n = cfg["raw"]["tune"]["starts"]
    self.best = {"loss": math.inf, "step": -1, "start": -1}
    self.own_best = np.full(n, np.inf)          # per start: best loss so far
    self.own_x: list = [None] * n               # per start: its point (bounded values)
    self.own_step = [-1] * n                    # per start: the iteration of that point
    self.hist, self.terms, self.rollouts, self.phase, self.events = [], [], [], [], []
    self.spent = 0                              # rollouts per start so far
    self.backtracks = 0                         # steps undone (tune.backtrack)

  def add(self, loss, terms, point, cost: int, phase: str, active=None) -> None:
    """One iteration: loss (S,) and terms of the evaluated points ``point`` (z, batched)."""
    import jax
    loss = np.asarray(loss, float)
    self.spent += cost
    self.hist.append(np.where(np.isfinite(loss), loss, np.nan))
    self.terms.append({n: np.asarray(v).tolist() for n, v in terms.items()})
    self.rollouts.append(self.spent)
    self.phase.append(phase)
    ok = np.where(np.isfinite(loss), loss, np.inf)
    if active is not None:
      ok = np.where(active, ok, np.inf)
    improved = ok < self.own_best
    if improved.any():
      x = jax.tree.map(np.asarray, self.setup["bounded"](point))
      for i in np.flatnonzero(improved):
        self.own_best[i] = ok[i]
        self.own_x[i] = {n: np.asarray(v[i], float) for n, v in x.items()}
        self.own_step[i] = len(self.hist) - 1
    i = int(np.argmin(ok))
    if ok[i] < self.best["loss"]:
      self.best = {"loss": float(ok[i]), "step": len(self.hist) - 1, "start": i,
                   "x": self.own_x[i],
                   "terms": {n: np.asarray(v[i]).tolist() for n, v in terms.items()}}
      _write_best(self.cfg, self.setup, self.best, self.names, self.out)

  def line(self, k, n, loss, active, dt):
    self.progress(f"  {self.phase[-1]} {k:3d}/{n}  loss " + " ".join(
        f"{v:.4g}" if a else "frozen" for v, a in zip(np.asarray(loss, float), active)) +
        f"  best {self.best['loss']:.4g}  ({dt:.1f} s)")


def _descend(cfg: dict, setup: dict, z: dict, n_steps: int, rec: _Record, phase: str) -> dict:
  """The optax loop (Adam or clipped SGD, optional backtracking) on the method's gradient from
  the starts z; every start's loss or gradient turning non-finite freezes it. Returns z."""
  import jax
  import jax.numpy as jnp
  import optax
  t = cfg["raw"]["tune"]
  method = "smoothed" if t["method"] == "smoothed" else "gradient"
  cost = t["smooth_samples"] if method == "smoothed" else 1
  vg = value_and_grad(setup, t["mode"], method, t["smooth_samples"], t["smooth_sigma"])
  step_rule = optax.adam if t["optimizer"] == "adam" else optax.sgd
  opt = optax.chain(optax.clip_by_global_norm(t["clip_norm"]), step_rule(t["learning_rate"]))
  opt_state = jax.vmap(opt.init)(z)
  update = jax.jit(jax.vmap(opt.update))
  active = np.ones(t["starts"], bool)
  own_loss = np.full(t["starts"], np.inf)
  own_z, own_g = z, jax.tree.map(jnp.zeros_like, z)
  scale = np.ones(t["starts"])
  run_bad = np.zeros(t["starts"], int)  # consecutive non-finite steps per start
  key = jax.random.key(t["seed"] + 1)
  for k in range(n_steps + 1):  # the last evaluation only scores the final update
    ts = time.time()
    key, sub = jax.random.split(key)
    (loss, terms), g, point = vg(z, sub)
    loss_np = np.asarray(loss, float)
    bad = first_nonfinite(loss_np, g) & active
    run_bad = np.where(bad, run_bad + 1, 0)
    # with backtracking a non-finite step is undone like a worse one (optax.apply_if_finite's
    # idea); a start is frozen when it has no finite point to return to or after
    # MAX_NONFINITE such steps in a row; without backtracking at once
    freeze = bad & ((~np.isfinite(own_loss)) | (run_bad >= MAX_NONFINITE)) if t["backtrack"] \
        else bad
    for i in np.flatnonzero(bad):
      rec.events.append({"start": int(i), "step": len(rec.hist), "loss": float(loss_np[i]),
                         "frozen": bool(freeze[i])})
      what = "loss" if not np.isfinite(loss_np[i]) else "gradient"
      rec.progress(f"  start {i}: non-finite {what} at step {k}; " + (
          "this start is frozen at its best so far" if freeze[i] else
          "the step is undone and its length halved"))
    rec.add(loss_np, terms, point, cost, phase, active | bad)
    active &= ~freeze
    rec.line(k, n_steps, loss_np, active, time.time() - ts)
    if k == n_steps or not active.any():
      break
    better = np.isfinite(loss_np) & (loss_np < own_loss) & ~bad
    if t["backtrack"]:
      # a step that raised a start's loss is undone: back to its best point and gradient,
      # with half the step length; a step that lowered it lets the length grow back (x 1.5,
      # at most the learning rate)
      worse = active & ~better
      scale = np.where(worse, 0.5 * scale, np.minimum(1.0, 1.5 * scale))  # grow on success
      rec.backtracks += int(worse.sum())
    sel = lambda m, a, b: jnp.where(jnp.asarray(m).reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
    own_z = jax.tree.map(lambda a, b: sel(better, a, b), z, own_z)
    own_g = jax.tree.map(lambda a, b: sel(better, a, b), g, own_g)
    own_loss = np.where(better, loss_np, own_loss)
    if t["backtrack"]:
      z, g = own_z, own_g
    g = jax.tree.map(lambda a: jnp.where(jnp.asarray(active).reshape((-1,) + (1,) * (a.ndim - 1)),
                                         jnp.nan_to_num(a), 0.0), g)
    upd, new_state = update(g, opt_state, z)
    upd = jax.tree.map(lambda a: a * jnp.asarray(scale, a.dtype).reshape(
        (-1,) + (1,) * (a.ndim - 1)), upd)
    keep = lambda new, old: jnp.where(
        jnp.asarray(active).reshape((-1,) + (1,) * (new.ndim - 1)), new, old)
    opt_state = jax.tree.map(keep, new_state, opt_state)
    z = jax.tree.map(keep, optax.apply_updates(z, upd), z)
  return z


def _evolve(cfg: dict, setup: dict, z: dict, generations: int, rec: _Record) -> dict:
  """CMA-ES (``optimizers.cma_es``) from each start's z as the initial mean; the population of
  every start is evaluated as one batch. Returns each start's best point (z)."""
  import jax
  import jax.numpy as jnp
  from jax.flatten_util import ravel_pytree
  from mjx_mouse import optimizers
  t = cfg["raw"]["tune"]
  n, pop = t["starts"], t["population"]
  one = jax.tree.map(lambda a: a[0], z)
  _, unravel = ravel_pytree(one)
  flat = jax.vmap(lambda zi: ravel_pytree(zi)[0])(z)
  es = optimizers.cma_es(flat.shape[1], pop, t["sigma"], flat.dtype)
  f = optimizers.batched_loss(setup["loss"], unravel)
  key = jax.random.key(t["seed"] + 2)
  key, sub = jax.random.split(key)
  state = es.init(sub, flat)
  loss0, terms0 = f(flat)  # iteration 0: the starts themselves (one rollout each)
  rec.add(loss0, terms0, z, 1, "generation")
  best_flat, best_loss = flat, np.full(n, np.inf)
  active = np.ones(n, bool)
  for g in range(generations):
    ts = time.time()
    key, ka, kt = jax.random.split(key, 3)
    x, state = es.ask(ka, state)                       # (S, P, D)
    loss, terms = f(x.reshape(n * pop, -1))
    loss = np.asarray(loss, float).reshape(n, pop)
    ok = np.where(np.isfinite(loss), loss, np.inf)
    j = np.argmin(ok, axis=1)                           # each start's best of this generation
    gen_best = ok[np.arange(n), j]
    pts = x[np.arange(n), j]
    terms_best = jax.tree.map(lambda a: np.asarray(a).reshape((n, pop) + a.shape[1:])[
        np.arange(n), j], terms)
    rec.add(np.where(np.isfinite(gen_best), gen_best, np.nan), terms_best,
            jax.vmap(unravel)(pts), pop, "generation")
    better = gen_best < best_loss
    best_loss = np.where(better, gen_best, best_loss)
    best_flat = jnp.where(jnp.asarray(better)[:, None], pts, best_flat)
    state = es.tell(kt, x, jnp.asarray(loss, x.dtype), state)
    rec.line(g, generations - 1, gen_best, active, time.time() - ts)
  return jax.vmap(unravel)(best_flat)


def run(cfg: dict, out_dir: str | Path | None = None, steps: int | None = None,
        progress=print, validate: bool = True) -> dict:
  """Runs the tuning of a validated config; writes into ``out_dir`` (default tune.output).

  Files: ``tuned.toml`` and ``best.json`` (rewritten atomically at every improvement),
  ``fixed.toml`` (the tuned values as a sweep ``[fixed]`` table), ``history.json`` (loss and
  terms per iteration and start, the rollouts spent per start, non-finite events),
  ``loss.png`` / ``loss.pdf``, ``summary.json`` (before/after: soft terms, the ordinary-rollout
  check of the start and of every start's best, and ``success`` against ``[success]``),
  ``starts/start_I.toml`` (every start's best as a controller file, written at the end).
  ``steps`` overrides ``tune.steps`` (gradient steps, or CMA-ES generations for ``cma_es``).
  """
  import jax
  from mjx_mouse.analysis import plots
  from mjx_mouse.core import model, muscles

  t = cfg["raw"]["tune"]
  method = t["method"]
  n_steps = int(steps or t["steps"])
  out = Path(out_dir or t["output"])
  out.mkdir(parents=True, exist_ok=True)
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  with jax.enable_x64(t["precision"] == "float64"):
    setup = build(cfg)
    rec = _Record(cfg, setup, names, out, progress)
    z = starts(setup["z0"], t["starts"], t["start_spread"], t["seed"])
    plan = {"gradient": f"{n_steps} steps of {t['optimizer']} on the gradient ({t['mode']} mode)",
            "smoothed": f"{n_steps} steps of {t['optimizer']} on the smoothed gradient "
                        f"({t['smooth_samples']} samples, sigma {t['smooth_sigma']})",
            "cma_es": f"{n_steps} CMA-ES generations of {t['population']}",
            "hybrid": f"{t['es_generations']} CMA-ES generations of {t['population']}, then "
                      f"{n_steps} steps of {t['optimizer']} on the gradient"}[method]
    progress(f"tune {cfg['path']}: objective {t['objective']}, {len(cfg['free'])} free leaves "
             f"({sum(f['x0'].size for f in cfg['free'].values())} numbers), {t['starts']} "
             f"start(s), {plan}, {t['precision']}, solver iterations "
             f"{setup['iterations'] or 'file'}, belt speeds {cfg['raw']['sim']['speeds']} m/min")
    t0 = time.time()
    if method == "cma_es":
      _evolve(cfg, setup, z, n_steps, rec)
    elif method == "hybrid":
      z = _evolve(cfg, setup, z, t["es_generations"], rec)
      _descend(cfg, setup, z, n_steps, rec, "step")
    else:
      _descend(cfg, setup, z, n_steps, rec, "step")
    wall = time.time() - t0
    start_x = {n: np.asarray(f["x0"], float) for n, f in cfg["free"].items()}
  best = rec.best
  history = np.array(rec.hist)
  loss0 = float(history[0, 0])
  rollout_steps = int(round(cfg["raw"]["sim"]["duration_s"] / setup["hl"].timestep)) * len(
      cfg["raw"]["sim"]["speeds"])
  summary = {"config": cfg["path"], "objective": t["objective"], "method": method,
             "belt_speeds_m_per_min": cfg["raw"]["sim"]["speeds"],
             "steps_run": len(rec.hist) - 1,
             "wall_s": wall, "loss_start0_initial": loss0, "best": {
                 "loss": best["loss"], "step": best["step"], "start": best["start"],
                 "x": {n: v.tolist() for n, v in best.get("x", {}).items()},
                 "terms": best.get("terms")},
             "initial_terms_start0": {n: v[0] for n, v in rec.terms[0].items()},
             "reduction": 1.0 - best["loss"] / loss0 if loss0 > 0 else float("nan"),
             "nonfinite_events": rec.events, "backtracks": rec.backtracks,
             "rollouts_per_start": rec.spent, "physics_steps_per_rollout": rollout_steps,
             "start_best_loss": [float(v) if np.isfinite(v) else None for v in rec.own_best],
             "mode": t["mode"], "precision": t["precision"],
             "solver_iterations": setup["iterations"], "device": str(jax.devices()[0]),
             # the ordinary-rollout spec of the tuned values (hard_check), to re-simulate them
             "run_spec": run_spec(cfg).to_dict()}
  (out / "history.json").write_text(json.dumps(
      {"loss": [[None if not np.isfinite(v) else float(v) for v in row] for row in history],
       "terms": rec.terms, "rollouts": rec.rollouts, "phase": rec.phase,
       "nonfinite_events": rec.events}))
  figs = plots.plot_losses(history, out / "loss", f"{t['objective']} ({method}): "
                           f"{Path(cfg['path']).name}")
  if validate and "x" in best:
    progress("checking the start and every start's best in the ordinary rollout (hard contacts, "
             "file's solver)")
    done = [i for i, x in enumerate(rec.own_x) if x is not None]
    xs = {n: np.stack([start_x[n]] + [rec.own_x[i][n] for i in done]) for n in start_x}
    checks = hard_checks(cfg, xs)
    summary["check_start"] = checks[0]
    per = {i: c for i, c in zip(done, checks[1:])}
    summary["check_best"] = per[best["start"]]
    summary["check_starts"] = [per.get(i) for i in range(t["starts"])]
    if cfg["raw"].get("success"):
      judged = [success(cfg, per[i]) if i in per else {"reached": False, "terms": {}}
                for i in range(t["starts"])]
      summary["success"] = {"best": success(cfg, per[best["start"]]),
                            "starts_reached": [j["reached"] for j in judged],
                            "rate": float(np.mean([bool(j["reached"]) for j in judged]))}
      progress(f"success: {sum(bool(j['reached']) for j in judged)} of {t['starts']} starts "
               f"reach the [success] criteria in the ordinary rollout")
  for i, x in enumerate(rec.own_x):  # every start's best, as a controller file (screens)
    if x is not None:
      (out / "starts").mkdir(exist_ok=True)
      _write_best(cfg, setup, {"loss": float(rec.own_best[i]), "step": rec.own_step[i],
                               "start": i, "x": x}, rec.names, out / "starts",
                  controller_only=f"start_{i}.toml")
  (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
  progress(f"best loss {best['loss']:.4g} (start {best['start']}, iteration {best['step']}); "
           f"initial {loss0:.4g}; {len(rec.hist) - 1} iterations, {rec.spent} rollouts per "
           f"start, in {wall:.0f} s")
  progress(f"wrote {out / 'tuned.toml'}, {out / 'fixed.toml'}, {out / 'summary.json'}, "
           + ", ".join(str(f) for f in figs))
  summary["history"] = history
  return summary


def _write_best(cfg: dict, setup: dict, best: dict, names, out: Path,
                controller_only: str | None = None) -> None:
  """Writes ``tuned.toml``, ``fixed.toml`` and ``best.json`` for ``best``; with
  ``controller_only`` only the controller file, under that name."""
  import jax
  import jax.numpy as jnp
  from mjx_mouse.core import params as P
  # in the tuning precision whatever the caller's x64 state (the start files are written after
  # the tuning's x64 block: float64 values were cut to float32, 1e-5 off tuned.toml's)
  header = [f"tuned by `mjx-mouse tune {cfg['path']}`: objective {cfg['raw']['tune']['objective']},"
            f" loss {best['loss']:.6g} (start {best['start']}, step {best['step']})",
            "free: " + ", ".join(cfg["free"]), "the cerebellum is off here as during tuning; "
            "the experiment switches it per run"]
  tuned = {"objective": cfg["raw"]["tune"]["objective"], "loss": best["loss"],
           "step": float(best["step"]), "start": float(best["start"])}
  with jax.enable_x64(setup["dtype"] == jnp.float64):
    params = setup["assemble"]({n: jnp.asarray(v, setup["dtype"]) for n, v in best["x"].items()})
    params = params._replace(cerebellum=params.cerebellum._replace(enabled=jnp.asarray(False)))
    text = P.controller_text(params, names, header, tuned, setup["sim"])
  if controller_only:
    atomic_write(out / controller_only, text)
    return
  atomic_write(out / "tuned.toml", text)
  fixed = ["# tuned values as a sweep [fixed] table (paste into a sweep config)", "[fixed]"]
  fixed += [f'"{KNOBS.get(n, n)}" = {P._fmt(v) if np.asarray(v).ndim < 2 else json.dumps(np.round(np.asarray(v), 6).tolist())}'
            for n, v in best["x"].items()]
  atomic_write(out / "fixed.toml", "\n".join(fixed) + "\n")
  atomic_write(out / "best.json", json.dumps(
      {k: v for k, v in best.items() if k != "x"} | {"x": {n: np.asarray(v).tolist()
                                                       for n, v in best["x"].items()}},
      indent=1, default=float))
