"""The run specification: what one simulation is, in frozen, validated, typed parts, and the one
resolver from it to what the core runs, ``(Hindlimb, SimConfig, Params)``.

Every command (run, experiment, sweep, tune, render, bench) describes its simulations as a
:class:`RunSpec` and calls :func:`resolve`; none builds a ``SimConfig`` or default params
itself. A spec is plain data: ``to_dict`` / ``from_dict`` round-trip it through JSON, and the
resolved spec is stored with every output (with a SHA-256 of each file it names), so that any
result can be re-simulated from its own files.

Units: SI, except ``*_m_per_min`` (belt speeds, at the edge where people speak m/min).
``None`` in a field means "the model file's / controller file's value".
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from pathlib import Path
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from mjx_mouse.config import bounds as B
from mjx_mouse.config import learning as L
from mjx_mouse.config import parameter_files as PF
from mjx_mouse.config.errors import ConfigError, check_file, unknown
from mjx_mouse.core import model, params as P, protocol, rollout as R
from mjx_mouse.core.rollout import DIFFERENTIABLE
from mjx_mouse.paths import MODELS_DIR

FAST_SIDES = ("left", "right")
# How the split belts relate to the tied speed (index = core.protocol's SLOW_AT_BASE /
# MEAN_AT_BASE): the slow belt at it, or the two belts' mean at it (the Carey lab's protocol)
SPLIT_SPEEDS = ("slow_at_base", "mean_at_base")
# MJX's implementations (= core.model.BACKENDS): "jax" (default, float32 or x64) or "warp"
# (MJX's Warp backend, float32; needs the optional extra, ``pip install 'mjx-mouse[warp]'``)
BACKENDS = ("jax", "warp")
SEED_PHASE_SD = 0.3  # rad, SD of the initial-phase jitter of a seed ("an individual")
# Parameters an individual's optional jitter scales (``RunSpec.individual_sd``): each element by
# its own factor N(1, individual_sd), drawn in this order from the seed's own stream
# (models/individuals.toml and docs/parameters.md: values and their source).
INDIVIDUAL_PARAMS = ("cpg.omega", "cpg.onset", "muscle.f_max")
INDIVIDUAL_STREAM = 0x1D  # second entropy word of the jitter stream (the phases use the seed alone)


def _fail(key: str, value, allowed: str):
  raise ConfigError(f"{key} = {value!r}: {allowed}")


def _number(key: str, v, lo: float = -math.inf, hi: float = math.inf, *, lo_open=False,
            integer=False, optional=False):
  """Checks one number: type, finite, inside [lo, hi] (lo excluded with ``lo_open``)."""
  if v is None and optional:
    return
  kind = "an integer" if integer else "a number"
  if isinstance(v, bool) or not isinstance(v, (int,) if integer else (int, float)):
    _fail(key, v, f"must be {kind}")
  if not math.isfinite(v):
    _fail(key, v, "must be finite")
  if (v <= lo if lo_open else v < lo) or v > hi:
    _fail(key, v, f"must be {'>' if lo_open else '>='} {lo:g}" + (f" and <= {hi:g}" if
                                                                  hi < math.inf else ""))


def _bound(name: str, key: str, v):
  """``bounds.check`` of an optional value (None = the file's), as a ConfigError."""
  if v is not None:
    B.check(name, v, key, ConfigError)


def _choice(key: str, v, allowed: tuple):
  if v not in allowed:
    _fail(key, v, f"one of {list(allowed)}")


def _flag(key: str, v, optional=False):
  if not (isinstance(v, bool) or (optional and v is None)):
    _fail(key, v, "must be true or false")


def check_backend(key: str, v) -> str:
  """``v`` if it names an MJX backend that can run here, else a one-line ConfigError naming
  ``key`` (``warp`` needs warp-lang installed; checked without compiling anything)."""
  _choice(key, v, BACKENDS)
  if v == "warp":
    if not model.warp_installed():
      _fail(key, v, "needs warp-lang, which is not installed here; pip install "
            "'mjx-mouse[warp]' (or use 'jax')")
  return v


def _file(key: str, v):
  if v is not None:
    check_file(key, v, ConfigError)


@dataclasses.dataclass(frozen=True)
class ModelSpec:
  """The MJCF model and its solver."""
  file: str | None = None               # None = models/hindlimb.xml
  timestep_s: float | None = None       # s; None = the file's (0.25 ms)
  solver_iterations: int | None = None  # None = the file's
  ls_iterations: int | None = None      # None = the file's
  x64: bool = False                     # float64 model arrays (inside jax.enable_x64)
  backend: str = "jax"                  # MJX implementation (BACKENDS)

  def __post_init__(self):
    _file("model.file", self.file)
    _bound("timestep_s", "model.timestep_s", self.timestep_s)
    _bound("solver_iterations", "model.solver_iterations", self.solver_iterations)
    _bound("solver_iterations", "model.ls_iterations", self.ls_iterations)
    _flag("model.x64", self.x64)
    if self.x64 and self.backend != "jax":
      _fail("model.x64", self.x64, f"float64 runs on the JAX backend only (model.backend = "
            f"{self.backend!r})")
    check_backend("model.backend", self.backend)


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
  """Parameter files of the muscles and the controller (CPG, weights, learning, [sim])."""
  file: str | None = None     # controller TOML; None = models/controller.toml
  muscles: str | None = None  # muscle TOML; None = models/muscles.toml
  reset_enabled: bool = True  # hip-reflex phase reset

  def __post_init__(self):
    _file("controller.file", self.file)
    _file("controller.muscles", self.muscles)
    _flag("controller.reset_enabled", self.reset_enabled)
    _check_parameter_files(*self.paths())

  def paths(self) -> tuple[Path, Path]:
    """(controller file, muscle file), the defaults of models/ for None."""
    return (Path(self.file or MODELS_DIR / "controller.toml"),
            Path(self.muscles or MODELS_DIR / "muscles.toml"))


def _check_parameter_files(controller: Path, muscles: Path) -> None:
  """The one schema of the controller and muscle files (config/parameter_files.py), the
  controller's ``[sim]`` table as a :class:`SimSpec`; checked once per file contents."""
  stamp = lambda p: (str(p), p.stat().st_mtime_ns, p.stat().st_size)
  _checked(stamp(controller), stamp(muscles))


@functools.lru_cache(maxsize=64)
def _checked(controller: tuple, muscles: tuple) -> None:
  names = PF.check_muscles(muscles[0])
  SimSpec.from_file_table(PF.check_controller(controller[0], names), controller[0])


@dataclasses.dataclass(frozen=True)
class ProtocolSpec:
  """Belts over time: tied at ``base_speed`` until ``t_split_s``, split until ``t_post_s``,
  tied again to ``duration_s`` (tied: ratio 1). In the split the ``fast_side`` belt runs
  ``ratio`` times as fast as the other; ``split_speeds`` ``"slow_at_base"``: the slow belt at
  ``base_speed``, the fast at ``ratio x base_speed``; ``"mean_at_base"``: their mean at
  ``base_speed`` (slow ``2 base_speed / (1 + ratio)``)."""
  base_speed_m_per_min: float = 6.0
  duration_s: float = 10.0
  ratio: float = 1.0
  t_split_s: float = 0.0
  t_post_s: float = 0.0
  fast_side: str = "right"
  split_speeds: str = "slow_at_base"

  def __post_init__(self):
    _bound("belt_speed_m_per_min", "protocol.base_speed_m_per_min", self.base_speed_m_per_min)
    _bound("duration_s", "protocol.duration_s", self.duration_s)
    _bound("speed_ratio", "protocol.ratio", self.ratio)
    _bound("time_s", "protocol.t_split_s", self.t_split_s)
    _bound("time_s", "protocol.t_post_s", self.t_post_s)
    if self.ratio != 1.0 and not (self.t_split_s < self.t_post_s <= self.duration_s):
      _fail("protocol.t_split_s / t_post_s", (self.t_split_s, self.t_post_s),
            f"a split needs t_split_s < t_post_s <= duration_s = {self.duration_s}")
    _choice("protocol.fast_side", self.fast_side, FAST_SIDES)
    _choice("protocol.split_speeds", self.split_speeds, SPLIT_SPEEDS)

  @classmethod
  def tied(cls, speed_m_per_min: float, duration_s: float) -> "ProtocolSpec":
    return cls(base_speed_m_per_min=speed_m_per_min, duration_s=duration_s)

  @property
  def fast_index(self) -> int:
    """0 = left belt fast, 1 = right."""
    return FAST_SIDES.index(self.fast_side)

  @property
  def split_index(self) -> int:
    """0 = slow belt at the base speed, 1 = the belts' mean at it (``core.protocol``)."""
    return SPLIT_SPEEDS.index(self.split_speeds)


@dataclasses.dataclass(frozen=True)
class LearningSpec:
  """The cerebellar learning rule (None = the controller file's value): a named ``rule`` of
  ``models/learning_rules.toml`` (applied first), then the explicit fields
  (``core/cerebellum.py`` and docs/learning.md say what each does)."""
  enabled: bool | None = None
  alpha: float | None = None      # rad/s, learning rate alpha* (b of the first process)
  y_max: float | None = None      # rad, bound on |y|
  signed_ds: bool | None = None   # signed DS (Appendix A)
  e_max: float | None = None      # s, saturation of the teaching signal; inf = linear rule
  rule: str | None = None         # a rule of models/learning_rules.toml
  retention: float | None = None  # a of the first process per update, (0, 1]
  alpha_slow: float | None = None  # rad/s, b of the second (slow) process; 0 = one state
  retention_slow: float | None = None  # a of the second process, (0, 1]
  normalise: bool | None = None   # error as a fraction of the stride period
  t_ref: float | None = None      # s, reference stride period of the normalised error
  split_flexion: float | None = None  # share of y added to the flexion duration
  split_e1: float | None = None   # share of y added to the E1 onset
  once_per_stride: bool | None = None  # update only at the end of the fast leg's DS
  spatial_alpha: float | None = None  # rad/m per stride, rate of the spatial channel; 0 = off
  spatial_retention: float | None = None  # a_s of the spatial channel per stride, (0, 1]

  def __post_init__(self):
    _flag("learning.enabled", self.enabled, optional=True)
    _bound("alpha_rad_per_s", "learning.alpha", self.alpha)
    _bound("y_max_rad", "learning.y_max", self.y_max)
    _flag("learning.signed_ds", self.signed_ds, optional=True)
    _bound("e_max_s", "learning.e_max", self.e_max)
    if self.rule is not None:
      L.check_rule(self.rule, "learning.rule")
    for key in L.SHAPE_KEYS:
      if key != "e_max" and getattr(self, key) is not None:
        L.check_key(key, getattr(self, key), "learning")
    _bound("spatial_alpha_rad_per_m", "learning.spatial_alpha", self.spatial_alpha)
    _bound("retention", "learning.spatial_retention", self.spatial_retention)

  def leaves(self) -> dict:
    """{CerebellumParams leaf: value} of the set fields (the rule excluded)."""
    names = {"signed_ds": "signed", **{k: v[0] for k, v in L.SHAPE_KEYS.items()}}
    return {names.get(f.name, f.name): getattr(self, f.name) for f in dataclasses.fields(self)
            if f.name != "rule" and getattr(self, f.name) is not None}


@dataclasses.dataclass(frozen=True)
class SimSpec:
  """Static simulation settings over the controller file's ``[sim]`` table (None = its value;
  see ``rollout.SimConfig`` for their meaning)."""
  record_every_s: float = 0.0          # s between trace records; 0 = no traces
  record_every: int | None = None      # physics steps between records (instead of the above)
  muscle_substeps: int | None = None
  scan_unroll: int | None = None
  smooth_pulses: bool | None = None
  contact_threshold_m: float | None = None
  debounce_s: float | None = None
  max_strides: int | None = None       # per leg (while streaming: kept on the host)
  segment_s: float | None = None       # s, stream the strides out every segment (0 = one scan)
  stream_strides: int | None = None    # per-leg device ring while streaming
  reset: str | None = None             # "hard" | "interpolated"
  events: bool | None = None
  checkpoint: bool | None = None
  truncate_s: float | None = None

  def __post_init__(self):
    _number("sim.record_every_s", self.record_every_s, 0.0)
    _number("sim.record_every", self.record_every, 0, integer=True, optional=True)
    _bound("muscle_substeps", "sim.muscle_substeps", self.muscle_substeps)
    _bound("scan_unroll", "sim.scan_unroll", self.scan_unroll)
    _flag("sim.smooth_pulses", self.smooth_pulses, optional=True)
    _number("sim.contact_threshold_m", self.contact_threshold_m, 0.0, 1e-2, optional=True)
    _number("sim.debounce_s", self.debounce_s, 0.0, 0.1, optional=True)
    _number("sim.max_strides", self.max_strides, 1, 100_000, integer=True, optional=True)
    _number("sim.segment_s", self.segment_s, 0.0, 1000.0, optional=True)
    _number("sim.stream_strides", self.stream_strides, 2, 100_000, integer=True, optional=True)
    if self.reset is not None:
      _choice("sim.reset", self.reset, ("hard", "interpolated"))
    _flag("sim.events", self.events, optional=True)
    _flag("sim.checkpoint", self.checkpoint, optional=True)
    _number("sim.truncate_s", self.truncate_s, 0.0, optional=True)

  @classmethod
  def from_file_table(cls, table: dict, where: str) -> "SimSpec":
    """The ``[sim]`` table of controller file ``where`` as a SimSpec: every field but the
    record interval, by the same key as a config's ``[sim]``; ConfigError
    ``"WHERE: sim.KEY = VALUE: ..."``."""
    fields = [f.name for f in dataclasses.fields(cls) if not f.name.startswith("record_every")]
    for k, v in table.items():
      if k not in fields:
        _fail(f"{where}: sim.{k}", v, unknown("key", k, fields, old=f"sim.{k}"))
      try:
        cls(**{k: v})
      except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return cls(**table)

  @classmethod
  def differentiable(cls, **overrides) -> "SimSpec":
    """The switches of gradient tuning (``rollout.DIFFERENTIABLE``), then ``overrides``."""
    return cls(**{**DIFFERENTIABLE, **overrides})

  def overrides(self) -> dict:
    """The set fields as ``SimConfig`` keyword overrides (record interval excluded)."""
    return {P.SIM_KEYS.get(f.name, f.name): getattr(self, f.name) for f in dataclasses.fields(self)
            if f.name not in ("record_every_s", "record_every")
            and getattr(self, f.name) is not None}


@dataclasses.dataclass(frozen=True)
class RunSpec:
  """One simulation. ``fixed`` are dotted-parameter overrides (``P.leaf_names``); ``seed`` > 0
  is an individual: its initial CPG phases are jittered (0 keeps [0, pi]) and, with
  ``individual_sd`` > 0, every element of :data:`INDIVIDUAL_PARAMS` is scaled by its own
  factor N(1, individual_sd) (after ``fixed``; seed 0: none)."""
  protocol: ProtocolSpec = ProtocolSpec()
  model: ModelSpec = ModelSpec()
  controller: ControllerSpec = ControllerSpec()
  learning: LearningSpec = LearningSpec()
  sim: SimSpec = SimSpec()
  fixed: tuple[tuple[str, Any], ...] = ()
  seed: int = 0
  individual_sd: float = 0.0  # relative SD of the individual's parameter jitter (0: phases only)

  def __post_init__(self):
    for name, typ in (("protocol", ProtocolSpec), ("model", ModelSpec),
                      ("controller", ControllerSpec), ("learning", LearningSpec),
                      ("sim", SimSpec)):
      if not isinstance(getattr(self, name), typ):
        _fail(name, getattr(self, name), f"must be a {typ.__name__}")
    _bound("seed", "seed", self.seed)
    _bound("individual_sd", "individual_sd", self.individual_sd)
    object.__setattr__(self, "fixed", tuple((str(k), _frozen(v)) for k, v in dict(self.fixed).items()))

  def replace(self, **parts) -> "RunSpec":
    """A copy with whole parts replaced, or fields by ``part__field`` (e.g. ``protocol__ratio``)."""
    direct = {k: v for k, v in parts.items() if "__" not in k}
    for k, v in parts.items():
      if "__" in k:
        part, field = k.split("__", 1)
        base = direct.get(part, getattr(self, part))
        direct[part] = dataclasses.replace(base, **{field: v})
    return dataclasses.replace(self, **direct)

  def with_fixed(self, **values) -> "RunSpec":
    """Adds dotted-name overrides (``with_fixed(**{"cpg.omega": 18.0})``)."""
    return dataclasses.replace(self, fixed=tuple({**dict(self.fixed), **values}.items()))

  def to_dict(self) -> dict:
    """Plain data (JSON-ready), with the SHA-256 of every file the spec reads."""
    d = {f.name: (dataclasses.asdict(getattr(self, f.name))
                  if dataclasses.is_dataclass(getattr(self, f.name)) else getattr(self, f.name))
         for f in dataclasses.fields(self)}
    d["fixed"] = {k: _plain(v) for k, v in self.fixed}
    d["files_sha256"] = {str(p): sha256(p) for p in self.files()}
    return d

  @classmethod
  def from_dict(cls, d: dict) -> "RunSpec":
    """Inverse of :meth:`to_dict` (file hashes are checked by :func:`check_files`)."""
    parts = {"protocol": ProtocolSpec, "model": ModelSpec, "controller": ControllerSpec,
             "learning": LearningSpec, "sim": SimSpec}
    kw = {}
    for name, typ in parts.items():
      got = dict(d.get(name, {}))
      known = {f.name for f in dataclasses.fields(typ)}
      bad = sorted(set(got) - known)
      if bad:
        _fail(f"{name}.{bad[0]}", got[bad[0]], unknown("key", bad[0], known))
      kw[name] = typ(**got)
    return cls(**kw, fixed=tuple(d.get("fixed", {}).items()), seed=d.get("seed", 0),
               individual_sd=d.get("individual_sd", 0.0))

  def files(self) -> list[Path]:
    """The files this spec reads (model, controller, muscles), resolved."""
    return [Path(self.model.file or MODELS_DIR / "hindlimb.xml").resolve(),
            *(p.resolve() for p in self.controller.paths())]


def _frozen(v):
  """Lists (and arrays) as nested tuples, so that a spec stays hashable."""
  if isinstance(v, (list, tuple, np.ndarray)):
    return tuple(_frozen(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v))
  return v


def _plain(v):
  return [_plain(x) for x in v] if isinstance(v, tuple) else v


def sha256(path: str | Path) -> str:
  return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_files(d: dict) -> list[str]:
  """Files of a stored spec dict whose content changed since (empty list: all the same)."""
  return [p for p, h in d.get("files_sha256", {}).items()
          if not Path(p).is_file() or sha256(p) != h]


def seed_phase0(seed: int) -> np.ndarray:
  """(2,) rad initial CPG phases of individual ``seed``: [0, pi] plus N(0, SEED_PHASE_SD)
  jitter (seed 0: none)."""
  jitter = (np.random.default_rng(int(seed)).normal(0.0, SEED_PHASE_SD, 2) if seed
            else np.zeros(2))
  return np.array([0.0, math.pi]) + jitter


def individual_factors(seed: int, sd: float, shapes: dict[str, tuple]) -> dict[str, np.ndarray]:
  """Scale factors of individual ``seed``: for each name of :data:`INDIVIDUAL_PARAMS` (in that
  order) one N(1, sd) factor per element of its shape in ``shapes`` (the default model: omega
  (), onset (4,), f_max (8,)), drawn from ``numpy.random.default_rng([seed, INDIVIDUAL_STREAM])``,
  so a seed is the same individual in every run, batch and machine. Seed 0 or sd 0: all ones."""
  if not seed or not sd:
    return {n: np.ones(shapes[n]) for n in INDIVIDUAL_PARAMS}
  rng = np.random.default_rng([int(seed), INDIVIDUAL_STREAM])
  return {n: 1.0 + sd * rng.standard_normal(shapes[n]) for n in INDIVIDUAL_PARAMS}


def apply_individual(params, seed: int, sd: float):
  """``params`` with the parameter jitter of individual ``seed`` (:func:`individual_factors`)
  applied to their current values; unchanged for seed 0 or sd 0. The phases are not touched
  (:func:`seed_phase0`)."""
  if not seed or not sd:
    return params
  shapes = {n: np.shape(P.get(params, n)) for n in INDIVIDUAL_PARAMS}
  for name, f in individual_factors(seed, sd, shapes).items():
    params = P.replace(params, name, np.asarray(P.get(params, name), np.float64) * f)
  return params


class Resolved(NamedTuple):
  """What the core runs: ``jax.jit(partial(rollout.rollout, hindlimb, sim))(params)``. With
  ``model.backend = "warp"`` the hindlimb's contact buffer holds one world: a vmapped batch of
  N worlds runs ``core.model.with_worlds(hindlimb, N)`` (as ``bench`` and ``sweep.plan`` do)."""
  hindlimb: Any   # core.model.Hindlimb
  sim: Any        # core.rollout.SimConfig
  params: Any     # core.params.Params
  spec: RunSpec


@functools.lru_cache(maxsize=16)
def load_model(m: ModelSpec):
  """The Hindlimb of a model spec (cached: one per spec, so jitted functions are reused)."""
  return model.load(m.file, timestep=m.timestep_s, iterations=m.solver_iterations,
                    ls_iterations=m.ls_iterations, x64=m.x64, backend=m.backend)


def resolve(spec: RunSpec) -> Resolved:
  """The one resolver: RunSpec -> (Hindlimb, SimConfig, Params).

  Order: the controller and muscle files, the controller's ``[sim]`` table with the spec's
  ``sim`` overrides, the protocol, the learning rule (a named ``learning.rule``, then the explicit fields), the reset switch, the seed's initial
  phases, then ``fixed`` (dotted names), then the individual's parameter jitter
  (``individual_sd``); float64 with ``model.x64``. Raises ConfigError naming
  the field for anything the files or the overrides refuse.
  """
  hl = load_model(spec.model)
  params, table = P.default_params(muscle_file=spec.controller.muscles,
                                   controller_file=spec.controller.file)
  every = spec.sim.record_every or 0
  if spec.sim.record_every is None and spec.sim.record_every_s > 0:
    every = max(1, int(round(spec.sim.record_every_s / hl.timestep)))
  try:
    sim = R.SimConfig.from_table(table, duration=spec.protocol.duration_s, record_every=every,
                                 **spec.sim.overrides())
  except ValueError as e:
    raise ConfigError(f"sim: {e}") from None
  pr = spec.protocol
  v = pr.base_speed_m_per_min * P.M_PER_MIN
  prot = (protocol.tied(v) if pr.ratio == 1.0 and pr.t_split_s == pr.t_post_s == 0.0 else
          protocol.split_belt(v, pr.ratio, pr.t_split_s, pr.t_post_s, pr.fast_index))
  # kept in a tied trial too: a batch axis may set the ratio and the split window
  prot = prot._replace(split_speeds=jnp.int32(pr.split_index))
  if spec.learning.rule is not None:
    params = L.apply_rule(params, spec.learning.rule)
  cb = params.cerebellum
  for leaf, v in spec.learning.leaves().items():
    cb = cb._replace(**{leaf: jnp.asarray(v, jnp.asarray(getattr(cb, leaf)).dtype)})
  params = params._replace(protocol=prot, cerebellum=cb,
                           reset_enabled=jnp.asarray(spec.controller.reset_enabled))
  if spec.model.x64:  # before the values below, so that they are set in float64 (as a sweep's)
    params = P.cast(params, jnp.float64)
  params = P.replace(params, "phase0", seed_phase0(spec.seed))  # seed 0: [0, pi], as the files'
  for name, value in spec.fixed:
    if name == "cerebellum.rule":  # a named rule (config/learning.py)
      params = L.apply_rule(params, L.check_rule(value, "fixed.cerebellum.rule"))
      continue
    try:
      params = P.replace(params, name, _plain(value))
    except (KeyError, ValueError) as e:
      raise ConfigError(f"fixed.{name} = {_plain(value)!r}: {e.args[0]}") from None
  params = apply_individual(params, spec.seed, spec.individual_sd)
  return Resolved(hl, sim, params, spec)
