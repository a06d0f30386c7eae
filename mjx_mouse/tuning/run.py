"""A tuning run of a spec: its problem, its method's phases, the driver, the check of the result
in the ordinary rollout, and the files."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from mjx_mouse.analysis import plots
from mjx_mouse.core import model, muscles
from mjx_mouse.tuning import checks, methods, output
from mjx_mouse.tuning.driver import Record, drive, starts
from mjx_mouse.tuning.loss import Problem, build, precision
from mjx_mouse.tuning.spec import TuneSpec


def plan_text(spec: TuneSpec, steps: int) -> str:
  """What the method will do, in words."""
  m = spec.method
  return {"gradient": f"{steps} steps of {m.optimizer} on the gradient ({m.mode} mode)",
          "smoothed": f"{steps} steps of {m.optimizer} on the smoothed gradient "
                      f"({m.smooth_samples} samples, sigma {m.smooth_sigma})",
          "cma_es": f"{steps} CMA-ES generations of {m.population}",
          "hybrid": f"{m.es_generations} CMA-ES generations of {m.population}, then "
                    f"{steps} steps of {m.optimizer} on the gradient"}[m.name]


def tune(spec: TuneSpec, out_dir: str | Path | None = None, steps: int | None = None,
         progress: Callable = print, validate: bool = True,
         problem: Problem | None = None) -> dict:
  """Tunes the spec's free parameters; writes into ``out_dir`` (default ``spec.output``).

  Files: ``tuned.toml`` and ``best.json`` (rewritten atomically at every improvement),
  ``fixed.toml`` (the tuned values as a sweep ``[fixed]`` table), ``history.json`` (loss and
  terms per iteration and start, the rollouts spent per start, non-finite events),
  ``loss.png`` / ``loss.pdf``, ``summary.json`` (before/after: soft terms, the ordinary-rollout
  check of the start and of every start's chosen point, and ``success`` against ``[success]``),
  ``starts/start_I.toml`` (every start's chosen point as a controller file, written at the end).
  A start's chosen point is its lowest-loss point, or with ``tune.check_candidates`` K > 1 the
  lowest-loss of its K lowest-loss distinct points that reaches ``[success]`` in the ordinary
  rollout (its lowest-loss one if none does); ``tuned.toml`` then ends as the lowest-loss
  chosen point that reaches ``[success]`` (the lowest loss if none does).

  Args:
    spec: the validated spec.
    out_dir: output directory (default ``spec.output``).
    steps: overrides ``tune.steps`` (gradient steps, or CMA-ES generations for ``cma_es``).
    progress: a line printer.
    validate: check the start and every start's candidates in the ordinary rollout.
    problem: the problem to optimise (default ``loss.build(spec)``, in the tuning precision):
      e.g. the spec's problem with a cheap loss in place of the rollout.

  Returns:
    The summary (``summary.json``'s content) plus ``history``, the (iterations, starts) losses.
  """
  n_steps = int(steps or spec.method.steps)
  out = Path(out_dir or spec.output)
  out.mkdir(parents=True, exist_ok=True)
  _, names = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  with precision(spec):
    problem = problem or build(spec)
    rec = Record(spec.starts, problem.bounded,
                 lambda best: output.write_best(spec, problem, best, names, out), progress,
                 keep=spec.check_candidates)
    z = starts(problem.z0, spec.starts, spec.start_spread, spec.seed)
    initial = {n: np.asarray(v) for n, v in problem.bounded(z).items()}  # every start's x
    phases = methods.from_spec(spec, problem.loss, n_steps)
    progress(f"tune {spec.path}: objective {spec.objective.name}, {len(spec.free)} free leaves "
             f"({spec.n_free} numbers), {spec.starts} start(s), {plan_text(spec, n_steps)}, "
             f"{spec.precision}, solver iterations {problem.iterations or 'file'}, belt speeds "
             f"{list(spec.sim.speeds)} m/min")
    t0 = time.time()
    drive(phases, z, rec)
    wall = time.time() - t0
  summary = _summary(spec, problem, rec, wall)
  output.write_history(out, rec)
  history = np.array(rec.hist)
  figs = plots.plot_losses(history, out / "loss", f"{spec.objective.name} ({spec.method.name}): "
                           f"{Path(spec.path).name}")
  chosen = [c[0] | {"start": i} if c else None for i, c in enumerate(rec.candidates)]
  if validate and "x" in rec.best:
    progress("checking the start and every start's " + (
        f"{spec.check_candidates} lowest-loss points" if spec.check_candidates > 1 else "best")
        + " in the ordinary rollout (hard contacts, file's solver)")
    checked, chosen = judge(spec, rec, progress, initial)
    summary |= checked
    tuned = chosen[checked["candidates"]["tuned_start"]]
    if (tuned["start"], tuned["step"]) != (rec.best["start"], rec.best["step"]):
      output.write_best(spec, problem, tuned, names, out)
      progress(f"tuned.toml: start {tuned['start']}'s point of loss {tuned['loss']:.4g} "
               f"(iteration {tuned['step']}), the lowest-loss one that reaches [success]")
  output.write_starts(spec, problem, chosen, names, out)
  output.write_summary(out, summary)
  best = rec.best
  progress(f"best loss {best['loss']:.4g} (start {best['start']}, iteration {best['step']}); "
           f"initial {summary['loss_start0_initial']:.4g}; {len(rec.hist) - 1} iterations, "
           f"{rec.spent} rollouts per start, in {wall:.0f} s")
  progress(f"wrote {out / 'tuned.toml'}, {out / 'fixed.toml'}, {out / 'summary.json'}, "
           + ", ".join(str(f) for f in figs))
  summary["history"] = history
  return summary


def _summary(spec: TuneSpec, problem: Problem, rec: Record, wall: float) -> dict:
  """summary.json before the ordinary-rollout checks."""
  best = rec.best
  loss0 = float(rec.hist[0][0])
  s = spec.sim
  rollout_steps = int(round(s.duration_s / problem.hl.timestep)) * len(s.speeds)
  return {"config": spec.path, "objective": spec.objective.name, "method": spec.method.name,
          "belt_speeds_m_per_min": list(s.speeds),
          "steps_run": len(rec.hist) - 1,
          "wall_s": wall, "loss_start0_initial": loss0, "best": {
              "loss": best["loss"], "step": best["step"], "start": best["start"],
              "x": {n: v.tolist() for n, v in best.get("x", {}).items()},
              "terms": best.get("terms")},
          "initial_terms_start0": {n: v[0] for n, v in rec.terms[0].items()},
          "reduction": 1.0 - best["loss"] / loss0 if loss0 > 0 else float("nan"),
          "nonfinite_events": rec.events, "backtracks": rec.backtracks,
          "rollouts_per_start": rec.spent, "physics_steps_per_rollout": rollout_steps,
          "start_best_loss": [float(v) if np.isfinite(v) else None for v in rec.own_best],
          "mode": spec.method.mode, "precision": spec.precision,
          "solver_iterations": problem.iterations, "device": str(jax.devices()[0]),
          # the ordinary-rollout spec of the tuned values (hard_check), to re-simulate them
          "run_spec": spec.run_spec().to_dict()}


def chosen_rank(reached: list) -> int:
  """The rank of a start's chosen candidate (lowest loss first): the first that reaches
  ``[success]``, else 0 (its lowest loss)."""
  return next((r for r, ok in enumerate(reached) if ok), 0)


def judge(spec: TuneSpec, rec: Record, progress: Callable,
          initial: dict) -> tuple[dict, list]:
  """Every start's initial point and candidates in the ordinary rollout (one batch), their
  ``[success]`` judgement and each start's chosen candidate (:func:`chosen_rank`).

  Args:
    initial: every start's initial point, {name: (starts, ...) bounded values}; start 0's is
      the spec's start.

  Returns summary.json's check_start (start 0's initial point), check_best (of the point
  ``tuned.toml`` ends as), check_starts and success (of the chosen points, and
  ``initially_reached``: which starts met the criteria before any iteration) and candidates
  (per start: the chosen rank and iteration, and every candidate's loss, iteration and
  success; the start of ``tuned.toml``), and the chosen point per start ({loss, step, start,
  x, terms}; None for a start without a finite point).
  """
  rows = [(i, c) for i, cands in enumerate(rec.candidates) for c in cands]
  xs = {n: np.concatenate([np.asarray(v, float)] + [np.asarray(c["x"][n], float)[None]
                                                    for _, c in rows])
        for n, v in initial.items()}
  judged = checks.hard_checks(spec, xs)
  first, judged = judged[:spec.starts], judged[spec.starts:]
  per = [[] for _ in range(spec.starts)]  # per start, per candidate: (check, success)
  for (i, _), j in zip(rows, judged):
    per[i].append((j, checks.success(spec, j)))
  ranks = [chosen_rank([bool(s["reached"]) for _, s in p]) for p in per]
  chosen = [cands[r] | {"start": i} if cands else None
            for i, (cands, r) in enumerate(zip(rec.candidates, ranks))]
  reached = [bool(p[r][1]["reached"]) if p else False for p, r in zip(per, ranks)]
  best = rec.best["start"]
  if spec.check_candidates > 1 and any(reached):
    best = min((i for i in range(spec.starts) if reached[i]), key=lambda i: chosen[i]["loss"])
  out = {"check_start": first[0], "check_best": per[best][ranks[best]][0],
         "check_starts": [p[r][0] if p else None for p, r in zip(per, ranks)]}
  if spec.success:
    judgements = [p[r][1] if p else {"reached": False, "terms": {}} for p, r in zip(per, ranks)]
    initially = [bool(checks.success(spec, j)["reached"]) for j in first]
    out["success"] = {"best": per[best][ranks[best]][1],
                      "starts_reached": [j["reached"] for j in judgements],
                      "rate": float(np.mean(reached)), "initially_reached": initially}
    later = sum(r > 0 for r in ranks)
    progress(f"success: {sum(reached)} of {spec.starts} starts reach the [success] criteria "
             "in the ordinary rollout" + (f" ({later} at a candidate other than their lowest "
                                           "loss)" if spec.check_candidates > 1 else "")
             + f"; {sum(initially)} met them at their initial point")
  out["candidates"] = {"tuned_start": best, "per_start": [
      {"rank": r, "step": cands[r]["step"] if cands else None,
       "losses": [c["loss"] for c in cands], "steps": [c["step"] for c in cands],
       "reached": [s["reached"] for _, s in p]}
      for cands, p, r in zip(rec.candidates, per, ranks)]}
  return out, chosen
