"""The one driver loop of every method: iterate a method's ``step`` (phase after phase), count
the rollouts spent, keep every start's best points so far (its ``keep`` lowest-loss distinct
points, the candidates the ordinary rollout may judge) and the overall best (a callback writes it
at each improvement), report non-finite evaluations and progress."""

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
  start's candidates (its ``keep`` lowest-loss distinct points so far) and the overall best.

  Args:
    n: starts.
    bounded: z -> x (the free values in the bounded space), of the points recorded.
    on_best: called with the new overall best ({loss, step, start, x, terms}) at every
      improvement (the output files).
    progress: a line printer.
    keep: candidates kept per start (``tune.check_candidates``).
  """

  def __init__(self, n: int, bounded: Callable, on_best: Callable, progress: Callable,
               keep: int = 1):
    self.bounded, self.on_best, self.progress, self.keep = bounded, on_best, progress, keep
    self.best = {"loss": math.inf, "step": -1, "start": -1}
    # per start: up to ``keep`` distinct points, lowest loss first (ties: the earlier first),
    # each {loss, step (the iteration that evaluated it), x (bounded values), terms}
    self.candidates: list[list[dict]] = [[] for _ in range(n)]
    self.hist, self.terms, self.rollouts, self.phase, self.events = [], [], [], [], []
    self.t0 = time.time()
    self.wall = []                              # s since this record was made, per iteration
    self.spent = 0                              # rollouts per start so far
    self.backtracks = 0                         # steps undone (tune.backtrack)

  @property
  def own_best(self) -> np.ndarray:
    """(n,) per start: its best loss so far (inf before the first)."""
    return np.array([c[0]["loss"] if c else np.inf for c in self.candidates])

  @property
  def own_x(self) -> list:
    """Per start: its best point so far (bounded values; None before the first)."""
    return [c[0]["x"] if c else None for c in self.candidates]

  @property
  def own_step(self) -> list:
    """Per start: the iteration of its best point (-1 before the first)."""
    return [c[0]["step"] if c else -1 for c in self.candidates]

  def _offer(self, i: int, entry: dict) -> None:
    """Start ``i``'s point ``entry`` becomes a candidate if it is among the ``keep`` lowest
    losses; the same point evaluated again replaces its entry only with a lower loss."""
    kept = self.candidates[i]
    same = [j for j, c in enumerate(kept) if all(np.array_equal(c["x"][n], v)
                                                  for n, v in entry["x"].items())]
    if same:
      if entry["loss"] >= kept[same[0]]["loss"]:
        return
      del kept[same[0]]
    pos = sum(c["loss"] <= entry["loss"] for c in kept)
    kept.insert(pos, entry)
    del kept[self.keep:]

  def _wanted(self, loss: np.ndarray) -> np.ndarray:
    """(n,) bool: losses that would enter their start's candidates."""
    worst = np.array([c[-1]["loss"] if len(c) == self.keep else np.inf
                      for c in self.candidates])
    return loss < worst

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
    wanted = self._wanted(ok)
    if wanted.any():
      x = jax.tree.map(np.asarray, self.bounded(e.point))
      terms = jax.tree.map(np.asarray, dict(e.terms))
      for i in np.flatnonzero(wanted):
        self._offer(int(i), {"loss": float(ok[i]), "step": len(self.hist) - 1,
                             "x": {n: np.asarray(v[i], float) for n, v in x.items()},
                             "terms": {n: v[i].tolist() for n, v in terms.items()}})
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
