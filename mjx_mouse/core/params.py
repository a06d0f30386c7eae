"""The full parameter pytree and its loading from ``models/*.toml``.

``Params`` holds every number a sweep may vary (all ``jax.Array`` leaves); static structure
(muscle count, step counts, sub-steps, buffer sizes) lives in :class:`rollout.SimConfig`.
Leaves are addressed by dotted names such as ``cpg.omega`` or ``muscle.f_max``.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.core import cerebellum, cpg, muscles, protocol
from mjx_mouse.core.model import cast  # noqa: F401 (re-exported: P.cast)
from mjx_mouse.paths import MODELS_DIR

M_PER_MIN = 1.0 / 60.0  # m/s per m/min


class Params(NamedTuple):
  muscle: muscles.MuscleParams
  cpg: cpg.CpgParams
  cerebellum: cerebellum.CerebellumParams
  protocol: protocol.ProtocolParams
  phase0: jax.Array         # (2,) rad, initial oscillator phases
  reset_enabled: jax.Array  # () bool, hip-reflex phase reset on/off
  knobs: cpg.LegOffsets     # (2,) rad per-leg pattern offsets (F duration, E1 onset), tunable


def _f32(x) -> jax.Array:
  return jnp.asarray(x, jnp.float32)


# Keys of a ``[sim]`` table (SI suffixes, as in the config files) -> the SimConfig field, where
# they differ.
SIM_KEYS = {"contact_threshold_m": "contact_threshold"}


def load_controller(path: str | Path, muscle_names: tuple[str, ...]
                    ) -> tuple[cpg.CpgParams, cerebellum.CerebellumParams, dict]:
  """Reads ``controller.toml``; returns CPG and cerebellum params (``[learning]``) and the
  ``[sim]`` table by ``SimConfig`` field names (:data:`SIM_KEYS`).

  The optional ``[knobs]`` table (per-leg ``flexion_duration`` / ``e1_onset`` offsets, rad,
  written by ``mjx-mouse tune``) is read by :func:`load_knobs`."""
  with open(path, "rb") as f:
    raw = tomllib.load(f)
  c = raw["cpg"]
  w = raw["weights"]
  missing = [n for n in muscle_names if n not in w]
  if missing:
    raise ValueError(f"{path}: [weights] lacks muscles {missing}; expected one row per muscle "
                     f"{list(muscle_names)}")
  weights = np.array([w[n] for n in muscle_names], float)
  if weights.shape != (len(muscle_names), 4):
    raise ValueError(f"{path}: [weights] rows must have 4 entries (F, E1, E2, E3)")
  params = cpg.CpgParams(
      omega=_f32(c["omega"]), k_phi=_f32(c["k_phi"]), onset=_f32(c["onset"]),
      duration=_f32(c["duration"]), weights=_f32(weights), hip_threshold=_f32(c["hip_threshold"]),
      reset_phase=_f32(c["reset_phase"]), reset_window=_f32(c["reset_window"]),
      edge_width=_f32(c["edge_width"]),
      stance_hold=jnp.asarray(bool(c.get("stance_hold", False))))
  lo, hi = (float(v) for v in c["reset_window"])
  if params.stance_hold and not (0.0 <= lo < hi < 2 * math.pi
                                 and not lo <= float(c["reset_phase"]) <= hi):
    raise ValueError(f"{path}: stance_hold needs 0 <= reset_window[0] < reset_window[1] < 2 pi "
                     f"and reset_phase outside the window; got reset_window = [{lo}, {hi}], "
                     f"reset_phase = {c['reset_phase']}")
  cb = raw.get("learning", {})
  cparams = cerebellum.CerebellumParams(alpha=_f32(cb.get("alpha", 0.0)),
                                        enabled=jnp.asarray(bool(cb.get("enabled", False))),
                                        y_max=_f32(cb.get("y_max", 1.0)),
                                        signed=jnp.asarray(bool(cb.get("signed_ds", True))),
                                        e_max=_f32(cb.get("e_max", float("inf"))),
                                        y0=_f32(np.broadcast_to(cb.get("y0", 0.0), (2,))),
                                        **rule_leaves(cb))
  return params, cparams, {SIM_KEYS.get(k, k): v for k, v in raw.get("sim", {}).items()}


# The learning-rule leaves of ``[learning]`` beyond the paper's (cerebellum.py, docs/learning.md),
# the spatial channel's included, and their neutral values: absent keys give the paper's rule
# back exactly (spatial_alpha 0: the spatial channel off).
RULE_NEUTRAL = {"retention": 1.0, "alpha_slow": 0.0, "retention_slow": 1.0, "normalise": False,
                "t_ref": 1.0, "split_flexion": 1.0, "split_e1": 1.0, "once_per_stride": False,
                "spatial_alpha": 0.0, "spatial_retention": 1.0}


def rule_leaves(table: dict) -> dict:
  """CerebellumParams leaves of the rule keys of a ``[learning]`` table (neutral if absent)."""
  return {k: (jnp.asarray(bool(table.get(k, v))) if isinstance(v, bool) else
              _f32(table.get(k, v))) for k, v in RULE_NEUTRAL.items()}


def load_knobs(path: str | Path) -> cpg.LegOffsets:
  """The controller file's optional ``[knobs]`` table: per-leg offsets (2,) rad, default 0."""
  with open(path, "rb") as f:
    k = tomllib.load(f).get("knobs", {})
  bad = sorted(set(k) - set(cpg.LegOffsets._fields))
  if bad:
    raise ValueError(f"{path}: [knobs] has unknown keys {bad}; allowed: {list(cpg.LegOffsets._fields)}")
  return cpg.LegOffsets(**{n: _f32(np.broadcast_to(k.get(n, 0.0), (2,)))
                           for n in cpg.LegOffsets._fields})


def default_params(muscle_file: str | Path | None = None,
                   controller_file: str | Path | None = None,
                   belt_speed_m_per_min: float = 6.0) -> tuple[Params, dict]:
  """Params from the files under ``models/`` for a tied trial; returns (params, sim table)."""
  mp, names = muscles.load_params(muscle_file or MODELS_DIR / "muscles.toml")
  controller_file = controller_file or MODELS_DIR / "controller.toml"
  cp, cb, sim = load_controller(controller_file, names)
  params = Params(muscle=mp, cpg=cp, cerebellum=cb,
                  protocol=protocol.tied(belt_speed_m_per_min * M_PER_MIN),
                  phase0=_f32([0.0, math.pi]), reset_enabled=jnp.asarray(True),
                  knobs=load_knobs(controller_file))
  return params, sim


def leaf_names(params: Params) -> list[str]:
  """All dotted leaf names, e.g. ``cpg.omega``."""
  out = []

  def walk(prefix, node):
    if hasattr(node, "_fields"):
      for f in node._fields:
        walk(f"{prefix}.{f}" if prefix else f, getattr(node, f))
    else:
      out.append(prefix)

  walk("", params)
  return out


def get(params: Params, name: str) -> Any:
  node = params
  for part in name.split("."):
    if not hasattr(node, "_fields") or part not in node._fields:
      raise KeyError(f"unknown parameter {name!r}; known: {', '.join(leaf_names(params))}")
    node = getattr(node, part)
  return node


def replace(params: Params, name: str, value) -> Params:
  """A copy with the leaf ``name`` replaced; the new value must broadcast to the old shape."""
  old = get(params, name)
  new = jnp.asarray(value, old.dtype)
  if new.shape != old.shape:
    try:
      new = jnp.broadcast_to(new, old.shape)
    except ValueError:
      raise ValueError(f"parameter {name!r}: value of shape {new.shape} does not fit shape "
                       f"{old.shape}") from None

  return set_leaf(params, name, new)


def set_leaf(tree, name: str, value):
  """A copy of ``tree`` with the leaf ``name`` set to ``value`` as it is (no cast, no shape
  check: e.g. a batch of values with a leading axis)."""
  def rec(node, parts):
    if not parts:
      return value
    return node._replace(**{parts[0]: rec(getattr(node, parts[0]), parts[1:])})

  return rec(tree, name.split("."))


def replace_many(params: Params, values: dict) -> Params:
  """A copy with each leaf ``name`` of ``values`` ({dotted name: value}) replaced, in order
  (:func:`replace` of each)."""
  for name, value in values.items():
    params = replace(params, name, value)
  return params


def with_tied_speed(params: Params, speed_m_per_min: float) -> Params:
  """A tied trial at ``speed_m_per_min``."""
  return params._replace(protocol=protocol.tied(speed_m_per_min * M_PER_MIN))


def stack(params_list: list[Params]) -> Params:
  """Stacks parameter sets along a new leading batch axis (on the host, then one transfer per
  leaf: a per-cell device op per leaf made large chunks slow to assemble)."""
  return jax.tree.map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])),
                      *params_list)


def format_numbers(x) -> str:
  """A number or an array as TOML text (6 significant digits; arrays flattened to a list)."""
  a = np.asarray(x, float)
  if a.ndim == 0:
    return f"{float(a):.6g}"
  return "[" + ", ".join(f"{float(v):.6g}" for v in a.ravel()) + "]"


def controller_text(params, muscle_names, header: list[str], tuned: dict, sim) -> str:
  """A complete controller TOML (the :func:`load_controller` layout) for ``params``.

  ``[sim]`` keeps the tuning's sub-steps and contact threshold (``sim``, a SimConfig) and sets
  ``smooth_pulses = true`` (the pulses the parameters were tuned with); the
  tuned ``knob.y`` is the cerebellum's initial output ``y0`` (held when learning is off) and
  the per-leg offsets are the ``[knobs]`` table; ``[tuned]`` records the tuning.
  """
  c, cb = params.cpg, params.cerebellum
  lines = [f"# {h}" for h in header] + ["", "[cpg]"]
  for k in ("omega", "k_phi", "onset", "duration", "hip_threshold", "reset_phase",
            "reset_window", "edge_width"):
    lines.append(f"{k} = {format_numbers(getattr(c, k))}")
  lines.append(f"stance_hold = {str(bool(c.stance_hold)).lower()}")
  lines += ["", "[weights]", "# muscle = [F, E1, E2, E3]"]
  for n, row in zip(muscle_names, np.asarray(c.weights)):
    lines.append(f"{n} = {format_numbers(row)}")
  lines += ["", "[learning]", f"enabled = {str(bool(cb.enabled)).lower()}",
            f"alpha = {format_numbers(cb.alpha)}", f"y_max = {format_numbers(cb.y_max)}",
            f"signed_ds = {str(bool(cb.signed)).lower()}"]
  if math.isfinite(float(getattr(cb, "e_max", math.inf))):
    lines.append(f"e_max = {format_numbers(cb.e_max)}")
  for k, neutral in RULE_NEUTRAL.items():  # the rule keys that differ from the paper's rule
    v = getattr(cb, k, neutral)
    if isinstance(neutral, bool) and bool(v) != neutral:
      lines.append(f"{k} = {str(bool(v)).lower()}")
    elif not isinstance(neutral, bool) and float(v) != neutral:
      lines.append(f"{k} = {format_numbers(v)}")
  lines.append(f"y0 = {format_numbers(cb.y0)}  # rad (left, right): the tuned knob.y as initial output")
  lines += ["", "[knobs]", "# per-leg pattern offsets, rad (left, right)"]
  lines += [f"{k} = {format_numbers(getattr(params.knobs, k))}" for k in params.knobs._fields]
  lines += ["", "[sim]", f"muscle_substeps = {sim.muscle_substeps}",
            f"contact_threshold_m = {sim.contact_threshold!r}",
            "smooth_pulses = true  # tuned with smooth pulses", "", "[tuned]"]
  for k, v in tuned.items():
    lines.append(f"{k} = {json.dumps(v) if isinstance(v, str) else format_numbers(v)}")
  return "\n".join(lines) + "\n"
