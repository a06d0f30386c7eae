"""Constrained search for a clean swing from the default controller, screened on the experiment.

The problem it addresses: a controller (``models/controller.toml`` when this search ran) kept the
paper's claims but its toe scuffed the belt just after liftoff at 6-12 m/min; the stance-hold
controller (``models/controllers/stance_hold_3_15.toml``) has a clean swing but loses the after-effect and the ratio
ordering. This search starts from the default and frees only what shapes the end of stance and
the swing, leaving the stance pattern (E1, E2 weights) that carries the split-belt behaviour:

- ``hip_threshold`` and the reset window's lower end;
- ``f_lead``: the flexion pulse F may start up to ``--max-lead`` rad before the cycle's end
  (F onset 2 pi - lead, E3 shortened by as much), so that flexion can begin before the belt
  pulls the toe off even where the hip reset fires late or not at all (the reset still sends
  the phase to 0, inside F);
- the E2/E3 cut (E3 onset);
- the weights of F (PMA, TA, POP, SM) and of E3 (SOL, LG, CF, RF, TA);
- with ``--p-hold P`` a fraction P of the candidates also gets the stance hold (window end 6.2).

Each candidate runs at the tied speeds ``--speeds`` and, without the cerebellum, at the split
belts ``--splits`` (fast right from ``--t-split``), in one vmapped batch, scored as
``search_range.py`` does (contact runs < 8 ms, flexion before liftoff, clearance, resets per
stride, frequency and stance against speed, the 6 m/min gait, 1:1 split stepping, joint limits)
plus the split asymmetry without cerebellum (DS_slow - DS_fast from the online estimate): early
(first 5 values) against late (last 10) within 10 %, and growing with the ratio. Then
(``--screen K``) the K best candidates run the experiment's conditions (``--config``, its learning
rule; ``--screen-seeds``, a shorter protocol with ``--t-split/--t-post/--exp-duration``) in one
batch, and the claims of ``mjx_mouse.analysis.claims`` and ``shared/checks/experiment_summary.py``
are evaluated per candidate. ``--screen-only JSON`` screens candidates of an earlier result
(``--picks ROUND:RANK ...``; ``base`` = the start file itself).

  python -m studies.controller_search.search_swing --rounds 4:0.2:0.1 --duration 3 --screen 2 \\
      --screen-seeds 1 --exp-duration 8 --t-split 2 --t-post 6 --out runs/smoke_swing.json
  python -m studies.controller_search.search_swing --rounds 1024:0.3:0.15,512:0.12:0.06 --screen 24 \\
      --out $OUT/swing.json                                         # GPU
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mjx_mouse.analysis import gait
from mjx_mouse.analysis.claims import mean_checks
from mjx_mouse.core import model, muscles, params as P, rollout as R
from mjx_mouse.paths import CONFIGS_DIR
from studies.controller_search import search_range as S
from studies.controller_search.search import PULSE

FREE_WEIGHTS = [
    ("PMA", "F"), ("TA", "F"), ("POP", "F"), ("SM", "F"),
    ("SOL", "E3"), ("LG", "E3"), ("CF", "E3"), ("RF", "E3"), ("TA", "E3"),
]
TWO_PI = 2 * math.pi


def sample(base: P.Params, names, n: int, rng, w_sigma: float, t_sigma: float, p_hold: float,
           max_lead: float, free_window: bool = True) -> list[dict]:
  """n candidates around ``base`` (candidate 0 = base). A candidate is a dict of arrays:
  weights, onset, duration, hip_threshold, reset_window, stance_hold."""
  w0 = np.asarray(base.cpg.weights, float)
  on0 = np.asarray(base.cpg.onset, float)
  du0 = np.asarray(base.cpg.duration, float)
  th0 = float(base.cpg.hip_threshold)
  win0 = np.asarray(base.cpg.reset_window, float)
  hold0 = bool(base.cpg.stance_hold)
  lead0 = (TWO_PI - on0[0]) % TWO_PI  # F starts lead0 before the cycle's end
  e3_0 = on0[3]
  f_end0 = (on0[0] + du0[0]) % TWO_PI  # = E1 onset (contiguous)
  out = []
  for i in range(n):
    w, th, win, hold, lead, e3 = w0.copy(), th0, win0.copy(), hold0, lead0, e3_0
    if i > 0:
      for m, j in FREE_WEIGHTS:
        mi = names.index(m)
        w[mi, PULSE[j]] = min(max(w[mi, PULSE[j]], 0.03) * math.exp(rng.normal(0, w_sigma)), 1.0)
      th = float(np.clip(th0 + rng.normal(0, 0.6 * t_sigma + 0.02), 0.05, 0.7))
      # half of the candidates keep the lead they start with; the others draw a new one
      if rng.random() < 0.5:
        lead = float(np.clip(lead0 + rng.normal(0, t_sigma) if lead0 > 0 else
                             rng.uniform(0, max_lead), 0.0, max_lead))
      e3 = float(np.clip(e3_0 + rng.normal(0, 0.5 * t_sigma), on0[2] + 0.5, TWO_PI - lead - 0.4))
      if free_window:
        win[0] = float(np.clip(win0[0] + rng.normal(0, t_sigma), 3.2, 4.8))
      if p_hold > 0 and rng.random() < p_hold:
        hold = not hold0
    if hold:
      win[1] = min(win[1], 6.2)
    else:
      win[1] = TWO_PI
    if hold and TWO_PI - lead < win[1]:
      lead = TWO_PI - win[1]  # a waiting phase must not be inside F
    on = np.array([(TWO_PI - lead) % TWO_PI, f_end0, on0[2], e3])
    du = np.array([lead + f_end0, on0[2] - f_end0, e3 - on0[2], TWO_PI - lead - e3])
    out.append({"weights": w, "onset": on, "duration": du, "hip_threshold": th,
                "reset_window": win, "stance_hold": bool(hold), "f_lead": float(lead)})
  return out


def probe(base: P.Params, names, mods: dict, max_lead: float) -> dict:
  """The base candidate with hand changes: f_lead, e3_onset, hip_threshold, window_lo,
  stance_hold, and weights as "MUSCLE.PULSE": value."""
  p = base
  for k, v in mods.items():
    if "." in k and k.split(".")[1] in PULSE:
      m, j = k.split(".")
      w = np.asarray(p.cpg.weights, float).copy()
      w[names.index(m), PULSE[j]] = v
      p = P.replace(p, "cpg.weights", w)
    elif k == "hip_threshold":
      p = P.replace(p, "cpg.hip_threshold", v)
    elif k == "window_lo":
      p = P.replace(p, "cpg.reset_window", [v, float(p.cpg.reset_window[1])])
    elif k == "stance_hold":
      p = p._replace(cpg=p.cpg._replace(stance_hold=np.asarray(bool(v))))
      if v:
        p = P.replace(p, "cpg.reset_window", [float(p.cpg.reset_window[0]), 6.2])
  c = sample(p, names, 1, None, 0, 0, 0, max_lead)[0]
  lead = float(mods.get("f_lead", c["f_lead"]))
  e3 = float(mods.get("e3_onset", c["onset"][3]))
  on, du = np.asarray(c["onset"]), np.asarray(c["duration"])
  f_end = (on[0] + du[0]) % TWO_PI
  c["onset"] = np.array([(TWO_PI - lead) % TWO_PI, f_end, on[2], e3])
  c["duration"] = np.array([lead + f_end, on[2] - f_end, e3 - on[2], TWO_PI - lead - e3])
  c["f_lead"] = lead
  c["probe"] = mods
  return c


def apply(base: P.Params, cand: dict) -> P.Params:
  p = base
  for k in ("weights", "onset", "duration", "hip_threshold", "reset_window"):
    p = P.replace(p, f"cpg.{k}", np.asarray(cand[k], float))
  return p._replace(cpg=p.cpg._replace(stance_hold=np.asarray(bool(cand["stance_hold"]))))


def conditions(speeds, splits, t_split):
  return S.conditions(speeds, splits, t_split)


# --- metrics (worker processes) ---------------------------------------------------------

def f_onsets(phase, on_f):
  """Indices where the F pulse switches on (phase enters [on_f, on_f + dur) from outside)."""
  d = np.mod(phase - on_f, TWO_PI)
  # F on = d small; entering = d drops (a wrap of d, or a reset jumping into F)
  return np.flatnonzero(np.diff(d) < -math.pi / 2) + 1


def lead_ms(time, contact, phase, on_f, n_debounce):
  """Per leg: liftoff minus the last F onset before it (within 100 ms), ms."""
  out = []
  for leg in range(2):
    ev_at, new = gait.transitions(contact[:, leg], n_debounce)
    los = ev_at[~new]
    on = f_onsets(phase[:, leg], on_f)
    vals = []
    for lo in los:
      k = on[(on <= lo + int(round(0.1 / (time[1] - time[0]))))]
      k = k[time[lo] - time[k] <= 0.15] if k.size else k
      vals.append(1e3 * (time[lo] - time[k[-1]]) if k.size else -99.0)
    out.append(np.array(vals))
  return out


def split_asym(rec, k: int, t_split: float) -> tuple[float, float]:
  """(early, late) split asymmetry e_t = DS_slow - DS_fast, s, of simulation k: the online
  estimate of the fast (right) leg's strides, first 5 and last 10 split strides (as
  ``gait.split_metrics``)."""
  one = {n: v[k] for n, v in rec.items()}
  s = gait.stride_parameters(one["td_t"], one["td_x"], one["td_x_other"], one["lo_t"],
                             one["lo_x"], one["ds"], one["e_t"], one["y"])
  fast = 1
  per = gait.stride_period(s["t_touchdown"][fast], s["t_liftoff"][fast], t_split, 1e9)
  e = s["e_t"][fast]
  e = e[np.isfinite(e) & (per == 1)]
  if e.size < gait.EARLY_STRIDES + gait.LATE_STRIDES:
    return math.nan, math.nan
  return float(np.mean(e[:gait.EARLY_STRIDES])), float(np.mean(e[-gait.LATE_STRIDES:]))


def metrics(a: dict, k: int) -> dict:
  """search_range's gait numbers of simulation ``k`` of the batch ``a``, with this search's
  flexion lead, split asymmetry and flicker count."""
  g = S.metrics(a, k)  # search_range's numbers (its lead assumes F onset 0: replaced below)
  t, c = a["time"][k], a["contact"][k] > 0.5
  m = t >= a["settle"]
  dt = float(t[1] - t[0])
  ld = lead_ms(t[m], c[m], a["phase"][k][m], float(a["f_on"][k]), max(1, int(round(0.01 / dt))))
  g["lead_min_ms"] = float(min((x.min() for x in ld if x.size), default=np.nan))
  g["lead_mean_ms"] = float(np.mean(np.concatenate(ld))) if sum(x.size for x in ld) else np.nan
  early, late = split_asym(a["rec"], k, a["t_split"])
  g["split_early_s"], g["split_late_s"] = early, late
  short, stances = gait.flickers(t, c, t_start=a["flicker_from"])
  g["flickers_total"] = int(short.sum())
  return g


def score(rows: dict, speeds, splits) -> tuple[float, dict]:
  sc, parts = S.score(rows, speeds)
  # the split asymmetry without cerebellum: constant over the split, growing with the ratio
  asym = []
  pen = 0.0
  for slow, fast in splits:
    g = rows[f"split_{slow:g}_{fast:g}"]
    # 1:1 stepping is what the experiment needs (search_range gives 10 for its loss: 40 more)
    pen += 40.0 * (abs(g["n_td"][0] - g["n_td"][1]) > 1)
    e0, e1 = g["split_early_s"], g["split_late_s"]
    if not (np.isfinite(e0) and np.isfinite(e1)) or e0 <= 0.005:
      pen += 20.0
      asym.append(math.nan)
      continue
    r = abs(e1 - e0) / abs(e0)
    pen += 20.0 * min((max(r - 0.10, 0.0) / 0.10) ** 2, 4.0)
    asym.append(e0)
  for a, b in zip(asym, asym[1:]):
    if not (np.isfinite(a) and np.isfinite(b)) or b - a < 0.004:
      pen += 8.0
  parts["split_asym"] = pen
  return sc + pen, parts


# --- the experiment screen ---------------------------------------------------------------

def screen(base: P.Params, cands: list[dict], names: list[str], a, log=print) -> dict:
  """The experiment's conditions for each candidate in one batch; claims per candidate."""
  from mjx_mouse import experiment as X, sweep as SW
  from mjx_mouse.analysis import claims as CL
  from mjx_mouse.analysis.cells import run_status
  from mjx_mouse.config.batch import BatchSpec, resolve_batch
  cfg = X.load_config(a.config)
  pr = cfg["protocol"]
  for k, v in (("t_split_s", a.t_split_exp), ("t_post_s", a.t_post_exp),
               ("duration_s", a.exp_duration)):
    if v is not None:
      pr[k] = v
  cfg = X.with_seeds(cfg, a.screen_seeds)
  with tempfile.TemporaryDirectory() as tmp:
    scfg = X.sweep_config(cfg, tmp)
  pl = SW.plan(scfg)
  cells = scfg.batch.cells()
  plist, labels = [], []
  for name, cand in zip(names, cands):  # the candidate's leaves as [fixed] values (as apply)
    fixed = {f"cpg.{k}": np.asarray(cand[k], float).tolist()
             for k in ("weights", "onset", "duration", "hip_threshold", "reset_window")}
    batch = BatchSpec(scfg.spec.with_fixed(**fixed, **{"cpg.stance_hold":
                                                       bool(cand["stance_hold"])}), scfg.axes)
    rows = resolve_batch(batch).params
    for i in range(batch.n_cells):
      plist.append(jax.tree.map(lambda x, i=i: x[i], rows))
      vals = batch.values(i)
      labels.append((name, float(vals["protocol.ratio"]), bool(vals["cerebellum.enabled"]),
                     int(vals["seed"])))
  hl, sim = pl["hindlimb"], pl["sim"]
  t0 = time.time()
  state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sim)))(P.stack(plist))
  jax.block_until_ready(state)
  wall = time.time() - t0
  log(f"screen: {len(cands)} candidates x {len(cells)} runs x {pr['duration_s']:g} s: "
      f"{wall:.0f} s on {jax.devices()[0]}")
  rec = jax.tree.map(np.asarray, state.recorder)
  finite = np.asarray(state.finite)
  runs = {n: [] for n in names}
  for i, (name, q, on, seed) in enumerate(labels):
    one = jax.tree.map(lambda x: x[i], rec)
    s = gait.recorder_strides(one, fast=int(np.asarray(plist[i].protocol.fast_side)))
    st = run_status(bool(finite[i]), one, pr["duration_s"])
    m = gait.split_metrics(s, 1, pr["t_split_s"], pr["t_post_s"],
                           e_max=float(plist[i].cerebellum.e_max))
    if st != "ok":
      m = {k: math.nan for k in m}
    # late-split y of the fast leg (learning's size): the recorder's y at late split strides
    runs[name].append({"ratio": q, "cerebellum": on, "seed": seed, **m, "status": st})
  out = {"protocol": pr, "seeds": a.screen_seeds, "wall_s": wall, "device": str(jax.devices()[0]),
         "config": str(a.config), "learning": dict(cfg["learning"]),
         "candidates": {}}
  for name in names:
    rows = runs[name]
    tests = CL.evaluate(rows)
    held = {f"{t['claim']}:{t.get('ratio', '')}": t["holds"] for t in tests if t["holds"] != ""}
    means = {}
    for q in (1.5, 1.7, 2.0):
      for on in (False, True):
        rr = [r for r in rows if abs(r["ratio"] - q) < 1e-6 and r["cerebellum"] == on]
        means[f"{q}_{'on' if on else 'off'}"] = {
            k: float(np.nanmean([r[k] for r in rr])) if rr else math.nan
            for k in ("early_split_asym_s", "late_split_asym_s", "strides_to_adapt",
                      "aftereffect_s", "late_split_stance_slow_s", "late_split_stance_fast_s")}
    bad = shared_check(means)
    out["candidates"][name] = {"means": means, "claims": held, "shared_check_failures": bad,
                               "tests": [{k: t.get(k) for k in ("claim", "ratio", "estimate", "p_value",
                                                                "holds")} for t in tests],
                               "n_claims_failed": sum(1 for k, v in held.items() if v is not True
                                                      and not k.startswith("fast_stance")),
                               "runs": rows}
    st = [means[f"{q}_on"]["strides_to_adapt"] for q in (1.5, 1.7, 2.0)]
    log(f"  {name}: strides {st}; without e0/e1 "
        + ", ".join(f"{1e3 * means[f'{q}_off']['early_split_asym_s']:.0f}/"
                    f"{1e3 * means[f'{q}_off']['late_split_asym_s']:.0f}" for q in (1.5, 1.7, 2.0))
        + "; ae " + ", ".join(f"{1e3 * means[f'{q}_on']['aftereffect_s']:.1f}" for q in (1.5, 1.7, 2.0))
        + f"; claims failed (not fast_stance) {out['candidates'][name]['n_claims_failed']}: "
        + ", ".join(k for k, v in held.items() if v is not True) + f"; shared {bad}", flush=True)
  rank = sorted(names, key=lambda n: (out["candidates"][n]["n_claims_failed"],
                                      len(out["candidates"][n]["shared_check_failures"])))
  out["ranking"] = rank
  log("screen ranking (claims failed, not fast_stance; shared-check failures): " + ", ".join(
      f"{n} ({out['candidates'][n]['n_claims_failed']}, "
      f"{len(out['candidates'][n]['shared_check_failures'])})" for n in rank), flush=True)
  return out


def shared_check(means: dict) -> list[str]:
  """shared/checks/experiment_summary.py on seed means keyed "RATIO_on" / "RATIO_off"."""
  rows = [{"ratio": q, "cerebellum": on, **means[f"{q}_{'on' if on else 'off'}"]}
          for q in (1.5, 1.7, 2.0) for on in (False, True)]
  return mean_checks(rows)[0]


# --- driver ---------------------------------------------------------------------------------

def run_search(a, base, names, log=print) -> dict:
  speeds = [float(v) for v in a.speeds.split(",")]
  splits = [tuple(float(x) for x in s.split(":")) for s in a.splits.split(",") if s]
  hl = model.load()
  conds = conditions(speeds, splits, a.t_split)
  cfg = R.SimConfig(duration=a.duration, record_every=max(1, int(round(1e-3 / hl.timestep))))
  run = jax.jit(jax.vmap(functools.partial(R.rollout, hl, cfg)))
  toe_geom = hl.mj_model.geom("toe_l").id
  consts = dict(settle=a.settle, flicker_from=max(0.5, a.t_split + 0.5 if splits else 0.5),
                radius=float(hl.mj_model.geom_size[toe_geom, 0]), t_split=a.t_split,
                joint_lo=np.asarray(hl.joint_range)[0, :, 0],
                joint_hi=np.asarray(hl.joint_range)[0, :, 1])
  rng = np.random.default_rng(a.seed)
  t_all = time.time()
  history, best, every = [], None, []
  for r_i, spec in enumerate(a.rounds.split(",")):
    n, ws, ts = spec.split(":")
    start = base if best is None else apply(base, best["candidate"])
    cands = sample(start, names, int(n), rng, float(ws), float(ts), a.p_hold, a.max_lead,
                   free_window=not a.fix_window)
    if a.probe and r_i == 0:
      cands = [cands[0]] + [probe(start, names, json.loads(pj), a.max_lead) for pj in a.probe]
    sims = [apply(start, c)._replace(protocol=pr) for c in cands for _, pr in conds]
    f_on = [float(c["onset"][0]) for c in cands for _ in conds]
    results = []
    t0 = time.time()
    n_real = len(sims)
    chunk = min(a.chunk, n_real)
    sims += sims[-1:] * (-n_real % chunk)
    f_on += f_on[-1:] * (-n_real % chunk)
    for s0 in range(0, len(sims), chunk):
      tc = time.time()
      st, tr = run(P.stack(sims[s0:s0 + chunk]))
      sims_batch = S.trace_batch(
          consts, st, tr, f_on=np.asarray(f_on[s0:s0 + chunk]),
          rec={n: np.asarray(getattr(st.recorder, n)) for n in
               ("td_t", "td_x", "td_x_other", "lo_t", "lo_x", "ds", "e_t", "y")})
      del tr
      t_sim = time.time() - tc
      results += S.map_batch(metrics, sims_batch, a.workers)
      log(f"round {r_i}: {min(s0 + chunk, n_real)}/{n_real} sims, sim {t_sim:.0f} s, "
          f"+analysis {time.time() - tc - t_sim:.0f} s", flush=True)
    results = results[:n_real]
    rows = []
    nc = len(conds)
    for i, c in enumerate(cands):
      by = {label: results[i * nc + j] for j, (label, _) in enumerate(conds)}
      sc, parts = score(by, speeds, splits)
      rows.append({"score": sc, "parts": parts, "round": r_i,
                   "candidate": {k: (np.asarray(v).tolist() if not isinstance(v, bool) else v)
                                 for k, v in c.items()},
                   "gaits": by, "gait_6": by.get("tied_6")})
    base_score = rows[0]["score"]
    rows.sort(key=lambda r: r["score"])
    every += rows
    if best is None or rows[0]["score"] < best["score"]:
      best = rows[0]
    history.append({"round": r_i, "n": int(n), "w_sigma": float(ws), "t_sigma": float(ts),
                    "start_score": base_score, "best_score": rows[0]["score"],
                    "wall_s": time.time() - t0, "rows": rows[:a.keep]})
    log(f"round {r_i}: start {base_score:.2f} -> best {rows[0]['score']:.2f} "
        f"({time.time() - t0:.0f} s)", flush=True)
    for r in rows[:3]:
      log(json.dumps({k: round(v, 2) for k, v in r["parts"].items()}), flush=True)
  return {"args": vars(a), "device": str(jax.devices()[0]), "wall_s": time.time() - t_all,
          "conditions": [label for label, _ in conds], "rows": [best], "rounds": history,
          "_every": every}


def base_cand_json(c: dict) -> dict:
  return {k: (np.asarray(v).tolist() if not isinstance(v, bool) else v) for k, v in c.items()}


def distinct_top(rows: list[dict], k: int) -> list[dict]:
  """The k best rows, skipping exact duplicates (the base repeats as candidate 0)."""
  seen, out = set(), []
  for r in sorted(rows, key=lambda r: r["score"]):
    key = json.dumps(r["candidate"], sort_keys=True)
    if key in seen:
      continue
    seen.add(key)
    out.append(r)
    if len(out) == k:
      break
  return out


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--rounds", default="8:0.3:0.15", help="N:W_SIGMA:T_SIGMA[,...]")
  ap.add_argument("--speeds", default="3,6,9,12,15")
  ap.add_argument("--splits", default="6:9,6:10.2,6:12", help="SLOW:FAST m/min, fast right")
  ap.add_argument("--duration", type=float, default=7.0)
  ap.add_argument("--settle", type=float, default=1.5)
  ap.add_argument("--t-split", type=float, default=1.0)
  ap.add_argument("--chunk", type=int, default=4096)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--controller", default=None)
  ap.add_argument("--set", action="append", default=[], help="NAME=JSON start overrides")
  ap.add_argument("--p-hold", type=float, default=0.0)
  ap.add_argument("--max-lead", type=float, default=0.6)
  ap.add_argument("--fix-window", action="store_true")
  ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
  ap.add_argument("--keep", type=int, default=40)
  ap.add_argument("--probe", action="append", default=[], help="JSON hand change (round 0)")
  ap.add_argument("--screen", type=int, default=0, help="experiment screen of the K best")
  ap.add_argument("--screen-split", type=int, default=0,
                  help="also screen the K best by the split-asymmetry part")
  ap.add_argument("--no-base", action="store_true", help="do not screen the start file")
  ap.add_argument("--screen-only", default=None, help="a result JSON: screen its --picks")
  ap.add_argument("--picks", nargs="*", default=[], help="ROUND:RANK or 'base'")
  ap.add_argument("--screen-seeds", type=int, default=1)
  ap.add_argument("--config", default=str(CONFIGS_DIR / "paper.toml"))
  ap.add_argument("--t-split-exp", type=float, default=None)
  ap.add_argument("--t-post-exp", type=float, default=None)
  ap.add_argument("--exp-duration", type=float, default=None)
  ap.add_argument("--out", default="runs/swing_search.json")
  a = ap.parse_args(argv)

  base, _ = P.default_params(controller_file=a.controller)
  for kv in a.set:
    name, val = kv.split("=", 1)
    base = P.replace(base, name, json.loads(val))
  _, mnames = muscles.load_params(model.MODELS_DIR / "muscles.toml")
  out_path = Path(a.out)
  out_path.parent.mkdir(parents=True, exist_ok=True)
  base_cand = sample(base, mnames, 1, None, 0, 0, 0, a.max_lead)[0]
  if a.screen_only:
    res = json.loads(Path(a.screen_only).read_text())
    names, cands = [], []
    for pick in a.picks:
      if pick == "base":
        names.append("base"); cands.append(base_cand); continue
      r, k = (int(x) for x in pick.split(":"))
      names.append(pick); cands.append(res["rounds"][r]["rows"][k]["candidate"])
    res["screen_" + str(a.screen_seeds)] = screen(base, cands, names, a)
    out_path.write_text(json.dumps(res, indent=1, default=float))
    return
  res = run_search(a, base, mnames)
  every = res.pop("_every")
  out_path.write_text(json.dumps(res, indent=1, default=float))
  if a.screen:
    # the K best by score and, for diversity, the --screen-split best by the split-asymmetry
    # part among the kept rows of every round (the base is screened as "base")
    base_key = json.dumps(base_cand_json(base_cand), sort_keys=True)
    kept = [(f"{h['round']}:{k}", r) for h in res["rounds"] for k, r in enumerate(h["rows"])]
    kept = [(n, r) for n, r in kept if json.dumps(r["candidate"], sort_keys=True) != base_key]
    by_score = sorted(kept, key=lambda x: x[1]["score"])
    by_split = sorted(kept, key=lambda x: x[1]["parts"]["split_asym"] + 0.2 * x[1]["score"])
    picks, seen = [], set()
    for lst, k in ((by_score, a.screen), (by_split, a.screen_split)):
      n_added = 0
      for n, r in lst:
        key = json.dumps(r["candidate"], sort_keys=True)
        if key in seen or n_added >= k:
          continue
        seen.add(key)
        picks.append((n, r))
        n_added += 1
    names = ([] if a.no_base else ["base"]) + [n for n, _ in picks]
    cands = ([] if a.no_base else [base_cand]) + [r["candidate"] for _, r in picks]
    res["screen_" + str(a.screen_seeds)] = screen(base, cands, names, a)
    out_path.write_text(json.dumps(res, indent=1, default=float))
  print(f"best score {res['rows'][0]['score']:.3f}; wrote {out_path}")


if __name__ == "__main__":
  main()
