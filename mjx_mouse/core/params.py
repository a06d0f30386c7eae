"""The full parameter pytree and its loading from ``models/*.toml``.

``Params`` holds every number a sweep may vary (all ``jax.Array`` leaves); static structure
(muscle count, step counts, sub-steps, buffer sizes) lives in :class:`rollout.SimConfig`.
Leaves are addressed by dotted names such as ``cpg.omega`` or ``muscle.f_max``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.core import cerebellum, cpg, muscles, protocol
from mjx_mouse.core.model import MODELS_DIR

M_PER_MIN = 1.0 / 60.0  # m/s per m/min


class Params(NamedTuple):
  muscle: muscles.MuscleParams
  cpg: cpg.CpgParams
  cerebellum: cerebellum.CerebellumParams
  protocol: protocol.ProtocolParams
  phase0: jax.Array         # (2,) rad, initial oscillator phases
  reset_enabled: jax.Array  # () bool, hip-reflex phase reset on/off


def _f32(x) -> jax.Array:
  return jnp.asarray(x, jnp.float32)


def load_controller(path: str | Path, muscle_names: tuple[str, ...]
                    ) -> tuple[cpg.CpgParams, cerebellum.CerebellumParams, dict]:
  """Reads ``controller.toml``; returns CPG and cerebellum params and the ``[sim]`` table."""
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
  cb = raw.get("cerebellum", {})
  cparams = cerebellum.CerebellumParams(alpha=_f32(cb.get("alpha", 0.0)),
                                        enabled=jnp.asarray(bool(cb.get("enabled", False))),
                                        y_max=_f32(cb.get("y_max", 1.0)),
                                        signed=jnp.asarray(bool(cb.get("signed_ds", True))),
                                        e_max=_f32(cb.get("e_max", float("inf"))),
                                        y0=_f32(np.broadcast_to(cb.get("y0", 0.0), (2,))))
  return params, cparams, raw.get("sim", {})


def default_params(muscle_file: str | Path | None = None,
                   controller_file: str | Path | None = None,
                   belt_speed_m_per_min: float = 6.0) -> tuple[Params, dict]:
  """Params from the files under ``models/`` for a tied trial; returns (params, sim table)."""
  mp, names = muscles.load_params(muscle_file or MODELS_DIR / "muscles.toml")
  cp, cb, sim = load_controller(controller_file or MODELS_DIR / "controller.toml", names)
  params = Params(muscle=mp, cpg=cp, cerebellum=cb,
                  protocol=protocol.tied(belt_speed_m_per_min * M_PER_MIN),
                  phase0=_f32([0.0, math.pi]), reset_enabled=jnp.asarray(True))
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

  def rec(node, parts):
    if not parts:
      return new
    return node._replace(**{parts[0]: rec(getattr(node, parts[0]), parts[1:])})

  return rec(params, name.split("."))


def with_tied_speed(params: Params, speed_m_per_min: float) -> Params:
  """A tied trial at ``speed_m_per_min``."""
  return params._replace(protocol=protocol.tied(speed_m_per_min * M_PER_MIN))


def stack(params_list: list[Params]) -> Params:
  """Stacks parameter sets along a new leading batch axis (on the host, then one transfer per
  leaf: a per-cell device op per leaf made large chunks slow to assemble)."""
  return jax.tree.map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])),
                      *params_list)
