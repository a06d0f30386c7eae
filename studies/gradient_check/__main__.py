"""Are the tuning gradients right at the default controller? AD against central differences.

The tuning loss (``tuning.build``: the gait objective of configs/tune_gait.toml, the
differentiable closed loop, solver iterations 1) at ``models/controller.toml``, differentiated in
the tuner's unbounded space z (bounds centred on the default, so z0 = 0 and dx/dz = span / 2).

  python -m studies.gradient_check check --horizons 0.15,0.5 --precisions float64,float32
      reverse (and forward, up to 0.5 s) AD against central differences (L(z+h e) - L(z-h e)) / 2h
      for h = 1e-2 ... 1e-8; one compile per (horizon, precision), the FD points one vmapped
      batch; rows appended to --csv (default docs/tuning/gradient_check.csv)
  python -m studies.gradient_check locate --param cpg.onset[0] --horizon 0.15
      the loss along one coordinate at steps 1e-9 ... 1e-1 (jumps or plateaus: roughness), and
      the first time the forward tangent of the trajectory and its central difference part
      (and what happens there: a toe crossing the contact threshold, a phase reset)
  python -m studies.gradient_check smooth --horizon 0.15
      the same check at another soft-contact temperature, and the randomised-smoothing estimator
      of tune.method = "smoothed" (bias and spread against a central difference, step 0.05, of
      the Monte-Carlo smoothed loss)
  python -m studies.gradient_check suite
      the loss of the suite's older check (gait + symmetry terms, 1.5x split, knob.y = +-0.05,
      bounded space) at the default controller: AD and FD at steps 1e-3 ... 1e-8
  python -m studies.gradient_check table [--doc docs/tuning.md]
      the Markdown tables of the CSVs (between <!-- gradient_check --> markers of --doc)
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from mjx_mouse import tuning
from mjx_mouse.analysis import objectives as O
from mjx_mouse.core import model, params as P, protocol, rollout as R
from mjx_mouse.jaxsetup import enable_compilation_cache
from mjx_mouse.paths import REPO
from mjx_mouse.tuning import gradients as G
from mjx_mouse.tuning.spec import param_shapes
from studies.provenance import git_commit

CSV = REPO / "docs" / "tuning" / "gradient_check.csv"
LOCATE = REPO / "docs" / "tuning" / "gradient_locate.json"
SMOOTH = REPO / "docs" / "tuning" / "gradient_smooth.csv"
SUITE = REPO / "docs" / "tuning" / "gradient_check_suite_loss.json"
# Half-widths of the bounds around the default's values: x = x0 + span tanh(z / 2), so
# dx/dz = span / 2 at z0 = 0 and a step h in z moves x by about h span / 2.
SPANS = {"cpg.onset": 1.0, "cpg.duration": 0.5, "cpg.weights": 0.5, "cpg.hip_threshold": 0.35,
         "cpg.omega": 5.0}
# The coordinates checked (entries of the free parameters; weights [muscle, pulse]).
CHECKED = (["cpg.onset[%d]" % i for i in range(4)] + ["cpg.duration[%d]" % i for i in range(4)]
           + ["cpg.weights[0,0]", "cpg.weights[1,2]", "cpg.weights[6,3]", "cpg.hip_threshold",
              "cpg.omega"])
# The coordinates of the smoothing comparison (a subset: each costs 2 n_ref rollouts).
SMOOTHED = ("cpg.onset[1]", "cpg.duration[3]", "cpg.weights[0,0]", "cpg.omega")
STEPS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
SETTLE = {0.15: 0.05, 0.5: 0.25, 1.5: 0.5}  # s before the measured window, per horizon
FORWARD_UP_TO = 0.5  # s: forward mode (one tangent per checked coordinate) up to this horizon
# The gait objective of configs/tune_gait.toml (its targets and weights).
TARGETS = {"stride_frequency_hz": 3.0, "duty_factor": 0.54, "relative_phase_rad": math.pi,
           "stance_toe_speed_ratio": 1.0, "step_length_m": 0.0177}
FIELDS = ("parameter", "horizon_s", "precision", "step", "ad_reverse", "ad_forward", "fd",
          "rel_error")


def spec(precision: str = "float64", contact_temperature_m: float | None = None,
         method: str = "gradient") -> tuning.TuneSpec:
  """The tune spec of the check (1.5 s at 6 m/min as configs/tune_gait.toml; the horizon is
  given to :func:`problem`)."""
  shapes = param_shapes()
  free = {}
  for n, span in SPANS.items():
    shape, x0 = shapes[n]
    free[n] = tuning.FreeParam(n, lo=x0 - span, hi=x0 + span, x0=x0)
  extra = {} if contact_temperature_m is None else {"contact_temperature_m": contact_temperature_m}
  sim = tuning.TuneSim(duration_s=1.5, settle_s=0.5, speeds=(6.0,), **extra)
  return tuning.TuneSpec(
      path="<studies.gradient_check>", output="runs/gradient_check",
      objective=tuning.Objective("gait", TARGETS, {k: 1.0 for k in TARGETS}),
      method=tuning.MethodSpec(steps=1, learning_rate=0.1, clip_norm=1.0, name=method),
      sim=sim, free=free, starts=1, precision=precision)


def problem(horizon: float, precision: str = "float64", **kw):
  """(Problem, flat z0, unravel, names of the flat entries) at ``horizon`` s; call inside
  ``tuning.precision``."""
  p = tuning.build(spec(precision, **kw), duration_s=horizon, settle_s=SETTLE[horizon])
  flat0, unravel = ravel_pytree(p.z0)
  names = []
  for k in sorted(p.z0):  # ravel order
    shape = np.shape(p.z0[k])
    for ix in np.ndindex(*shape):
      names.append(k + ("[%s]" % ",".join(map(str, ix)) if ix else ""))
  return p, flat0, unravel, names


def _timed(f, *args):
  """(f(*args), compile s, run s) of a jitted f."""
  t0 = time.perf_counter()
  compiled = f.lower(*args).compile()
  t1 = time.perf_counter()
  out = jax.block_until_ready(compiled(*args))
  return out, t1 - t0, time.perf_counter() - t1


def check(horizon: float, precision: str, forward: bool,
          contact_temperature_m: float | None = None) -> tuple[list[dict], dict]:
  """Rows of :data:`FIELDS` for the checked coordinates at one horizon and precision (and soft
  contact temperature, default the tuner's), and the timings."""
  s = spec(precision, contact_temperature_m)
  with tuning.precision(s):
    p, flat0, unravel, names = problem(horizon, precision,
                                       contact_temperature_m=contact_temperature_m)
    f = lambda flat: p.loss(unravel(flat))[0]
    idx = [names.index(n) for n in CHECKED]
    eye = jnp.eye(flat0.size, dtype=flat0.dtype)[jnp.asarray(idx)]
    steps = jnp.asarray(STEPS, flat0.dtype)
    plus = (flat0 + steps[:, None, None] * eye[None]).reshape(-1, flat0.size)
    minus = (flat0 - steps[:, None, None] * eye[None]).reshape(-1, flat0.size)
    (loss0, g), *t_rev = _timed(jax.jit(jax.value_and_grad(f)), flat0)
    pts = jnp.concatenate([plus, minus])
    if forward:  # one tangent per checked coordinate, compiled with the FD batch
      batch = jax.jit(lambda pts: (jax.vmap(f)(pts),
                                   jax.vmap(lambda t: jax.jvp(f, (flat0,), (t,))[1])(eye)))
      (vals, fwd), *t_fd = _timed(batch, pts)
      fwd = np.asarray(fwd, float)
    else:
      vals, *t_fd = _timed(jax.jit(jax.vmap(f)), pts)
      fwd = None
  g = np.asarray(g, float)
  vals = np.asarray(vals, float).reshape(2, len(STEPS), len(idx))
  fd = (vals[0] - vals[1]) / (2 * np.asarray(STEPS)[:, None])
  rows = []
  for j, n in enumerate(CHECKED):
    a = g[idx[j]]
    for k, h in enumerate(STEPS):
      rows.append({"parameter": n, "horizon_s": horizon, "precision": precision, "step": h,
                   "ad_reverse": a, "ad_forward": "" if fwd is None else fwd[j],
                   "fd": fd[k, j], "rel_error": abs(a - fd[k, j]) / max(abs(a), abs(fd[k, j]),
                                                                       1e-300)})
  timing = {"horizon_s": horizon, "precision": precision, "loss": float(loss0),
            "reverse_compile_s": t_rev[0], "reverse_run_s": t_rev[1],
            "batch_compile_s": t_fd[0], "batch_run_s": t_fd[1], "fd_points": int(vals.size),
            "forward_tangents": 0 if fwd is None else len(idx),
            "max_abs_grad": float(np.max(np.abs(g)))}
  return rows, timing


def _write_csv(path: Path, rows: list[dict], fields=FIELDS) -> None:
  """Appends ``rows``, replacing earlier rows of the same (horizon, precision) or key."""
  old = list(csv.DictReader(open(path, newline=""))) if path.is_file() else []
  key = lambda r: tuple(str(r[k]) for k in fields[1:3])
  new_keys = {key({k: str(v) for k, v in r.items()}) for r in rows}
  keep = [r for r in old if key(r) not in new_keys]
  path.parent.mkdir(parents=True, exist_ok=True)
  with open(path, "w", newline="") as fh:
    w = csv.DictWriter(fh, fieldnames=fields)
    w.writeheader()
    for r in keep + rows:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def _provenance() -> dict:
  return {"commit": git_commit(), "machine": platform.node(), "cpu": platform.processor() or
          platform.machine(), "jax": jax.__version__, "device": str(jax.devices()[0])}


def cmd_check(a) -> int:
  for horizon in a.horizons:
    for precision in a.precisions:
      rows, timing = check(horizon, precision, forward=horizon <= FORWARD_UP_TO)
      _write_csv(a.csv, rows)
      print(json.dumps({**timing, **_provenance()}), flush=True)
      print_table(rows)
  return 0


def _coordinate(names: list[str], param: str) -> int:
  if param not in names:
    raise SystemExit(f"--param {param!r}: not a free coordinate; allowed: {names}")
  return names.index(param)


def locate(param: str, horizon: float, h: float) -> dict:
  """Where AD and FD part for one coordinate (float64): the loss along it, and per trace
  record the forward tangent of the trajectory against its central difference with step h."""
  s = spec("float64")
  with tuning.precision(s):
    p, flat0, unravel, names = problem(horizon)
    i = _coordinate(names, param)
    e = jnp.zeros_like(flat0).at[i].set(1.0)
    f = lambda flat: p.loss(unravel(flat))[0]
    grid = np.concatenate([-np.logspace(-1, -9, 33), [0.0], np.logspace(-9, -1, 33)])
    line = np.asarray(jax.jit(jax.vmap(lambda t: f(flat0 + t * e)))(jnp.asarray(grid)))

    def traj(flat):
      _, out = R.rollout(p.hl, p.sim, p.assemble(p.bounded(unravel(flat))))
      return {"toe": out.toe, "clearance": out.clearance, "phase": out.cycles,
              "act": out.act}, out

    (x0, out0), (dx, _) = jax.jit(lambda fl: jax.jvp(traj, (fl,), (e,)))(flat0)
    xs = jax.jit(jax.vmap(lambda fl: traj(fl)[0]))(jnp.stack([flat0 + h * e, flat0 - h * e]))
  time_s = np.asarray(out0.time)
  first = {}
  per_record = {}
  for k in x0:
    ad = np.asarray(dx[k]).reshape(len(time_s), -1)
    fd = (np.asarray(xs[k][0]) - np.asarray(xs[k][1])).reshape(len(time_s), -1) / (2 * h)
    scale = np.maximum(np.max(np.abs(fd), axis=1), np.max(np.abs(ad), axis=1)) + 1e-12
    err = np.max(np.abs(ad - fd), axis=1) / scale
    per_record[k] = err
    bad = np.flatnonzero(err > 0.1)
    first[k] = {"first_t_s": float(time_s[bad[0]]) if bad.size else None,
                "max_rel_error": float(err.max())}
  # events of the unperturbed trajectory: contact changes (clearance crossing the threshold) and
  # phase resets (a jump of the unwrapped phase beyond the steady advance)
  clear = np.asarray(out0.clearance)
  contact = clear < p.sim.contact_threshold
  changes = [(float(time_s[j + 1]), int(leg))
             for j, leg in zip(*np.nonzero(np.diff(contact, axis=0)))]
  resets = np.asarray(out0.n_resets)
  reset_t = [(float(time_s[j + 1]), int(leg))
             for j, leg in zip(*np.nonzero(np.diff(resets, axis=0)))]
  t_first = min((v["first_t_s"] for v in first.values() if v["first_t_s"] is not None),
                default=None)
  near = lambda ev: [x for x in ev if t_first is not None and abs(x[0] - t_first) <= 0.005]
  return {"param": param, "horizon_s": horizon, "fd_step": h, "loss_line": {
      "offset": grid.tolist(), "loss": line.tolist()},
      "diverge": first, "first_t_s": t_first,
      "contact_changes": changes, "resets": reset_t,
      "events_within_5ms": {"contact_changes": near(changes), "resets": near(reset_t)},
      "clearance_m": clear.tolist(),
      "record_dt_s": float(time_s[1] - time_s[0]),
      "error_by_time": {k: v.tolist() for k, v in per_record.items()}, "time_s": time_s.tolist()}


def cmd_locate(a) -> int:
  out = locate(a.param, a.horizon, a.fd_step)
  old = json.loads(a.out.read_text()) if a.out.is_file() else {}
  old[f"{a.param}@{a.horizon}"] = {**out, **_provenance()}
  a.out.write_text(json.dumps(old, indent=1, default=float))
  summary = {k: out[k] for k in ("param", "horizon_s", "fd_step", "diverge", "first_t_s",
                                 "events_within_5ms")}
  print(json.dumps(summary, indent=1, default=float))
  line = out["loss_line"]
  print("offset        loss - loss(0)")
  l0 = line["loss"][len(line["loss"]) // 2]
  for t, v in zip(line["offset"], line["loss"]):
    print(f"{t:+.3e}  {v - l0:+.6e}")
  return 0


def smooth(horizon: float, temperatures: list[float], samples: int, sigma: float,
           repeats: int, big_step: float, n_ref: int = 32) -> list[dict]:
  """Rows: the plain check at each contact temperature (AD, FD at 1e-3 and 1e-6), and the
  smoothed estimator's mean and SD over ``repeats`` keys against a central difference
  (``big_step``) of the smoothed loss, a Monte-Carlo mean over ``n_ref`` common samples."""
  rows = []
  for temp in temperatures:
    plain, _ = check(horizon, "float64", forward=horizon <= FORWARD_UP_TO,
                     contact_temperature_m=temp)
    by = {(r["parameter"], r["step"]): r for r in plain}
    for n in SMOOTHED:
      rows.append({"parameter": n, "estimator": "plain", "contact_temperature_m": temp,
                   "ad_mean": by[n, 1e-3]["ad_reverse"], "ad_sd": 0.0,
                   "fd_1e-3": by[n, 1e-3]["fd"], "fd_1e-6": by[n, 1e-6]["fd"],
                   "reference": "", "bias": "", "rmse": ""})
  # randomised smoothing at the default temperature: G.smoothed_value_and_grad, as the tuner
  s = spec("float64", method="smoothed")
  with tuning.precision(s):
    p, flat0, unravel, names = problem(horizon)
    idx = [names.index(n) for n in SMOOTHED]
    vg = G.smoothed_value_and_grad(p.loss, samples, sigma)
    z1 = jax.tree.map(lambda a: a[None], p.z0)
    est = []
    for r in range(repeats):
      _, gz, _ = vg(z1, jax.random.PRNGKey(r))
      est.append(np.asarray(ravel_pytree(jax.tree.map(lambda a: a[0], gz))[0])[idx])
    est = np.stack(est)
    # reference: d/dz_i E[L(z + sigma eps)] by a central difference of step big_step, the
    # expectation over n_ref common (antithetic) samples, all points one batch
    eps = jax.random.normal(jax.random.PRNGKey(10_000), (n_ref // 2, flat0.size), flat0.dtype)
    eps = jnp.concatenate([eps, -eps])
    e = big_step * jnp.eye(flat0.size, dtype=flat0.dtype)[jnp.asarray(idx)]
    pts = jnp.concatenate([(flat0 + e[:, None] + sigma * eps[None]).reshape(-1, flat0.size),
                           (flat0 - e[:, None] + sigma * eps[None]).reshape(-1, flat0.size)])
    vals = np.asarray(jax.jit(jax.vmap(lambda fl: p.loss(unravel(fl))[0]))(pts))
  vals = vals.reshape(2, len(idx), n_ref)
  for j, n in enumerate(SMOOTHED):
    ok = np.isfinite(vals[0, j]) & np.isfinite(vals[1, j])
    ref = np.mean((vals[0, j] - vals[1, j])[ok]) / (2 * big_step)
    e = est[:, j]
    rows.append({"parameter": n, "estimator": f"smoothed sigma={sigma:g} samples={samples}",
                 "contact_temperature_m": s.sim.contact_temperature_m, "ad_mean": e.mean(),
                 "ad_sd": e.std(ddof=1), "fd_1e-3": "", "fd_1e-6": "", "reference": ref,
                 "bias": e.mean() - ref, "rmse": float(np.sqrt(np.mean((e - ref) ** 2)))})
  return rows


SMOOTH_FIELDS = ("parameter", "estimator", "contact_temperature_m", "ad_mean", "ad_sd",
                 "fd_1e-3", "fd_1e-6", "reference", "bias", "rmse")


def cmd_smooth(a) -> int:
  t0 = time.perf_counter()
  rows = smooth(a.horizon, a.temperatures, a.samples, a.sigma, a.repeats, a.big_step)
  rows = [{**r, "horizon_s": a.horizon} for r in rows]
  fields = ("horizon_s",) + SMOOTH_FIELDS
  path = a.out
  with open(path, "w", newline="") as fh:
    w = csv.DictWriter(fh, fieldnames=fields)
    w.writeheader()
    for r in rows:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
  print(json.dumps({"wall_s": time.perf_counter() - t0, **_provenance()}))
  print(open(path).read())
  return 0


def suite_loss_check(steps=(1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)) -> dict:
  """The loss of the suite's older gradient check (tests/test_tuning.py: the gait terms plus
  1e-2 x the symmetry term over 0.15 s of a 1.5x split at 6 m/min, knob.y = (0.05, -0.05), in
  the bounded space x) at the default controller: AD and central differences at ``steps``."""
  names = ("cpg.omega", "cpg.onset", "cpg.duration", "cpg.weights", "cpg.hip_threshold",
           "knob.y")
  targets = {k: TARGETS[k] for k in ("stride_frequency_hz", "duty_factor", "relative_phase_rad",
                                     "stance_toe_speed_ratio")}
  with jax.enable_x64(True):
    hl = model.load(iterations=1, x64=True)
    base, _ = P.default_params()
    base = P.cast(base._replace(protocol=protocol.split_belt(0.1, 1.5, 0.0, 1e9)), jnp.float64)
    sim = R.SimConfig(duration=0.15).differentiable()

    def loss(x):
      p = base
      for n, v in x.items():
        p = P.replace(p, tuning.KNOBS.get(n, n), v)
      _, out = R.rollout(hl, sim, p)
      return (O.gait_loss(out, 0.05, targets, {k: 1.0 for k in targets})[0]
              + 1e-2 * O.symmetry_loss(out, 0.05, 1)[0])

    x0 = {n: (P.get(base, n) if n != "knob.y" else jnp.array([0.05, -0.05])) for n in names}
    flat0, unravel = ravel_pytree(x0)
    f = lambda flat: loss(unravel(flat))
    g = np.asarray(jax.jit(jax.grad(f))(flat0))
    n = flat0.size
    eye = jnp.eye(n, dtype=flat0.dtype)
    h = jnp.asarray(steps, flat0.dtype)[:, None, None]
    pts = jnp.concatenate([(flat0 + h * eye).reshape(-1, n), (flat0 - h * eye).reshape(-1, n)])
    vals = np.asarray(jax.jit(jax.vmap(f))(pts)).reshape(2, len(steps), n)
  fd = (vals[0] - vals[1]) / (2 * np.asarray(steps)[:, None])
  labels = [f"{k}[{i}]" for k in sorted(x0) for i in range(np.size(x0[k]))]
  return {"names": labels, "ad": g.tolist(), "steps": list(steps), "fd": fd.tolist()}


def cmd_suite(a) -> int:
  out = suite_loss_check()
  a.out.write_text(json.dumps({**out, **_provenance()}, indent=1))
  print("coordinate AD | FD at " + " ".join(f"{h:.0e}" for h in out["steps"]))
  for i, n in enumerate(out["names"]):
    print(f"{n} {out['ad'][i]:.5g} | " + " ".join(f"{row[i]:.5g}" for row in out["fd"]))
  return 0


def _g(v) -> str:
  return "" if v in ("", None) else f"{float(v):.4g}"


def print_table(rows: list[dict]) -> None:
  print(markdown(rows))


def markdown(rows: list[dict]) -> str:
  """Per (parameter, horizon, precision): AD (reverse, forward) and the central difference with
  its relative error at each step."""
  if not rows:
    return ""
  steps = sorted({float(r["step"]) for r in rows}, reverse=True)
  head = ("| parameter | horizon s | precision | AD reverse | AD forward | "
          + " | ".join(f"FD h={h:.0e} (rel. err.)" for h in steps) + " |")
  out = [head, "|" + "---|" * (5 + len(steps))]
  groups = {}
  for r in rows:
    groups.setdefault((r["parameter"], float(r["horizon_s"]), r["precision"]), {})[
        float(r["step"])] = r
  order = {n: i for i, n in enumerate(CHECKED)}
  for (n, hz, prec), by_step in sorted(groups.items(),
                                       key=lambda kv: (kv[0][1], kv[0][2], order.get(kv[0][0], 99))):
    any_row = next(iter(by_step.values()))
    cells = [f"{_g(by_step[h]['fd'])} ({float(by_step[h]['rel_error']):.1g})" if h in by_step
             else "" for h in steps]
    out.append(f"| {n} | {hz:g} | {prec} | {_g(any_row['ad_reverse'])} | "
               f"{_g(any_row['ad_forward'])} | " + " | ".join(cells) + " |")
  return "\n".join(out)


def cmd_table(a) -> int:
  text = markdown(list(csv.DictReader(open(a.csv, newline=""))))
  if a.doc is None:
    print(text)
    return 0
  doc = Path(a.doc).read_text()
  lo, hi = "<!-- gradient_check -->", "<!-- /gradient_check -->"
  if lo not in doc or hi not in doc:
    print(f"gradient_check: error: {a.doc} has no {lo} ... {hi} markers", file=sys.stderr)
    return 2
  head, rest = doc.split(lo, 1)
  _, tail = rest.split(hi, 1)
  Path(a.doc).write_text(head + lo + "\n" + text + "\n" + hi + tail)
  return 0


def _floats(s: str) -> list[float]:
  return [float(x) for x in s.split(",")]


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m studies.gradient_check",
                               description=__doc__.splitlines()[0])
  sub = ap.add_subparsers(dest="cmd", required=True)
  c = sub.add_parser("check", help="AD against central differences -> --csv")
  c.add_argument("--horizons", type=_floats, default=[0.15, 0.5])
  c.add_argument("--precisions", type=lambda s: s.split(","), default=["float64", "float32"])
  c.add_argument("--csv", type=Path, default=CSV)
  lc = sub.add_parser("locate", help="where AD and FD part, for one coordinate")
  lc.add_argument("--param", default="cpg.onset[0]")
  lc.add_argument("--horizon", type=float, default=0.15)
  lc.add_argument("--fd-step", type=float, default=1e-6)
  lc.add_argument("--out", type=Path, default=LOCATE)
  sm = sub.add_parser("smooth", help="soft-contact temperatures and the smoothed estimator")
  sm.add_argument("--horizon", type=float, default=0.15)
  sm.add_argument("--temperatures", type=_floats, default=[2e-5, 2e-4])
  sm.add_argument("--samples", type=int, default=8)
  sm.add_argument("--sigma", type=float, default=0.1)
  sm.add_argument("--repeats", type=int, default=6)
  sm.add_argument("--big-step", type=float, default=0.05)
  sm.add_argument("--out", type=Path, default=SMOOTH)
  su = sub.add_parser("suite", help="the suite's older check loss at the default controller")
  su.add_argument("--out", type=Path, default=SUITE)
  t = sub.add_parser("table", help="the Markdown table of --csv (into --doc's markers)")
  t.add_argument("--csv", type=Path, default=CSV)
  t.add_argument("--doc", default=None)
  a = ap.parse_args(argv)
  for h in getattr(a, "horizons", [getattr(a, "horizon", 0.15)]):
    if h not in SETTLE:
      ap.error(f"horizon {h!r}: allowed {sorted(SETTLE)} (each has its settle time)")
  enable_compilation_cache()
  return {"check": cmd_check, "locate": cmd_locate, "smooth": cmd_smooth,
          "table": cmd_table, "suite": cmd_suite}[a.cmd](a)


if __name__ == "__main__":
  sys.exit(main())
