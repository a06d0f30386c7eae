"""Measurements behind the choices of the differentiable rollout (``rollout.DIFFERENTIABLE``) (mode, precision, solver iterations).

  python -m studies.tuning.measure fidelity   # soft terms vs gait.tied_summary; iterations 1 vs 4
  python -m studies.tuning.measure gradients  # reverse/forward, float32/float64: time, finiteness
  python -m studies.tuning.measure descent configs/tune_gait.toml 0.5  # is -gradient a descent direction
Prints one JSON line per measurement (CPU, single world).
"""

import dataclasses
import functools
import json
import resource
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from mjx_mouse import tuning
from mjx_mouse.analysis import gait, objectives as O
from mjx_mouse.jaxsetup import enable_compilation_cache
from mjx_mouse.core import model, params as P, rollout as R

TARGETS = {"stride_frequency_hz": 3.0, "duty_factor": 0.54, "relative_phase_rad": 3.14159,
           "stance_toe_speed_ratio": 1.0, "step_length_m": 0.0}
WEIGHTS = {"stride_frequency_hz": 1.0, "duty_factor": 1.0, "relative_phase_rad": 1.0,
           "stance_toe_speed_ratio": 1.0}


def emit(**kw):
  print(json.dumps(kw, default=float), flush=True)


def fidelity():
  params, sim = P.default_params()
  for it in (4, 1):
    hl = model.load(iterations=it)
    cfg = R.SimConfig.from_table(sim, duration=4.0, record_every=4, smooth_pulses=True)
    st, tr = jax.jit(functools.partial(R.rollout, hl, cfg))(params)
    hard = gait.summary_from_trace(tr, bool(st.finite), t_start=1.0)
    _, out = jax.jit(functools.partial(R.rollout, hl, R.SimConfig(duration=4.0).differentiable()))(params)
    terms = {k: np.asarray(v).tolist() for k, v in O.gait_terms(out, 1.0).items()}
    emit(what="fidelity", iterations=it, hard={k: hard[k] for k in (
        "stride_frequency_hz", "duty_factor_left", "duty_factor_right", "relative_phase_rad",
        "stance_toe_speed_ratio_left", "stance_toe_speed_ratio_right", "step_length_m",
        "resets_per_stride")}, soft=terms)


def gradients(horizon=1.0, settle=0.25):
  names = ["cpg.onset", "cpg.duration", "cpg.weights", "cpg.hip_threshold"]
  for mode, it, x64 in (("reverse", 1, False), ("reverse", 1, True), ("forward", 4, True),
                        ("forward", 4, False)):
    with jax.enable_x64(x64):
      dtype = jnp.float64 if x64 else jnp.float32
      params = P.cast(P.default_params()[0], dtype)
      hl = model.load(iterations=it, x64=x64)
      sim = R.SimConfig(duration=horizon).differentiable()

      def loss(free):
        p = params
        for n in names:
          p = P.replace(p, n, free[n])
        _, out = R.rollout(hl, sim, p)
        return O.gait_loss(out, settle, TARGETS, WEIGHTS)[0]

      free = {n: P.get(params, n) for n in names}
      if mode == "reverse":
        f = jax.jit(jax.value_and_grad(loss))
      else:  # one directional derivative (a single tangent) through jvp
        tan = jax.tree.map(jnp.ones_like, free)
        f = jax.jit(lambda fr: jax.jvp(loss, (fr,), (tan,)))
      t0 = time.time(); r = jax.block_until_ready(f(free)); t1 = time.time()
      r = jax.block_until_ready(f(free)); t2 = time.time()
      fin = bool(all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(r)))
      emit(what="gradient", mode=mode, iterations=it, dtype=str(np.dtype(dtype)), horizon_s=horizon,
           compile_s=t1 - t0 - (t2 - t1), run_s=t2 - t1, finite=fin,
           max_rss_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)


def descent(config="configs/tune_gait.toml", *truncs):
  """Loss along the normalised negative gradient (unbounded space) from the config's start,
  for the full-horizon gradient and truncated-window gradients: is -g a descent direction?"""
  base = tuning.TuneSpec.from_toml(config)
  for tr in (0.0,) + tuple(float(t) for t in truncs):
    spec = base.replace(sim=dataclasses.replace(base.sim, truncate_s=tr))
    with jax.enable_x64(True):
      problem = tuning.build(spec)
      z0 = problem.z0
      t0 = time.time()
      (v, _), g = jax.jit(jax.value_and_grad(problem.loss, has_aux=True))(z0)
      gt = time.time() - t0
      flat, unravel = ravel_pytree(z0)
      gf = ravel_pytree(g)[0]
      d = -gf / jnp.linalg.norm(gf)
      alphas = jnp.array([0.01, 0.03, 0.1, 0.3, 1.0])
      vals = jax.jit(jax.vmap(lambda a: problem.loss(unravel(flat + a * d))[0]))(alphas)
      emit(what="descent", truncate_s=tr, loss0=v, grad_norm=jnp.linalg.norm(gf),
           grad_s=gt, alphas=np.asarray(alphas).tolist(), losses=np.asarray(vals).tolist())


def main(argv=None) -> None:
  """``fidelity | gradients [NUMBERS...]`` or ``descent [CONFIG [TRUNCATE_S...]]``."""
  what, *rest = sys.argv[1:] if argv is None else argv
  enable_compilation_cache()
  if what == "descent":
    descent(*rest)
  else:
    {"fidelity": fidelity, "gradients": gradients}[what](*map(float, rest))


if __name__ == "__main__":
  main()
