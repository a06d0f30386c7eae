"""The one driver loop of every method: iterate a method's ``step`` (phase after phase), count
the rollouts spent, keep every start's best point so far and the overall best (a callback
writes it at each improvement), report non-finite evaluations and progress."""

from __future__ import annotations

import math
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.tuning.methods import Evaluation, Phase


def starts(z0: dict, n: int, spread: float, seed: int) -> dict:
  """n starts (leading axis) in the unbounded space: start 0 is z0, the others z0 + N(0, spread)
  (NumPy's generator of ``seed``)."""
  rng = np.random.default_rng(seed)
  out = {}
  for k, z in z0.items():
    noise = rng.normal(0.0, spread, (n,) + tuple(z.shape))
    noise[0] = 0.0
    out[k] = jnp.asarray(np.asarray(z)[None] + noise, z.dtype)
  return out


class Record:
  """Host-side bookkeeping of a tuning run: the loss and terms of every start per iteration,
  the rollouts spent and the wall time (compilation included) so far, non-finite events, every
  start's best point so far and the overall best.

  Args:
    n: starts.
    bounded: z -> x (the free values in the bounded space), of the points recorded.
    on_best: called with the new overall best ({loss, step, start, x, terms}) at every
      improvement (the output files).
    progress: a line printer.
  """

  def __init__(self, n: int, bounded: Callable, on_best: Callable, progress: Callable):
    self.bounded, self.on_best, self.progress = bounded, on_best, progress
    self.best = {"loss": math.inf, "step": -1, "start": -1}
    self.own_best = np.full(n, np.inf)          # per start: best loss so far
    self.own_x: list = [None] * n               # per start: its point (bounded values)
    self.own_step = [-1] * n                    # per start: the iteration of that point
    self.hist, self.terms, self.rollouts, self.phase, self.events = [], [], [], [], []
    self.t0 = time.time()
    self.wall = []                              # s since this record was made, per iteration
    self.spent = 0                              # rollouts per start so far
    self.backtracks = 0                         # steps undone (tune.backtrack)

  def add(self, e: Evaluation, phase: str, k: int) -> None:
    """Iteration ``k`` of ``phase``: its evaluation (loss (S,), terms, points z, masks)."""
    loss = np.asarray(e.loss, float)
    for i in np.flatnonzero(e.nonfinite):
      self.events.append({"start": int(i), "step": len(self.hist), "loss": float(loss[i]),
                          "frozen": bool(e.frozen[i])})
      what = "loss" if not np.isfinite(loss[i]) else "gradient"
      self.progress(f"  start {i}: non-finite {what} at step {k}; " + (
          "this start is frozen at its best so far" if e.frozen[i] else
          "the step is undone and its length halved"))
    self.spent += e.cost
    self.backtracks += e.backtracks
    self.hist.append(np.where(np.isfinite(loss), loss, np.nan))
    self.terms.append({n: np.asarray(v).tolist() for n, v in e.terms.items()})
    self.rollouts.append(self.spent)
    self.phase.append(phase)
    self.wall.append(time.time() - self.t0)
    ok = np.where(np.isfinite(loss), loss, np.inf)
    ok = np.where(e.counts, ok, np.inf)
    improved = ok < self.own_best
    if improved.any():
      x = jax.tree.map(np.asarray, self.bounded(e.point))
      for i in np.flatnonzero(improved):
        self.own_best[i] = ok[i]
        self.own_x[i] = {n: np.asarray(v[i], float) for n, v in x.items()}
        self.own_step[i] = len(self.hist) - 1
    i = int(np.argmin(ok))
    if ok[i] < self.best["loss"]:
      self.best = {"loss": float(ok[i]), "step": len(self.hist) - 1, "start": i,
                   "x": self.own_x[i],
                   "terms": {n: np.asarray(v[i]).tolist() for n, v in e.terms.items()}}
      self.on_best(self.best)

  def line(self, k: int, n: int, e: Evaluation, dt: float) -> None:
    self.progress(f"  {self.phase[-1]} {k:3d}/{n}  loss " + " ".join(
        f"{v:.4g}" if a else "frozen" for v, a in zip(np.asarray(e.loss, float), e.active)) +
        f"  best {self.best['loss']:.4g}  ({dt:.1f} s)")


def drive(phases: tuple[Phase, ...], z: dict, record: Record) -> dict:
  """Runs the phases one after the other, each from the previous one's result (the first from
  the starts ``z``): ``init``, then ``step`` up to the phase's iterations or until no start is
  active. Every evaluation goes to ``record``. Returns the last phase's result (z)."""
  for phase in phases:
    ts = time.time()
    state = phase.method.init(z, phase.key)
    record.add(state.evaluation, phase.name, 0)
    record.line(0, phase.iterations, state.evaluation, time.time() - ts)
    for k in range(1, phase.iterations + 1):
      if not state.evaluation.active.any():
        break
      ts = time.time()
      state = phase.method.step(state)
      record.add(state.evaluation, phase.name, k)
      record.line(k, phase.iterations, state.evaluation, time.time() - ts)
    z = phase.method.result(state)
  return z
