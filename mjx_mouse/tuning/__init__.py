"""Tuning of controller parameters towards gait targets (``mjx-mouse tune CONFIG``).

A tune TOML becomes a validated :class:`TuneSpec` (:mod:`.spec`); its free parameters are
optimised in an unbounded space z through x = lo + (hi - lo) sigmoid(z) (:mod:`.transforms`),
from several starts at once (vmap), on the differentiable loss of the spec (:mod:`.loss`).

``tune.method`` (:data:`METHODS`; default ``cma_es``, the winner of the benchmark in
``docs/tuning.md``), each an ``(init, step)`` pair (:mod:`.methods`) run by the one driver loop
(:mod:`.driver`):
- ``gradient``: optax (Adam or clipped SGD) on ``jax.grad`` (reverse, solver iterations 1) or
  ``jax.jacfwd`` (forward) of the loss, in float64 or float32;
- ``smoothed``: the same optimiser on the gradient of the Gaussian-smoothed loss
  (:mod:`.gradients`: ``smooth_samples`` perturbed gradients per step);
- ``cma_es``: CMA-ES (evosax), ``population`` rollouts per generation and start, no gradient;
- ``hybrid``: ``es_generations`` of CMA-ES, then ``steps`` gradient steps from each start's best.
A start whose loss or gradient turns non-finite keeps its previous point and is frozen after
:data:`MAX_NONFINITE` in a row (at once without backtracking), and is reported with the step;
the best parameters so far are rewritten atomically after every improvement (``tuned.toml``,
``best.json``; :mod:`.output`). An optional ``[success]`` table states when the targets count as
reached; the tuned values are then judged in the ordinary rollout (:mod:`.checks`;
``summary.json`` ``success``), with ``tune.check_candidates`` K > 1 each start's K lowest-loss
points, of which the lowest-loss one that reaches ``[success]`` is kept.

Example::

  from mjx_mouse import tuning
  spec = tuning.TuneSpec.from_toml("configs/tune_gait.toml")
  summary = tuning.tune(spec, out_dir="runs/tune_gait")
"""

from mjx_mouse.config.errors import ConfigError
from mjx_mouse.tuning.checks import GAIT_CHECK_KEYS, hard_check, hard_checks, success
from mjx_mouse.tuning.loss import Problem, build, precision
from mjx_mouse.tuning.methods import MAX_NONFINITE
from mjx_mouse.tuning.run import tune
from mjx_mouse.tuning.spec import (DEFAULTS, GRADIENT_METHODS, KNOBS, METHODS, OBJECTIVES,
                                   OPTIMIZERS, FreeParam, MethodSpec, Objective, TuneSim,
                                   TuneSpec)
from mjx_mouse.tuning.transforms import to_bounded, to_unbounded

__all__ = ["ConfigError", "DEFAULTS", "FreeParam", "GAIT_CHECK_KEYS", "GRADIENT_METHODS",
           "KNOBS", "MAX_NONFINITE", "METHODS", "MethodSpec", "OBJECTIVES", "OPTIMIZERS",
           "Objective", "Problem", "TuneSim", "TuneSpec", "build", "hard_check", "hard_checks",
           "precision", "success", "to_bounded", "to_unbounded", "tune"]
