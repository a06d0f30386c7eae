"""``mjx-mouse tune CONFIG``: gradient-based tuning of controller parameters with optax.

A config (``sweeps/tune_gait.toml``, ``sweeps/tune_symmetry.toml``) names the free parameters by
dotted name (``params.leaf_names``; the per-leg knobs ``knob.y``, ``knob.flexion_duration``,
``knob.e1_onset`` are names of ``cerebellum.y0``, ``knobs.flexion_duration``, ``knobs.e1_onset``)
with bounds; each is optimised in an unbounded space z
through x = lo + (hi - lo) sigmoid(z). Adam with global-norm gradient clipping runs from several
starts at once (vmap); the gradient is reverse mode (``jax.grad``, solver iterations 1) or forward
mode (``jax.jacfwd``) in float64 or float32, as configured. A start whose loss or gradient turns
non-finite is frozen and reported with the step; the best parameters so far are rewritten
atomically after every improvement (``tuned.toml``, ``best.json``).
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
# "sgd" after global-norm clipping is normalised gradient descent whenever the raw gradient
# norm exceeds clip_norm (through the full gait rollout it is 1e5-1e6: docs/tuning.md).
OPTIMIZERS = ("adam", "sgd")

_SCHEMA = {
    "tune": {"objective": str, "output": str, "steps": int, "learning_rate": float,
             "clip_norm": float, "starts": int, "start_spread": float, "seed": int,
             "mode": str, "precision": str, "optimizer": str, "backtrack": bool},
    "sim": {"duration_s": float, "settle_s": float, "belt_speed_m_per_min": float,
            "speed_ratio": float, "fast_side": str, "truncate_s": float, "checkpoint": bool,
            "solver_iterations": int, "contact_temperature_m": float,
            "order_temperature_m": float, "backend": str},
    "free": None, "perturb": None, "targets": None, "weights": None, "scales": None,
}
_OPTIONAL = {"tune.start_spread", "tune.seed", "tune.mode", "tune.precision", "tune.optimizer",
             "tune.backtrack",
             "sim.fast_side",
             "sim.speed_ratio", "sim.truncate_s", "sim.checkpoint", "sim.solver_iterations",
             "sim.contact_temperature_m", "sim.order_temperature_m", "sim.backend"}
DEFAULTS = {"tune": {"start_spread": 0.0, "seed": 0, "mode": "reverse", "precision": "float64",
                     "optimizer": "adam", "backtrack": False},
            "sim": {"fast_side": "right", "speed_ratio": 1.0, "truncate_s": 0.0,
                    "checkpoint": True, "contact_temperature_m": 2e-5,
                    "order_temperature_m": 1e-3, "backend": "jax"}}
SYMMETRY_TERMS = ("e_t_s",)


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


def param_shapes() -> dict:
  """Dotted name -> (shape, default value) of every tunable (floating) leaf and knob."""
  import jax.numpy as jnp
  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import params as P
  base = SP.resolve(SP.RunSpec()).params
  out = {}
  for n in P.leaf_names(base):
    v = jnp.asarray(P.get(base, n))
    if jnp.issubdtype(v.dtype, jnp.floating):
      out[n] = (tuple(v.shape), np.asarray(v, float))
  for n, leaf in KNOBS.items():
    out[n] = out[leaf]
  return out


def load_config(path: str | Path) -> dict:
  """Reads and validates a tune TOML before anything is compiled.

  Raises ConfigError (a cli.UsageError) naming the key, the value and what is allowed.
  Returns the raw table with defaults filled in plus ``free`` (name -> lo, hi, x0 arrays).
  """
  raw, text = read_toml(path)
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
  _check(t["precision"] in ("float64", "float32"), "tune.precision", t["precision"],
         "'float64' or 'float32'")
  for k, name in (("duration_s", "duration_s"), ("settle_s", "time_s"),
                  ("belt_speed_m_per_min", "belt_speed_m_per_min"),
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

  shapes = param_shapes()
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
        _check(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
               f"{tab}.{k}", v, "must be a finite number")
    _check(any(wt.get(k, 0) > 0 for k in GAIT_TERMS), "weights", wt,
           "at least one positive weight")
    for k, v in wt.items():
      _check(v >= 0, f"weights.{k}", v, "must be >= 0")
      _check(v == 0 or k in tg, f"targets.{k}", None, "required (the term has a weight)")
    for k, v in sc.items():
      _check(v > 0, f"scales.{k}", v, "must be > 0")
  else:
    for tab in ("targets", "scales"):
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

  t, s = cfg["raw"]["tune"], cfg["raw"]["sim"]
  dtype = jnp.float64 if t["precision"] == "float64" else jnp.float32
  iterations = s.get("solver_iterations", 1 if t["mode"] == "reverse" else None)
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

  def assemble(x: dict):
    """Params with the free values x (bounded space) applied."""
    p = base
    for n, val in x.items():
      p = P.replace(p, KNOBS.get(n, n), val)
    return p

  def bounded(z: dict) -> dict:
    return {n: to_bounded(z[n], free[n]["lo"], free[n]["hi"]) for n in z}

  def objective(out):
    if t["objective"] == "gait":
      return O.gait_loss(out, settle, raw["targets"], raw["weights"], raw.get("scales"), soft)
    w = raw.get("weights", {}).get("e_t_s", 1.0)
    return O.symmetry_loss(out, settle, fast, w, soft)

  def loss(z: dict):
    state, out = R.rollout(hl, sim, assemble(bounded(z)))
    value, terms = objective(out)
    # a world that diverged (frozen by the rollout) must not look like a good solution
    value = jnp.where(state.finite, value, jnp.nan)
    return value, terms

  z0 = {n: to_unbounded(f["x0"], f["lo"], f["hi"]) for n, f in free.items()}
  return {"hl": hl, "base": base, "sim": sim, "soft": soft, "loss": loss, "z0": z0,
          "bounded": bounded, "assemble": assemble, "dtype": dtype, "fast": fast,
          "iterations": iterations}


def run_spec(cfg: dict, duration: float | None = None):
  """The run specification of a tune config's ``[sim]``: belts at ``belt_speed_m_per_min``
  (split at ``speed_ratio`` from t = 0 to the end), learning off (y held at ``knob.y``)."""
  from mjx_mouse.config import spec as SP
  s = cfg["raw"]["sim"]
  duration = duration or s["duration_s"]
  split = s["speed_ratio"] > 1
  return SP.RunSpec(
      protocol=SP.ProtocolSpec(base_speed_m_per_min=s["belt_speed_m_per_min"],
                               duration_s=duration, ratio=s["speed_ratio"], t_split_s=0.0,
                               t_post_s=duration if split else 0.0, fast_side=s["fast_side"]),
      learning=SP.LearningSpec(enabled=False))


def value_and_grad(setup: dict, mode: str):
  """Batched (over starts) value_and_grad of the setup's loss: z -> ((loss, terms), grad)."""
  import jax
  loss = setup["loss"]
  if mode == "reverse":
    one = jax.value_and_grad(loss, has_aux=True)
  else:
    def one(z):
      def f(z):
        v, terms = loss(z)
        return v, (v, terms)
      g, (v, terms) = jax.jacfwd(f, has_aux=True)(z)
      return (v, terms), g
  return jax.jit(jax.vmap(one))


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

def hard_check(cfg: dict, x: dict, duration: float | None = None) -> dict:
  """The free values x (bounded, {name: array}) in the ordinary ``rollout`` (float32, the file's
  solver, smooth pulses, hard reset and contacts, event recorder on, cerebellum off so y stays
  at ``knob.y``).

  Returns the ``gait.tied_summary`` keys (gait) or the recorder's mean DS_s, DS_f and e_t over
  the strides after the settle time (symmetry).
  """
  import functools
  import jax
  from mjx_mouse.config import spec as SP
  from mjx_mouse.core import rollout as R
  from mjx_mouse.analysis import gait

  s = cfg["raw"]["sim"]
  fast = SP.FAST_SIDES.index(s["fast_side"])
  spec = run_spec(cfg, duration or max(4.0, s["duration_s"])).replace(
      sim=SP.SimSpec(record_every=4, smooth_pulses=True),
      fixed=tuple((KNOBS.get(n, n), np.asarray(v, np.float32).tolist()) for n, v in x.items()))
  hl, cfg_sim, params, _ = SP.resolve(spec)
  state, trace = jax.jit(functools.partial(R.rollout, hl, cfg_sim))(params)
  settle = s["settle_s"]
  if cfg["raw"]["tune"]["objective"] == "gait":
    out = gait.summary_from_trace(trace, bool(state.finite), t_start=max(1.0, settle))
    return {k: out[k] for k in ("finite", "stride_frequency_hz", "duty_factor_left",
                                "duty_factor_right", "relative_phase_rad", "phase_locking",
                                "stance_toe_speed_ratio_left", "stance_toe_speed_ratio_right",
                                "step_length_m", "n_strides", "resets_per_stride")}
  rec = jax.tree.map(np.asarray, state.recorder)
  st = gait.recorder_strides(rec, fast=fast)  # rows (slow, fast)
  keep = np.isfinite(st["t_touchdown"]) & (st["t_touchdown"] >= max(1.0, settle))
  ds = st["double_support"]
  ds_s = float(np.nanmean(np.where(keep[0], ds[0], np.nan)))
  ds_f = float(np.nanmean(np.where(keep[1], ds[1], np.nan)))
  return {"finite": bool(state.finite), "ds_slow_s": ds_s, "ds_fast_s": ds_f,
          "e_t_s": ds_s - ds_f, "n_strides": int(min(keep.sum(1)))}


def run(cfg: dict, out_dir: str | Path | None = None, steps: int | None = None,
        progress=print, validate: bool = True) -> dict:
  """Runs the tuning of a validated config; writes into ``out_dir`` (default tune.output).

  Files: ``tuned.toml`` and ``best.json`` (rewritten atomically at every improvement),
  ``fixed.toml`` (the tuned values as a sweep ``[fixed]`` table), ``history.json`` (loss and
  terms per step and start, non-finite events), ``loss.png`` / ``loss.pdf``, ``summary.json``
  (before/after: soft terms and the ordinary-rollout check).
  """
  import jax
  import jax.numpy as jnp
  import optax
  from mjx_mouse.analysis import plots
  from mjx_mouse.core import model, muscles

  t = cfg["raw"]["tune"]
  n_steps = int(steps or t["steps"])
  out = Path(out_dir or t["output"])
  out.mkdir(parents=True, exist_ok=True)
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  with jax.enable_x64(t["precision"] == "float64"):
    setup = build(cfg)
    vg = value_and_grad(setup, t["mode"])
    step_rule = optax.adam if t["optimizer"] == "adam" else optax.sgd
    opt = optax.chain(optax.clip_by_global_norm(t["clip_norm"]), step_rule(t["learning_rate"]))
    z = starts(setup["z0"], t["starts"], t["start_spread"], t["seed"])
    opt_state = jax.vmap(opt.init)(z)
    update = jax.jit(jax.vmap(opt.update))
    active = np.ones(t["starts"], bool)
    best = {"loss": math.inf, "step": -1, "start": -1}
    # per start: best loss, its point and gradient (for backtracking), step scale
    own_loss = np.full(t["starts"], np.inf)
    own_z, own_g = z, jax.tree.map(jnp.zeros_like, z)
    scale = np.ones(t["starts"])
    n_back = 0
    hist, terms_hist, events = [], [], []
    progress(f"tune {cfg['path']}: objective {t['objective']}, {len(cfg['free'])} free leaves "
             f"({sum(f['x0'].size for f in cfg['free'].values())} numbers), {t['starts']} "
             f"start(s), {n_steps} steps of {t['optimizer']}, {t['mode']} mode, {t['precision']}, solver "
             f"iterations {setup['iterations'] or 'file'}")
    t0 = time.time()
    for k in range(n_steps + 1):  # the last evaluation only scores the final update
      ts = time.time()
      (loss, terms), g = vg(z)
      loss_np = np.asarray(loss, float)
      bad = first_nonfinite(loss_np, g) & active
      for i in np.flatnonzero(bad):
        events.append({"start": int(i), "step": k, "loss": float(loss_np[i])})
        progress(f"  start {i}: non-finite {'loss' if not np.isfinite(loss_np[i]) else 'gradient'}"
                 f" at step {k}; this start is frozen at its best so far")
      active &= ~bad
      hist.append(np.where(np.isfinite(loss_np), loss_np, np.nan))
      terms_hist.append({n: np.asarray(v).tolist() for n, v in terms.items()})
      ok = np.where(np.isfinite(loss_np), loss_np, np.inf)  # a finite loss scores its params
      i = int(np.argmin(ok))
      if ok[i] < best["loss"]:
        x = {n: np.asarray(v[i], float) for n, v in setup["bounded"](z).items()}
        best = {"loss": float(ok[i]), "step": k, "start": i, "x": x,
                "terms": {n: np.asarray(v[i]).tolist() for n, v in terms.items()}}
        _write_best(cfg, setup, best, names, out)
      progress(f"  step {k:3d}/{n_steps}  loss " + " ".join(
          f"{v:.4g}" if a else "frozen" for v, a in zip(loss_np, active)) +
          f"  best {best['loss']:.4g}  ({time.time() - ts:.1f} s)")
      if k == n_steps or not active.any():
        break
      better = np.isfinite(loss_np) & (loss_np < own_loss)
      if t["backtrack"]:
        # a step that raised a start's loss is undone: back to its best point and gradient,
        # with half the step length; a step that lowered it lets the length grow back (x 1.5,
        # at most the learning rate)
        worse = active & ~better
        scale = np.where(worse, 0.5 * scale, np.minimum(1.0, 1.5 * scale))  # grow on success
        n_back += int(worse.sum())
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
    wall = time.time() - t0
    start_x = {n: np.asarray(f["x0"], float) for n, f in cfg["free"].items()}
  history = np.array(hist)
  loss0 = float(history[0, 0])
  summary = {"config": cfg["path"], "objective": t["objective"], "steps_run": len(hist) - 1,
             "wall_s": wall, "loss_start0_initial": loss0, "best": {
                 "loss": best["loss"], "step": best["step"], "start": best["start"],
                 "x": {n: v.tolist() for n, v in best.get("x", {}).items()},
                 "terms": best.get("terms")},
             "initial_terms_start0": {n: v[0] for n, v in terms_hist[0].items()},
             "reduction": 1.0 - best["loss"] / loss0 if loss0 > 0 else float("nan"),
             "nonfinite_events": events, "backtracks": n_back,
             "mode": t["mode"], "precision": t["precision"],
             "solver_iterations": setup["iterations"], "device": str(jax.devices()[0]),
             # the ordinary-rollout spec of the tuned values (hard_check), to re-simulate them
             "run_spec": run_spec(cfg).to_dict()}
  (out / "history.json").write_text(json.dumps(
      {"loss": [[None if not np.isfinite(v) else float(v) for v in row] for row in history],
       "terms": terms_hist, "nonfinite_events": events}))
  figs = plots.plot_losses(history, out / "loss", f"{t['objective']}: {Path(cfg['path']).name}")
  if validate and "x" in best:
    progress("checking start and best in the ordinary rollout (hard contacts, file's solver)")
    summary["check_start"] = hard_check(cfg, start_x)
    summary["check_best"] = hard_check(cfg, best["x"])
  (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
  progress(f"best loss {best['loss']:.4g} (start {best['start']}, step {best['step']}); initial "
           f"{loss0:.4g}; {len(hist) - 1} steps in {wall:.0f} s")
  progress(f"wrote {out / 'tuned.toml'}, {out / 'fixed.toml'}, {out / 'summary.json'}, "
           + ", ".join(str(f) for f in figs))
  summary["history"] = history
  return summary


def _write_best(cfg: dict, setup: dict, best: dict, names, out: Path) -> None:
  import jax.numpy as jnp
  from mjx_mouse.core import params as P
  params = setup["assemble"]({n: jnp.asarray(v, setup["dtype"]) for n, v in best["x"].items()})
  params = params._replace(cerebellum=params.cerebellum._replace(enabled=jnp.asarray(False)))
  header = [f"tuned by `mjx-mouse tune {cfg['path']}`: objective {cfg['raw']['tune']['objective']},"
            f" loss {best['loss']:.6g} (start {best['start']}, step {best['step']})",
            "free: " + ", ".join(cfg["free"]), "the cerebellum is off here as during tuning; "
            "the experiment switches it per run"]
  tuned = {"objective": cfg["raw"]["tune"]["objective"], "loss": best["loss"],
           "step": float(best["step"]), "start": float(best["start"])}
  atomic_write(out / "tuned.toml", P.controller_text(params, names, header, tuned, setup["sim"]))
  fixed = ["# tuned values as a sweep [fixed] table (paste into a sweep config)", "[fixed]"]
  fixed += [f'"{KNOBS.get(n, n)}" = {P._fmt(v) if np.asarray(v).ndim < 2 else json.dumps(np.round(np.asarray(v), 6).tolist())}'
            for n, v in best["x"].items()]
  atomic_write(out / "fixed.toml", "\n".join(fixed) + "\n")
  atomic_write(out / "best.json", json.dumps(
      {k: v for k, v in best.items() if k != "x"} | {"x": {n: np.asarray(v).tolist()
                                                       for n, v in best["x"].items()}},
      indent=1, default=float))
