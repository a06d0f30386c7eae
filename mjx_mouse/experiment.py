"""The paper's split-belt experiment: speed ratios x cerebellum on/off as one batched run.

``run_experiment(config)`` builds one ``Params`` per run (leading batch axis), runs them in a
single jitted, vmapped rollout, and turns each run's recorder buffers into per-stride Appendix A
parameters and a summary row. Config: ``sweeps/paper.toml`` (validated by ``load_config``).
"""

from __future__ import annotations

import csv
import functools
import math
import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.core import model, params as P, protocol, rollout as R

from mjx_mouse.analysis import gait
from mjx_mouse.config import bounds as B
from mjx_mouse.config.errors import ConfigError, UsageError  # noqa: F401 (experiment.ConfigError)
from mjx_mouse.paths import SWEEPS_DIR

LIMBS = ("slow", "fast")
PERIOD_NAMES = ("baseline", "early_split", "split", "late_split", "early_post", "post",
                "late_post")

PAPER_CONFIG = SWEEPS_DIR / "paper.toml"  # the six runs
PROTOCOL_SCHEMA = {"base_speed_m_per_min": float, "t_split_s": float, "t_post_s": float,
                   "duration_s": float, "fast_side": str}
_SCHEMA = {
    "protocol": PROTOCOL_SCHEMA,
    "runs": {"ratio": list, "cerebellum": list},
    "cerebellum": {"alpha": float, "y_max": float, "signed_ds": bool, "e_max": float},
    "controller": {"file": str},  # optional: a controller TOML instead of models/controller.toml
}


def _check(cond: bool, key: str, value, allowed: str):
  if not cond:
    raise ConfigError(f"{key} = {value!r}: {allowed}")


def read_toml(path: str | Path) -> tuple[dict, str]:
  """(parsed table, text) of a config file; ConfigError if missing or not TOML."""
  path = Path(path)
  _check(path.is_file(), "config", str(path), "no such file")
  text = path.read_text()
  try:
    return tomllib.loads(text), text
  except tomllib.TOMLDecodeError as e:
    raise ConfigError(f"config = {str(path)!r}: not valid TOML ({e})") from None


def check_tables(raw: dict, schema: dict, optional: set = frozenset()) -> None:
  """Known tables only; in each typed table known keys of the right type, finite floats, and
  every key present unless ``"table.key"`` is in ``optional``. A table typed None is free-form."""
  for table in raw:
    _check(table in schema, table, "[table]", f"unknown table; allowed: {sorted(schema)}")
  for table, keys in schema.items():
    if keys is None:
      continue
    got = raw.get(table, {})
    for k, v in got.items():
      _check(k in keys, f"{table}.{k}", v, f"unknown key; allowed: {sorted(keys)}")
      typ = keys[k]
      ok = (isinstance(v, typ) and (typ is bool or not isinstance(v, bool))) or (
          typ is float and isinstance(v, int) and not isinstance(v, bool))
      art = "an" if typ.__name__[0] in "aeiou" else "a"
      _check(ok, f"{table}.{k}", v, f"must be {art} {typ.__name__}")
      if typ is float:
        _check(math.isfinite(v), f"{table}.{k}", v, "must be finite")
    for k in keys:
      _check(k in got or f"{table}.{k}" in optional, f"{table}.{k}", None, "required")


def check_protocol(p: dict) -> None:
  """Bounds (:mod:`mjx_mouse.config.bounds`) and order of a ``[protocol]`` table."""
  B.check("belt_speed_m_per_min", p["base_speed_m_per_min"], "protocol.base_speed_m_per_min",
          ConfigError)
  B.check("duration_s", p["duration_s"], "protocol.duration_s", ConfigError)
  for k in ("t_split_s", "t_post_s"):
    B.check("time_s", p[k], f"protocol.{k}", ConfigError)
  _check(0 <= p["t_split_s"] < p["t_post_s"] <= p["duration_s"], "protocol.t_split_s / t_post_s",
         (p["t_split_s"], p["t_post_s"]), "need 0 <= t_split_s < t_post_s <= duration_s")
  _check(p["fast_side"] in ("left", "right"), "protocol.fast_side", p["fast_side"], "'left' or 'right'")


def resolve_controller(raw: dict, path: str | Path) -> None:
  """An optional ``[controller] file`` (e.g. the tuned.toml of `mjx-mouse tune`), relative to
  the config's directory, made absolute in place; ConfigError if it does not load."""
  if "controller" not in raw:
    return
  given = raw["controller"].get("file", "")
  f = Path(given)
  f = f if f.is_absolute() or f.is_file() else Path(path).parent / f
  _check(f.is_file(), "controller.file", given, "no such file")
  try:
    P.default_params(controller_file=f)
  except (ValueError, KeyError, TypeError) as e:
    raise ConfigError(f"controller.file = {given!r}: not a valid controller file ({e})") from None
  raw["controller"]["file"] = str(f)


def load_config(path: str | Path) -> dict:
  """Reads and validates an experiment TOML; raises ConfigError naming key, value, allowed."""
  raw, _ = read_toml(path)
  check_tables(raw, _SCHEMA, optional={"cerebellum.e_max", "controller.file"})  # no e_max: linear
  resolve_controller(raw, path)
  p, c, r = raw["protocol"], raw["cerebellum"], raw["runs"]
  check_protocol(p)
  B.check("alpha_rad_per_s", c["alpha"], "cerebellum.alpha", ConfigError)
  B.check("y_max_rad", c["y_max"], "cerebellum.y_max", ConfigError)
  if "e_max" in c:  # omitted: the paper's linear rule
    B.check("e_max_s", c["e_max"], "cerebellum.e_max", ConfigError)
  _check(len(r["ratio"]) > 0, "runs.ratio", r["ratio"], "must be a non-empty list")
  for q in r["ratio"]:
    B.check("speed_ratio", q, "runs.ratio", ConfigError)
  for b in r["cerebellum"]:
    _check(isinstance(b, bool), "runs.cerebellum", b, "each entry must be true or false")
  return raw


def build_runs(cfg: dict, base: P.Params) -> tuple[list[dict], P.Params]:
  """One run per (ratio, cerebellum); returns their labels and the stacked Params."""
  pr, cb = cfg["protocol"], cfg["cerebellum"]
  fast = 0 if pr["fast_side"] == "left" else 1
  labels, plist = [], []
  for q in cfg["runs"]["ratio"]:
    for on in cfg["runs"]["cerebellum"]:
      p = base._replace(
          protocol=protocol.split_belt(pr["base_speed_m_per_min"] * P.M_PER_MIN, q,
                                       pr["t_split_s"], pr["t_post_s"], fast),
          # the config sets the learning rule; anything else (y0) comes from the controller
          cerebellum=base.cerebellum._replace(alpha=jnp.float32(cb["alpha"]),
                                              enabled=jnp.asarray(on),
                                              y_max=jnp.float32(cb["y_max"]),
                                              signed=jnp.asarray(cb["signed_ds"]),
                                              e_max=jnp.float32(cb.get("e_max", math.inf))))
      labels.append({"ratio": float(q), "cerebellum": bool(on), "fast": fast})
      plist.append(p)
  return labels, P.stack(plist)


def period_labels(t_td: np.ndarray, t_lo: np.ndarray, t_split: float, t_post: float) -> np.ndarray:
  """Period name per stride (``gait.stride_period``); early/late = first 5 / last 10 strides.

  Strides straddling a speed change are labelled "transition"; labels are exclusive (in a
  period of fewer than 15 strides, late takes what early leaves).
  """
  per_idx = gait.stride_period(t_td, t_lo, t_split, t_post)
  per = np.where(np.isfinite(t_td), "transition", "").astype(object)
  per[per_idx == 0] = "baseline"
  for k, name in ((1, "split"), (2, "post")):
    idx = np.flatnonzero(per_idx == k)
    per[idx] = name
    per[idx[:gait.EARLY_STRIDES]] = f"early_{name}"
    late = idx[max(gait.EARLY_STRIDES, len(idx) - gait.LATE_STRIDES):]  # never overlaps early
    per[late] = f"late_{name}"
  return per


def run_experiment(cfg: dict, progress=print) -> dict:
  """Runs every run of ``cfg`` in one batch; returns labels, strides, summary rows, timing."""
  from mjx_mouse import sweep as S  # run_status (sweep imports this module)
  hl = model.load()
  base, sim = P.default_params(controller_file=cfg.get("controller", {}).get("file"))
  labels, batch = build_runs(cfg, base)
  pr = cfg["protocol"]
  sc = R.SimConfig.from_table(sim, duration=pr["duration_s"], record_every=0)
  progress(f"{len(labels)} runs x {pr['duration_s']:g} s in one batch "
           f"({sc.n_steps(hl.timestep)} steps each)")
  t0 = time.time()
  state, _ = jax.jit(jax.vmap(functools.partial(R.rollout, hl, sc)))(batch)
  jax.block_until_ready(state)
  wall = time.time() - t0
  rec = jax.tree.map(np.asarray, state.recorder)
  finite = np.asarray(state.finite)
  strides, rows = [], []
  for i, lab in enumerate(labels):
    one = jax.tree.map(lambda x: x[i], rec)
    s = gait.recorder_strides(one, fast=lab["fast"])
    s["period"] = np.stack([period_labels(s["t_touchdown"][j], s["t_liftoff"][j],
                                          pr["t_split_s"], pr["t_post_s"]) for j in range(2)])
    strides.append(s)
    m = gait.split_metrics(s, 1, pr["t_split_s"], pr["t_post_s"])
    status = S.run_status(bool(finite[i]), one, pr["duration_s"])
    rows.append({**{k: lab[k] for k in ("ratio", "cerebellum")}, **m, "status": status})
  progress(f"done in {wall:.1f} s")
  return {"labels": labels, "strides": strides, "summary": rows, "wall_s": wall,
          "config": cfg, "device": str(jax.devices()[0])}


SUMMARY_COLUMNS = ("ratio", "cerebellum", "early_split_asym_s", "late_split_asym_s",
                   "strides_to_adapt", "aftereffect_s", "strides_to_deadapt")


def write_results(result: dict, out: Path) -> dict[str, Path]:
  """Writes summary.csv, strides.csv (long format: one row per run, limb and stride) and
  run.json (config, device, wall time, summary rows); ``load_results`` reads them back."""
  import json
  out = Path(out)
  out.mkdir(parents=True, exist_ok=True)
  paths = {"summary": out / "summary.csv", "strides": out / "strides.csv", "run": out / "run.json"}
  paths["run"].write_text(json.dumps(
      {"config": result["config"], "device": result["device"], "wall_s": result["wall_s"],
       "summary": result["summary"]}, indent=1, default=str))
  extra = [k for k in result["summary"][0] if k not in SUMMARY_COLUMNS]
  with open(paths["summary"], "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(SUMMARY_COLUMNS) + extra)
    w.writeheader()
    for r in result["summary"]:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
  fields = ["ratio", "cerebellum", "limb", "stride", "period"] + list(gait.STRIDE_FIELDS)
  with open(paths["strides"], "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(fields)
    for lab, s in zip(result["labels"], result["strides"]):
      for j, limb in enumerate(LIMBS):
        for k in range(s["t_touchdown"].shape[1]):
          if not np.isfinite(s["t_touchdown"][j, k]):
            continue
          w.writerow([lab["ratio"], lab["cerebellum"], limb, k, s["period"][j, k]]
                     + [f"{s[n][j, k]:.6g}" for n in gait.STRIDE_FIELDS])
  return paths


def load_results(out: str | Path) -> dict:
  """Reads a directory written by ``write_results`` (or ``mjx-mouse experiment``) back into
  the dict of ``run_experiment`` (labels, strides as (2, K) arrays slow/fast, summary, config),
  so the figures can be redrawn without re-running."""
  import json
  out = Path(out)
  for name in ("run.json", "strides.csv"):
    if not (out / name).is_file():
      raise FileNotFoundError(f"{out / name}: missing; run `mjx-mouse experiment --out {out}`")
  run = json.loads((out / "run.json").read_text())
  fast = 0 if run["config"]["protocol"]["fast_side"] == "left" else 1
  labels = [{"ratio": float(r["ratio"]), "cerebellum": r["cerebellum"] in (True, "True"),
             "fast": fast} for r in run["summary"]]
  rows: dict[tuple, list] = {(lab["ratio"], lab["cerebellum"]): [] for lab in labels}
  with open(out / "strides.csv", newline="") as f:
    for r in csv.DictReader(f):
      rows[(float(r["ratio"]), r["cerebellum"] == "True")].append(r)
  strides = []
  for lab in labels:
    got = rows[(lab["ratio"], lab["cerebellum"])]
    k = 1 + max((int(r["stride"]) for r in got), default=-1)
    s = {n: np.full((2, k), np.nan) for n in gait.STRIDE_FIELDS}
    s["period"] = np.full((2, k), "", dtype=object)
    for r in got:
      j, i = LIMBS.index(r["limb"]), int(r["stride"])
      for n in gait.STRIDE_FIELDS:
        s[n][j, i] = float(r[n])
      s["period"][j, i] = r["period"]
    strides.append(s)
  return {"labels": labels, "strides": strides, "summary": run["summary"],
          "wall_s": run.get("wall_s"), "config": run["config"], "device": run.get("device")}


def format_summary(rows: list[dict]) -> str:
  head = (f"{'ratio':>5} {'cereb':>5} {'early split':>11} {'late split':>10} {'adapt':>6} "
          f"{'after-effect':>12} {'de-adapt':>8}  status")
  lines = [head, "-" * len(head)]
  for r in rows:
    lines.append(f"{r['ratio']:5.2f} {'on' if r['cerebellum'] else 'off':>5} "
                 f"{1000 * r['early_split_asym_s']:9.1f}ms {1000 * r['late_split_asym_s']:8.1f}ms "
                 f"{r['strides_to_adapt']:6.0f} {1000 * r['aftereffect_s']:10.1f}ms "
                 f"{r['strides_to_deadapt']:8.0f}  {r['status']}")
  lines.append("asymmetry e_t = DS_slow - DS_fast (mean over the period window); adapt/de-adapt:"
               f" strides until |e_t| <= {1000 * gait.ADAPT_TOL_S:g} ms for {gait.ADAPT_RUN} strides")
  return "\n".join(lines)
