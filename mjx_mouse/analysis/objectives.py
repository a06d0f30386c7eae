"""Tuning objectives: pure, differentiable functions of a ``rollout.Trace`` (the rollout with
``SimConfig(events=False, ...)``; fields used: time, clearance, toe, toe_vx, cycles, belt_speed).

Contact-based quantities use a soft contact indicator of the toe clearance h (m, the signed
toe-belt distance, negative when penetrating):

    c = sigmoid((h_c - h) / T_c),   h_c = the rollout's contact threshold, T_c a temperature (m)

which becomes the hard contact ``h < h_c`` as T_c -> 0. Everything is measured over the samples
with ``time >= settle`` (s). Definitions (soft counterparts of ``gait.tied_summary``):

- stride frequency: unwrapped CPG phase advance / (2 pi x window), Hz (one stride per cycle);
- duty factor: mean of c per leg;
- relative phase (anti-phase coordination): phase of the right toe's x oscillation relative to
  the left's, from their first Fourier components on the left CPG clock, rad (pi = alternation);
  its loss is 2 (1 - cos(v - target)), ~ (v - target)^2 near the target;
- stance toe speed ratio: sum(c (-v_x)) / sum(c v_belt) per leg (1 = toe moves with its belt);
- step length: x_self - x_other weighted by the touchdown density relu(dc/dt), counted only
  while the toe is ahead of the other one (sigmoid(dx / T_x)), so scuffs at liftoff do not
  count, m;
- flickers per stride: brief contacts (or gaps) per stride and leg, counted as the contact
  changes beyond the two of a clean stride (touchdown, liftoff): relu(sum |dc/dt| dt / strides
  - 2) / 2, strides = CPG phase advance / 2 pi; the soft counterpart of ``gait.flickers`` (a
  toe that grazes the belt after liftoff adds two changes per graze), 1 per stride;
- resets per stride: hip-reflex phase resets (``Trace.n_resets``) per CPG cycle and leg over
  the window, 1 per stride (0: the CPG runs at its own omega / 2 pi; 1: every stride is ended
  by the hip reflex, the CPG entrained by the belt); a count, not differentiable (for CMA-ES);
- double support (split belt): time with both toes down minus time with both up, assigned to
  the trailing leg (toe behind the other one, soft: sigmoid(dx / T_x)), per stride, s.
  DS_f is credited to the fast leg trailing (it ends with the fast liftoff), so
  e_t = DS_s - DS_f as in ``cerebellum`` and Appendix A (signed DS).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjx_mouse.core.rollout import SimConfig

GAIT_TERMS = ("stride_frequency_hz", "duty_factor", "relative_phase_rad",
              "stance_toe_speed_ratio", "step_length_m", "flickers_per_stride",
              "resets_per_stride")
CIRCULAR = ("relative_phase_rad",)
# Error scales (units of the term): a deviation of one scale costs weight x 1.
GAIT_SCALES = {"stride_frequency_hz": 0.3, "duty_factor": 0.05, "relative_phase_rad": 0.3,
               "stance_toe_speed_ratio": 0.2, "step_length_m": 0.002,
               "flickers_per_stride": 0.1, "resets_per_stride": 0.1}
SYMMETRY_SCALE_S = 0.01  # s


class Soft(NamedTuple):
  contact_temperature: float = 2e-5  # m (stance penetration is 0-0.14 mm)
  contact_threshold: float = SimConfig.contact_threshold  # m, the hard contact's
  order_temperature: float = 1e-3    # m, toe x difference that decides the trailing leg


def _window(out, settle: float) -> jax.Array:
  """Float mask (T,) of the measured samples."""
  return (out.time >= settle).astype(out.toe.dtype)


def _start(out, settle: float) -> jax.Array:
  """Index of the first measured sample."""
  return jnp.argmax(_window(out, settle) > 0)


def soft_contact(out, soft: Soft) -> jax.Array:
  """(T, 2) in (0, 1)."""
  return jax.nn.sigmoid((soft.contact_threshold - out.clearance) / soft.contact_temperature)


def stride_frequency(out, settle: float) -> jax.Array:
  """Hz, mean over legs, from the unwrapped CPG phase over the window."""
  i0 = _start(out, settle)
  span = out.time[-1] - out.time[i0]
  return jnp.mean(out.cycles[-1] - out.cycles[i0]) / (2 * jnp.pi * span)


def _wmean(x, w, axis=0):
  return jnp.sum(w * x, axis) / (jnp.sum(w, axis) + 1e-12)


def _strides(out, settle: float) -> jax.Array:
  """(2,) CPG cycles per leg over the window (unwrapped phase advance / 2 pi)."""
  i0 = _start(out, settle)
  return (out.cycles[-1] - out.cycles[i0]) / (2 * jnp.pi)


def flickers_per_stride(out, settle: float, soft: Soft = Soft()) -> jax.Array:
  """(2,) brief contacts (or gaps) per stride: contact changes beyond 2 per stride, halved."""
  m = _window(out, settle)[1:, None]
  changes = jnp.sum(m * jnp.abs(jnp.diff(soft_contact(out, soft), axis=0)), 0)
  return 0.5 * jax.nn.relu(changes / (_strides(out, settle) + 1e-12) - 2.0)


def resets_per_stride(out, settle: float) -> jax.Array:
  """(2,) hip-reflex resets per CPG cycle over the window."""
  i0 = _start(out, settle)
  fired = (out.n_resets[-1] - out.n_resets[i0]).astype(out.cycles.dtype)
  return fired / (_strides(out, settle) + 1e-12)


def gait_terms(out, settle: float, soft: Soft = Soft()) -> dict:
  """The gait quantities (all but the stride frequency and phase per leg (2,))."""
  m = _window(out, settle)[:, None]
  c = soft_contact(out, soft)
  x = out.toe[..., 0]
  xc = x - _wmean(x, m)
  clock = out.cycles[:, :1]  # left CPG phase, (T, 1)
  re = jnp.sum(m * xc * jnp.cos(clock), 0)
  im = -jnp.sum(m * xc * jnp.sin(clock), 0)
  rel = jnp.mod(jnp.arctan2(im[1], re[1]) - jnp.arctan2(im[0], re[0]), 2 * jnp.pi)
  ratio = jnp.sum(m * c * -out.toe_vx, 0) / (jnp.sum(m * c * out.belt_speed, 0) + 1e-12)
  ahead = jax.nn.sigmoid((x - x[:, ::-1]) / soft.order_temperature)
  td = jax.nn.relu(jnp.diff(c, axis=0, prepend=c[:1])) * ahead
  step = _wmean(x - x[:, ::-1], m * td)
  return {"stride_frequency_hz": stride_frequency(out, settle), "duty_factor": _wmean(c, m),
          "relative_phase_rad": rel, "stance_toe_speed_ratio": ratio, "step_length_m": step,
          "flickers_per_stride": flickers_per_stride(out, settle, soft),
          "resets_per_stride": resets_per_stride(out, settle)}


def gait_loss(out, settle: float, targets: dict, weights: dict, scales: dict | None = None,
              soft: Soft = Soft()) -> tuple[jax.Array, dict]:
  """sum_k w_k mean_legs((v_k - target_k) / scale_k)^2; returns (loss, terms)."""
  scales = {**GAIT_SCALES, **(scales or {})}
  terms = gait_terms(out, settle, soft)
  loss = 0.0
  for k in GAIT_TERMS:
    w = weights.get(k, 0.0)
    if w:
      err = terms[k] - targets[k]
      if k in CIRCULAR:
        err = 2.0 * jnp.sin(0.5 * err)  # (2 sin(e/2))^2 = 2 (1 - cos e)
      loss = loss + w * jnp.mean((err / scales[k]) ** 2)
  return loss, terms


def double_support(out, settle: float, fast: int, soft: Soft = Soft()) -> dict:
  """Soft DS_s, DS_f (s per stride), e_t = DS_s - DS_f (s) and strides over the window."""
  m = _window(out, settle)
  c = soft_contact(out, soft)
  slow = 1 - fast
  dt = out.time[1] - out.time[0]
  signed = c[:, 0] * c[:, 1] - (1 - c[:, 0]) * (1 - c[:, 1])  # both down +, both up -
  fast_behind = jax.nn.sigmoid((out.toe[:, slow, 0] - out.toe[:, fast, 0]) / soft.order_temperature)
  i0 = jnp.argmax(m > 0)
  strides = jnp.mean(out.cycles[-1] - out.cycles[i0]) / (2 * jnp.pi)
  ds_f = jnp.sum(m * signed * fast_behind) * dt / strides
  ds_s = jnp.sum(m * signed * (1 - fast_behind)) * dt / strides
  return {"ds_slow_s": ds_s, "ds_fast_s": ds_f, "e_t_s": ds_s - ds_f, "strides": strides}


def symmetry_loss(out, settle: float, fast: int, weight: float = 1.0,
                  soft: Soft = Soft()) -> tuple[jax.Array, dict]:
  """weight (e_t / 10 ms)^2 with the soft double-support asymmetry; returns (loss, terms)."""
  terms = double_support(out, settle, fast, soft)
  return weight * (terms["e_t_s"] / SYMMETRY_SCALE_S) ** 2, terms
