"""The tuning specification: a tune TOML as a frozen, typed :class:`TuneSpec`, validated once,
when it is built, before anything is compiled.

A config (``configs/tune_gait.toml``, ``configs/tune_symmetry.toml``, ``configs/tuning/``)
names the free parameters by dotted name (``params.leaf_names``; the per-leg knobs ``knob.y``,
``knob.flexion_duration``, ``knob.e1_onset`` are names of ``cerebellum.y0``,
``knobs.flexion_duration``, ``knobs.e1_onset``) with bounds, the objective's targets and
weights (``[targets]``, ``[target_weights]``, ``[scales]``), optional ``[success]`` criteria,
the search method and the tuning runs' own settings (``[tune]``: settle time, belt speeds,
soft-contact temperatures), and of the shared tables (``config/schema.py``) ``[protocol]``
(duration, one belt speed, ratio, fast side), ``[model]`` (solver iterations, backend),
``[sim]`` (checkpoint, truncate_s) and ``[controller] file`` (the start). Every error is one
:class:`ConfigError` line naming the file, the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import types
from pathlib import Path

import numpy as np

from mjx_mouse.analysis.objectives import GAIT_TERMS
from mjx_mouse.config import bounds as B
from mjx_mouse.config import schema, spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.tables import check, check_tables
from mjx_mouse.core import params as P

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
SYMMETRY_TERMS = ("e_t_s",)
# [success] criteria: per gait term one of {abs = d} (|v - target| <= d), {rel = r}
# (|v - target| <= r |target|) or {range = [lo, hi]}; stance toe speed as the ratio to the belt.
SUCCESS_KINDS = ("abs", "rel", "range")
MAX_SPEEDS = 16  # belt speeds one controller is tuned at, at most
JAX_ONLY = ("gradient tuning runs on the JAX backend only ('jax'): gradients are taken through "
            "MJX's JAX step, not Warp's")

OWN = {
    "tune": {"objective": str, "output": str, "steps": int, "learning_rate": float,
             "clip_norm": float, "starts": int, "start_spread": float, "seed": int,
             "mode": str, "precision": str, "optimizer": str, "backtrack": bool,
             "method": str, "population": int, "sigma": float, "smooth_samples": int,
             "smooth_sigma": float, "es_generations": int, "check_candidates": int,
             "settle_s": float, "belt_speeds_m_per_min": list,
             "contact_temperature_m": float, "order_temperature_m": float},
    "free": None, "perturb": None, "targets": None, "target_weights": None, "scales": None,
    "success": None,
}
# the keys of the shared tables a tune file uses (the rest of a run is the tuning's own)
USED = {"protocol": ("duration_s", "base_speed_m_per_min", "ratio", "fast_side"),
        "model": ("solver_iterations", "backend"), "sim": ("checkpoint", "truncate_s"),
        "controller": ("file",)}
OPTIONAL = {"tune.start_spread", "tune.seed", "tune.mode", "tune.precision", "tune.optimizer",
            "tune.backtrack", "tune.method", "tune.population", "tune.sigma",
            "tune.smooth_samples", "tune.smooth_sigma", "tune.es_generations",
            "tune.belt_speeds_m_per_min", "tune.contact_temperature_m",
            "tune.order_temperature_m", "tune.check_candidates"}
DEFAULTS = {"tune": {"start_spread": 0.0, "seed": 0, "mode": "reverse", "precision": "float64",
                     "optimizer": "adam", "backtrack": False, "method": "cma_es",
                     "population": 16, "sigma": 0.3, "smooth_samples": 8, "smooth_sigma": 0.1,
                     "es_generations": 10, "contact_temperature_m": 2e-5,
                     "order_temperature_m": 1e-3, "check_candidates": 1},
            "protocol": {"fast_side": "right", "ratio": 1.0},
            "sim": {"truncate_s": 0.0, "checkpoint": True},
            "model": {"backend": "jax"}}
SPEED_KEYS = ("protocol.base_speed_m_per_min", "tune.belt_speeds_m_per_min")
_T, _P, _S, _M = (DEFAULTS[t] for t in ("tune", "protocol", "sim", "model"))


def has_evosax() -> bool:
  """Whether evosax (CMA-ES) can be imported."""
  try:
    import evosax  # noqa: F401 (optional dependency)
    return True
  except ImportError:
    return False


def _is_number(x) -> bool:
  return isinstance(x, (int, float)) and not isinstance(x, bool)


def _num_list(key: str, v) -> np.ndarray:
  """A finite number or a (nested) list of finite numbers, as float array."""
  check(_is_number(v) or isinstance(v, list), key, v, "must be a number or a list of numbers")
  try:
    a = np.asarray(v, float)
  except (TypeError, ValueError):
    raise ConfigError(f"{key} = {v!r}: must be a number or a (rectangular) list of numbers") from None
  check(np.all(np.isfinite(a)), key, v, "must be finite")
  return a


def _fit(key: str, a: np.ndarray, shape: tuple) -> np.ndarray:
  try:
    return np.broadcast_to(a, shape).astype(float)
  except ValueError:
    raise ConfigError(f"{key} = {a.tolist()!r}: shape {a.shape} does not fit the parameter's "
                      f"shape {shape}") from None


def _frozen_array(a) -> np.ndarray:
  a = np.array(a, float)
  a.setflags(write=False)
  return a


def param_shapes(controller: str | None = None) -> dict:
  """Dotted name -> (shape, start value) of every tunable (floating) leaf and knob; start
  values from the ``controller`` file (default models/controller.toml)."""
  base = SP.resolve(SP.RunSpec(controller=SP.ControllerSpec(file=controller))).params
  out = {}
  for n in P.leaf_names(base):
    v = np.asarray(P.get(base, n))
    if np.issubdtype(v.dtype, np.floating):
      out[n] = (tuple(v.shape), np.asarray(v, float))
  for n, leaf in KNOBS.items():
    out[n] = out[leaf]
  return out


@dataclasses.dataclass(frozen=True, eq=False)
class FreeParam:
  """One free parameter in the bounded space: ``lo < x0 < hi`` entry by entry, arrays of the
  parameter's shape (read-only)."""
  name: str
  lo: np.ndarray
  hi: np.ndarray
  x0: np.ndarray  # the start: the controller file's value, perturbed by [perturb]

  def __post_init__(self):
    for f in ("lo", "hi", "x0"):
      object.__setattr__(self, f, _frozen_array(getattr(self, f)))
    key = f"free.{self.name}"
    check(bool(np.all(self.lo < self.hi)), key, {"lo": self.lo.tolist(), "hi": self.hi.tolist()},
          "need lo < hi for every entry")
    inside = bool(np.all((self.x0 > self.lo) & (self.x0 < self.hi)))
    check(inside, key, {"start": np.round(self.x0, 4).tolist()},
          f"the start value must lie strictly inside (lo, hi) = ({self.lo.tolist()}, "
          f"{self.hi.tolist()})")

  @property
  def leaf(self) -> str:
    """The dotted name of the Params leaf it sets (a knob's leaf for ``knob.*``)."""
    return KNOBS.get(self.name, self.name)


@dataclasses.dataclass(frozen=True)
class MethodSpec:
  """The search method and its settings (``[tune]``; :data:`METHODS`)."""
  steps: int                    # gradient steps, or CMA-ES generations for cma_es
  learning_rate: float
  clip_norm: float              # global-norm clipping of the gradient before the optimiser
  name: str = _T["method"]      # METHODS
  optimizer: str = _T["optimizer"]  # OPTIMIZERS
  backtrack: bool = _T["backtrack"]  # undo a step that raised the loss, halve the next
  mode: str = _T["mode"]        # "reverse" (jax.grad) or "forward" (jax.jacfwd)
  population: int = _T["population"]  # CMA-ES points per generation and start
  sigma: float = _T["sigma"]    # CMA-ES initial step, in z
  smooth_samples: int = _T["smooth_samples"]  # smoothed: perturbed gradients per step
  smooth_sigma: float = _T["smooth_sigma"]  # smoothed: SD of the perturbation, in z
  es_generations: int = _T["es_generations"]  # hybrid: CMA-ES generations, then gradient steps

  def __post_init__(self):
    for k in ("steps", "learning_rate", "clip_norm"):
      B.check(k, getattr(self, k), f"tune.{k}", ConfigError)
    check(self.mode in ("reverse", "forward"), "tune.mode", self.mode, "'reverse' or 'forward'")
    check(self.optimizer in OPTIMIZERS, "tune.optimizer", self.optimizer,
          f"one of {list(OPTIMIZERS)}")
    check(self.name in METHODS, "tune.method", self.name, f"one of {list(METHODS)}")
    for k, bound in (("population", "population"), ("sigma", "es_sigma"),
                     ("smooth_samples", "smooth_samples"), ("smooth_sigma", "smooth_sigma"),
                     ("es_generations", "es_generations")):
      B.check(bound, getattr(self, k), f"tune.{k}", ConfigError)
    if self.name in ("cma_es", "hybrid"):
      check(has_evosax(), "tune.method", self.name,
            "needs the evosax package, a dependency of mjx_mouse (pip install -e .), or use "
            "'gradient' / 'smoothed'")
    check(self.name not in ("smoothed", "hybrid") or self.mode == "reverse", "tune.mode",
          self.mode, f"tune.method = {self.name!r} uses reverse mode; forward mode is for "
          "tune.method = 'gradient'")

  @property
  def reverse_gradient(self) -> bool:
    """Whether the method takes reverse-mode gradients (they need 1 solver iteration)."""
    return self.mode == "reverse" and self.name in GRADIENT_METHODS


@dataclasses.dataclass(frozen=True)
class TuneSim:
  """The protocol of the tuning runs: tied belts at each of ``speeds`` (m/min), or
  one split belt at ``speed_ratio`` from t = 0, the measured window after ``settle_s``."""
  duration_s: float
  settle_s: float
  speeds: tuple[float, ...]
  speed_ratio: float = _P["ratio"]
  fast_side: str = _P["fast_side"]
  truncate_s: float = _S["truncate_s"]  # gradient windows (0: the whole rollout)
  checkpoint: bool = _S["checkpoint"]
  solver_iterations: int | None = None  # None: 1 for reverse-mode gradients, else the file's
  contact_temperature_m: float = _T["contact_temperature_m"]
  order_temperature_m: float = _T["order_temperature_m"]
  backend: str = _M["backend"]
  speeds_key: str = SPEED_KEYS[0]  # which key gave the speeds (error messages)

  def __post_init__(self):
    object.__setattr__(self, "speeds", tuple(float(v) for v in self.speeds))
    for k, bound in (("duration_s", "duration_s"), ("settle_s", "time_s"),
                     ("speed_ratio", "speed_ratio"), ("truncate_s", "time_s"),
                     ("contact_temperature_m", "temperature_m"),
                     ("order_temperature_m", "temperature_m")):
      B.check(bound, getattr(self, k), KEYS[k], ConfigError)
    check(self.settle_s < self.duration_s - 0.2, KEYS["settle_s"], self.settle_s,
          f"must be >= 0 and leave >= 0.2 s of the {self.duration_s} s rollout to measure")
    check(self.fast_side in ("left", "right"), KEYS["fast_side"], self.fast_side,
          "'left' or 'right'")
    if self.solver_iterations is not None:
      B.check("solver_iterations", self.solver_iterations, KEYS["solver_iterations"],
              ConfigError)
    check(self.backend == "jax", KEYS["backend"], self.backend, JAX_ONLY)

  @property
  def fast(self) -> int:
    """Index of the fast belt's leg (0 left, 1 right)."""
    return SP.FAST_SIDES.index(self.fast_side)


# TuneSim field -> the key of a tune file that sets it (error messages)
KEYS = {"duration_s": "protocol.duration_s", "speed_ratio": "protocol.ratio",
        "fast_side": "protocol.fast_side", "settle_s": "tune.settle_s",
        "contact_temperature_m": "tune.contact_temperature_m",
        "order_temperature_m": "tune.order_temperature_m", "truncate_s": "sim.truncate_s",
        "checkpoint": "sim.checkpoint", "solver_iterations": "model.solver_iterations",
        "backend": "model.backend"}


def _check_speeds(protocol: dict, tune: dict) -> tuple[list[float], str]:
  """The belt speeds of a tune file (``protocol.base_speed_m_per_min``, one speed, or
  ``tune.belt_speeds_m_per_min``, a list) and the key that gave them."""
  one, many = "base_speed_m_per_min" in protocol, "belt_speeds_m_per_min" in tune
  check(one != many, SPEED_KEYS[0], protocol.get("base_speed_m_per_min"),
        f"give exactly one of {SPEED_KEYS[0]} (one speed) and {SPEED_KEYS[1]} "
        "(a list: one controller tuned at several tied speeds at once)")
  if many:
    v = tune["belt_speeds_m_per_min"]
    check(1 <= len(v) <= MAX_SPEEDS and all(_is_number(x) for x in v), SPEED_KEYS[1], v,
          f"must be a list of 1 to {MAX_SPEEDS} numbers")
    B.check("belt_speed_m_per_min", v, SPEED_KEYS[1], ConfigError)
    return [float(x) for x in v], SPEED_KEYS[1]
  B.check("belt_speed_m_per_min", protocol["base_speed_m_per_min"], SPEED_KEYS[0], ConfigError)
  return [float(protocol["base_speed_m_per_min"])], SPEED_KEYS[0]


@dataclasses.dataclass(frozen=True)
class Objective:
  """What is minimised: ``gait`` (weighted squared errors of the soft gait terms against
  ``targets``, a number or one per belt speed; ``scales`` divide the errors) or ``symmetry``
  (the soft double-support asymmetry e_t, weight ``target_weights.e_t_s``, default 1)."""
  name: str
  targets: types.MappingProxyType = dataclasses.field(default_factory=dict)
  weights: types.MappingProxyType = dataclasses.field(default_factory=dict)
  scales: types.MappingProxyType = dataclasses.field(default_factory=dict)

  def __post_init__(self):
    for f in ("targets", "weights", "scales"):
      object.__setattr__(self, f, types.MappingProxyType(dict(getattr(self, f))))
    check(self.name in OBJECTIVES, "tune.objective", self.name, f"one of {list(OBJECTIVES)}")

  def validate(self, n_speeds: int) -> None:
    """Terms, numbers and weights against the objective, with ``n_speeds`` belt speeds."""
    if self.name == "gait":
      for tab, d in (("targets", self.targets), ("target_weights", self.weights),
                     ("scales", self.scales)):
        for k, v in d.items():
          check(k in GAIT_TERMS, f"{tab}.{k}", v, f"unknown gait term; allowed: {list(GAIT_TERMS)}")
          num = lambda x: _is_number(x) and math.isfinite(x)
          per_speed = (tab == "targets" and isinstance(v, list) and len(v) == n_speeds
                       and all(num(x) for x in v))
          check(num(v) or per_speed, f"{tab}.{k}", v, "must be a finite number" + (
              f" or a list of {n_speeds} (one per belt speed)" if tab == "targets" else ""))
      check(any(self.weights.get(k, 0) > 0 for k in GAIT_TERMS), "target_weights",
            dict(self.weights),
            "at least one positive weight")
      for k, v in self.weights.items():
        check(v >= 0, f"target_weights.{k}", v, "must be >= 0")
        check(v == 0 or k in self.targets, f"targets.{k}", None, "required (the term has a weight)")
      for k, v in self.scales.items():
        check(v > 0, f"scales.{k}", v, "must be > 0")
      return
    for k, v in self.weights.items():
      check(k in SYMMETRY_TERMS, f"target_weights.{k}", v, f"allowed: {list(SYMMETRY_TERMS)}")
      check(_is_number(v) and v > 0, f"target_weights.{k}", v, "must be a number > 0")

  def target(self, term: str, speed_index: int):
    """The target of ``term`` at the belt speed ``speed_index`` (None when it has none)."""
    t = self.targets.get(term)
    return t[speed_index] if isinstance(t, list) else t


def _is_range(val) -> bool:
  """Whether a [success] range is [lo, hi] of two numbers with lo < hi."""
  return isinstance(val, list) and len(val) == 2 and all(_is_number(x) for x in val) \
      and val[0] < val[1]


def _check_success(crit: dict, targets) -> dict:
  """[success] criteria {term: {kind: value}} checked against the gait terms and targets."""
  for k, v in crit.items():
    key = f"success.{k}"
    check(k in GAIT_TERMS, key, v, f"unknown gait term; allowed: {list(GAIT_TERMS)}")
    check(k in targets or (isinstance(v, dict) and set(v) == {"range"}), key, v,
          f"needs targets.{k} (or a {{range = [lo, hi]}} criterion)")
    check(isinstance(v, dict) and len(v) == 1 and next(iter(v)) in SUCCESS_KINDS, key, v,
          "must be one of {abs = d}, {rel = r}, {range = [lo, hi]}")
    kind, val = next(iter(v.items()))
    if kind == "range":
      check(_is_range(val), key, v, "range must be [lo, hi] with lo < hi")
    else:
      check(_is_number(val) and val > 0, key, v, f"{kind} must be a number > 0")
  return crit


def _check_symmetry_success(crit: dict) -> dict:
  """[success] of the symmetry objective: e_t_s (s) within {range = [lo, hi]} (it has no
  target, so no abs or rel criterion)."""
  for k, v in crit.items():
    key = f"success.{k}"
    check(k in SYMMETRY_TERMS, key, v, f"unknown term of the symmetry objective; allowed: "
          f"{list(SYMMETRY_TERMS)}")
    val = v.get("range") if isinstance(v, dict) and set(v) == {"range"} else None
    check(_is_range(val), key, v, "must be {range = [lo, hi]} in s with lo < hi")
  return crit


@dataclasses.dataclass(frozen=True)
class TuneSpec:
  """A tune config, validated: free parameters, objective, success criteria, protocol of the
  tuning runs, method, starts, precision, output. Build it with :meth:`from_toml`."""
  path: str                       # the config file
  output: str                     # output directory (tune.output)
  objective: Objective
  method: MethodSpec
  sim: TuneSim
  free: types.MappingProxyType    # name -> FreeParam, in the file's order
  starts: int                     # independent starts (vmapped)
  success: types.MappingProxyType = dataclasses.field(default_factory=dict)  # term -> {kind: value}
  start_spread: float = _T["start_spread"]  # SD of the starts around the first, in z
  seed: int = _T["seed"]
  precision: str = _T["precision"]  # of the tuning rollouts ("float64" or "float32")
  controller: str | None = None   # the start's controller file (absolute); None: the default
  # per start, its lowest-loss distinct points judged against [success] in the ordinary rollout
  check_candidates: int = _T["check_candidates"]

  def __post_init__(self):
    object.__setattr__(self, "free", types.MappingProxyType(dict(self.free)))
    object.__setattr__(self, "success", types.MappingProxyType(dict(self.success)))
    for k in ("starts", "start_spread", "seed", "check_candidates"):
      B.check(k, getattr(self, k), f"tune.{k}", ConfigError)
    check(self.check_candidates == 1 or bool(self.success), "tune.check_candidates",
          self.check_candidates, "must be 1 without [success] criteria (the candidates are "
          "judged by them)")
    check(self.precision in ("float64", "float32"), "tune.precision", self.precision,
          "'float64' or 'float32'")
    s = self.sim
    if s.solver_iterations is not None:
      check(self.method.mode == "forward" or s.solver_iterations == 1, KEYS["solver_iterations"],
            s.solver_iterations, "reverse mode needs 1 (lax.while_loop is not reverse-"
            "differentiable, mujoco issue #2259); use tune.mode = 'forward' for more")
    if self.objective.name == "symmetry":
      check(s.speed_ratio > 1, KEYS["speed_ratio"], s.speed_ratio,
            "the symmetry objective needs a split belt (> 1)")
      check(s.speeds_key != SPEED_KEYS[1], SPEED_KEYS[1], list(s.speeds),
            f"the symmetry objective takes one belt speed ({SPEED_KEYS[0]})")
    check(len(self.free) > 0, "free", {}, "at least one free parameter")
    self.objective.validate(len(s.speeds))
    if self.objective.name == "gait":
      _check_success(dict(self.success), self.objective.targets)
    else:
      _check_symmetry_success(dict(self.success))

  @classmethod
  def from_toml(cls, path: str | Path, overrides: dict | None = None) -> "TuneSpec":
    """Reads and validates a tune TOML before anything is compiled.

    ``overrides`` ({"table.key": value}, e.g. ``{"tune.method": "cma_es"}``) replace or add keys
    before the checks, which judge them as if they were in the file.
    Raises ConfigError (a cli.UsageError) naming the key, the value and what is allowed.
    """
    raw, _ = schema.read_toml(path)
    for dotted, v in (overrides or {}).items():
      table, _, key = dotted.partition(".")
      check(bool(key), dotted, v, "an override names TABLE.KEY")
      if dotted in SPEED_KEYS:  # one of the two speed keys at a time
        for k in SPEED_KEYS:
          t, _, kk = k.partition(".")
          raw.get(t, {}).pop(kk, None)
      raw.setdefault(table, {})[key] = v
    schema.check_names(raw, path, {**schema.shared(USED), **OWN}, "tune")
    try:
      return cls._from_tables(raw, path)
    except ConfigError as e:
      text = str(e)
      raise ConfigError(text if text.startswith(str(path)) else f"{path}: {text}") from None

  @classmethod
  def _from_tables(cls, raw: dict, path) -> "TuneSpec":
    for t in ("tune", "protocol", "free"):
      check(t in raw, f"[{t}]", None, "required table")
    schema.require(raw, path, "protocol", ("duration_s",))
    check_tables({t: v for t, v in raw.items() if t in OWN}, OWN, optional=OPTIONAL)
    t = {**DEFAULTS["tune"], **raw["tune"]}
    p = {**DEFAULTS["protocol"], **raw["protocol"]}
    objective = Objective(t["objective"], raw.get("targets", {}), raw.get("target_weights", {}),
                          raw.get("scales", {}))
    method = MethodSpec(**{f.name: t[{"name": "method"}.get(f.name, f.name)]
                           for f in dataclasses.fields(MethodSpec)})
    speeds, speeds_key = _check_speeds(raw["protocol"], t)
    backend = raw.get("model", {}).get("backend", _M["backend"])  # before warp's own check
    check(backend == "jax", KEYS["backend"], backend, JAX_ONLY)
    # the shared tables, each checked by its part of the run specification
    split = _is_number(p["ratio"]) and p["ratio"] > 1 and _is_number(p["duration_s"])
    run = schema.run_spec({**raw, "protocol": {**p, "base_speed_m_per_min": speeds[0],
                                               "t_post_s": p["duration_s"] if split else 0.0}},
                          path, defaults={k: DEFAULTS[k] for k in ("sim", "model")})
    sim = TuneSim(duration_s=run.protocol.duration_s, settle_s=t["settle_s"],
                  speeds=tuple(speeds), speeds_key=speeds_key, speed_ratio=run.protocol.ratio,
                  fast_side=run.protocol.fast_side, truncate_s=run.sim.truncate_s,
                  checkpoint=run.sim.checkpoint,
                  contact_temperature_m=t["contact_temperature_m"],
                  order_temperature_m=t["order_temperature_m"], backend=run.model.backend,
                  solver_iterations=run.model.solver_iterations)
    if objective.name == "symmetry":
      for tab in ("targets", "scales"):
        check(tab not in raw, tab, raw.get(tab), "not used by the symmetry objective")
    controller = run.controller.file  # the start's controller file (absolute); None: default
    return cls(path=str(path), output=t["output"], objective=objective, method=method,
               sim=sim, free=_free(raw, param_shapes(controller)),
               success=raw.get("success", {}), starts=t["starts"],
               start_spread=t["start_spread"], seed=t["seed"], precision=t["precision"],
               controller=controller, check_candidates=t["check_candidates"])

  @property
  def solver_iterations(self) -> int | None:
    """Of the tuning rollouts: reverse-mode gradients need 1 (mujoco #2259); None: the file's."""
    if self.sim.solver_iterations is not None:
      return self.sim.solver_iterations
    return 1 if self.method.reverse_gradient else None

  @property
  def n_free(self) -> int:
    """Free numbers (entries of all free parameters)."""
    return sum(f.x0.size for f in self.free.values())

  def replace(self, **fields) -> "TuneSpec":
    """A copy with ``fields`` replaced (parts too: ``sim=dataclasses.replace(spec.sim, ...)``),
    validated again."""
    return dataclasses.replace(self, **fields)

  def run_spec(self, duration: float | None = None, speed: float | None = None) -> SP.RunSpec:
    """The run specification of the tuning runs: belts at ``speed`` (default the first belt
    speed; split at ``speed_ratio`` from t = 0 to the end), learning off (y held at
    ``knob.y``)."""
    s = self.sim
    duration = duration or s.duration_s
    split = s.speed_ratio > 1
    return SP.RunSpec(
        protocol=SP.ProtocolSpec(base_speed_m_per_min=speed or s.speeds[0],
                                 duration_s=duration, ratio=s.speed_ratio, t_split_s=0.0,
                                 t_post_s=duration if split else 0.0, fast_side=s.fast_side),
        learning=SP.LearningSpec(enabled=False),
        controller=SP.ControllerSpec(file=self.controller))


def _free(raw: dict, shapes: dict) -> dict:
  """The [free] table (bounds fitted to each parameter's shape) with [perturb] applied to the
  starts: name -> FreeParam."""
  perturb = raw.get("perturb", {})
  free = {}
  for name, spec in raw["free"].items():
    key = f"free.{name}"
    check(name in shapes, key, spec, f"unknown parameter; allowed: {sorted(shapes)}")
    check(isinstance(spec, dict) and set(spec) == {"lo", "hi"}, key, spec,
          "must be a table {lo = ..., hi = ...} (numbers or lists matching the parameter)")
    shape, x0 = shapes[name]
    lo = _fit(f"{key}.lo", _num_list(f"{key}.lo", spec["lo"]), shape)
    hi = _fit(f"{key}.hi", _num_list(f"{key}.hi", spec["hi"]), shape)
    check(bool(np.all(lo < hi)), key, spec, "need lo < hi for every entry")
    free[name] = {"lo": lo, "hi": hi, "x0": x0.copy()}
  for name, spec in perturb.items():
    key = f"perturb.{name}"
    check(name in free, key, spec, f"only free parameters can be perturbed: {sorted(free)}")
    check(isinstance(spec, dict) and len(spec) >= 1 and set(spec) <= {"shift", "scale"}, key,
          spec, "must be a table with 'shift' (added) and/or 'scale' (multiplied)")
    f = free[name]
    if "scale" in spec:
      f["x0"] = f["x0"] * _fit(f"{key}.scale", _num_list(f"{key}.scale", spec["scale"]),
                               f["x0"].shape)
    if "shift" in spec:
      f["x0"] = f["x0"] + _fit(f"{key}.shift", _num_list(f"{key}.shift", spec["shift"]),
                               f["x0"].shape)
  return {name: FreeParam(name, **f) for name, f in free.items()}
