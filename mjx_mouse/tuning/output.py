"""The files of a tuning run: ``tuned.toml`` / ``fixed.toml`` / ``best.json`` (the best point so
far, rewritten atomically at every improvement), ``history.json`` (loss and terms per iteration
and start, rollouts spent, non-finite events), ``starts/start_I.toml`` (every start's chosen
point as a controller file) and ``summary.json``."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.config.output import atomic_write
from mjx_mouse.core import params as P
from mjx_mouse.tuning.spec import TuneSpec


def write_best(spec: TuneSpec, problem, best: dict, names, out: Path,
               controller_only: str | None = None) -> None:
  """Writes ``tuned.toml``, ``fixed.toml`` and ``best.json`` for ``best`` ({loss, step, start,
  x: bounded values}); with ``controller_only`` only the controller file, under that name.
  ``problem`` (a :class:`~mjx_mouse.tuning.loss.Problem`) assembles the params; ``names`` are the
  muscle names of the controller file's rows."""
  header = [f"tuned by `mjx-mouse tune {spec.path}`: objective {spec.objective.name},"
            f" loss {best['loss']:.6g} (start {best['start']}, step {best['step']})",
            "free: " + ", ".join(spec.free), "the cerebellum is off here as during tuning; "
            "the experiment switches it per run"]
  tuned = {"objective": spec.objective.name, "loss": best["loss"],
           "step": float(best["step"]), "start": float(best["start"])}
  # in the tuning precision whatever the caller's x64 state: every writer of tuned and start
  # files gets the same values
  with jax.enable_x64(problem.dtype == jnp.float64):
    params = problem.assemble({n: jnp.asarray(v, problem.dtype) for n, v in best["x"].items()})
    params = params._replace(cerebellum=params.cerebellum._replace(enabled=jnp.asarray(False)))
    text = P.controller_text(params, names, header, tuned, problem.sim)
  if controller_only:
    atomic_write(out / controller_only, text)
    return
  atomic_write(out / "tuned.toml", text)
  fixed = ["# tuned values as a sweep [fixed] table (paste into a sweep config)", "[fixed]"]
  fixed += [f'"{spec.free[n].leaf}" = ' + (
      P.format_numbers(v) if np.asarray(v).ndim < 2 else
      json.dumps(np.round(np.asarray(v), 6).tolist())) for n, v in best["x"].items()]
  atomic_write(out / "fixed.toml", "\n".join(fixed) + "\n")
  atomic_write(out / "best.json", json.dumps(
      {k: v for k, v in best.items() if k != "x"} | {"x": {n: np.asarray(v).tolist()
                                                       for n, v in best["x"].items()}},
      indent=1, default=float))


def write_history(out: Path, record) -> None:
  """``history.json`` of a :class:`~mjx_mouse.tuning.driver.Record`: per iteration the loss of
  every start (null where not finite), the terms, the rollouts spent and the wall time (s,
  compilation included) so far and the phase, and the non-finite events."""
  (out / "history.json").write_text(json.dumps(
      {"loss": [[None if not np.isfinite(v) else float(v) for v in row] for row in record.hist],
       "terms": record.terms, "rollouts": record.rollouts, "wall_s": record.wall,
       "phase": record.phase,
       "nonfinite_events": record.events}))


def write_starts(spec: TuneSpec, problem, chosen: list, names, out: Path) -> None:
  """``starts/start_I.toml``: every start's chosen point ({loss, step, start, x}; None: the
  start has none) as a controller file."""
  for i, point in enumerate(chosen):
    if point is not None:
      (out / "starts").mkdir(exist_ok=True)
      write_best(spec, problem, point, names, out / "starts", controller_only=f"start_{i}.toml")


def write_summary(out: Path, summary: dict) -> None:
  (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
