"""Tables of the learning-rule evidence (docs/learning.md) from the sweep output files.

  python -m studies.learning_tables [--rules DIR] [--sensitivity DIR] [--out docs/learning]
                                   [--commit HASH]

- ``--rules``: a ``configs/learning_rules*.toml`` output (rule x ratio x seed): strides to adapt
  (and the other split metrics) per rule and ratio, mean with a 95 % bootstrap CI over seeds;
  the paper's claims per rule (``analysis/claims.py``, the rule against the ``off`` cells of the
  same seeds); the trend of strides to adapt with the ratio per rule.
- ``--sensitivity``: a ``configs/learning_sensitivity*.toml`` output (ratio x y0 x seed, learning
  off): e_t(d) per ratio with d = y_fast - y_slow, its zero crossing d*, the mean slope e_0 / d*,
  the local slope g* at d* and the linear rule's predicted strides to adapt.

Writes CSV files and ``tables.md`` (Markdown, each table headed by its source file, commit,
device and date) under ``--out``. ``--commit`` names the commit when the dataset's own
``git_commit`` is unknown (a device copy without .git).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from mjx_mouse import sweep as S
from mjx_mouse.analysis import claims as C, gait, stats
from mjx_mouse.analysis.cells import METRICS as CELL_METRICS
from mjx_mouse.paths import REPO

RULE = "cerebellum.rule"
RATIO = "protocol.ratio"
TOL_S = gait.ADAPT_TOL_S
METRICS = (("strides_to_adapt", "strides to adapt", 1.0, ""),
           ("early_split_asym_s", "early split e_t", 1e3, " ms"),
           ("late_split_asym_s", "late split e_t", 1e3, " ms"),
           ("aftereffect_s", "after-effect", 1e3, " ms"),
           ("tau_adapt_strides", "tau exp.", 1.0, ""),
           ("strides_to_deadapt", "strides to de-adapt", 1.0, ""))


def load(path: Path):
  """A sweep dataset: a sweep output (directory or dataset.nc), or a gzipped copy (.nc.gz, as
  kept in docs/learning/data/)."""
  path = Path(path)
  if path.name.endswith(".gz"):
    import gzip
    import shutil
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
      nc = Path(tmp) / "dataset.nc"
      with gzip.open(path, "rb") as src, open(nc, "wb") as dst:
        shutil.copyfileobj(src, dst)
      return S.load(nc)
  return S.load(path)


def provenance(ds, path: Path, commit: str | None) -> dict:
  a = ds.attrs
  c = a.get("git_commit", "unknown")
  return {"file": str(path), "commit": (commit if c in ("", "unknown") and commit else c)[:10],
          "device": a.get("device", "?"), "created": a.get("created", "?"),
          "wall_s": float(a.get("wall_s", float("nan"))), "jax": a.get("jax_version", "?")}


def _source(p: dict) -> str:
  return (f"Source: `{p['file']}`, commit `{p['commit']}`, device {p['device']}, jax {p['jax']}, "
          f"created {p['created']}, sweep wall time {p['wall_s']:.0f} s.")


def _ci(d: dict, scale: float = 1.0, unit: str = "") -> str:
  if not d["n"]:
    return "n/a (0)"
  f = lambda v: "-" if not math.isfinite(v) else f"{v * scale:.3g}"
  return f"{f(d['mean'])} [{f(d['ci_low'])}, {f(d['ci_high'])}]{unit} ({d['n']})"


def rule_tables(path: Path, commit: str | None) -> dict:
  ds = load(path)
  prov = provenance(ds, path, commit)
  rules = [str(r) for r in ds[RULE].values]
  ratios = [float(q) for q in ds[RATIO].values]
  seeds = [int(s) for s in ds["seed"].values]
  ok = ds["status"].values == 0
  rows, claim_rows = [], []
  for rule in rules:
    for q in ratios:
      cell = ds.sel({RULE: rule, RATIO: q})
      good = ok[rules.index(rule), ratios.index(q)]
      row = {"rule": rule, "ratio": q, "n_seeds": len(seeds), "n_ok": int(good.sum())}
      for m, *_ in METRICS:
        v = np.asarray(cell[m].values, float)[good]
        d = stats.describe(v)
        row.update({f"{m}_mean": d["mean"], f"{m}_ci_low": d["ci_low"],
                    f"{m}_ci_high": d["ci_high"], f"{m}_n": d["n"]})
      rows.append(row)
  # the paper's claims per rule, against the "off" cells of the same seeds
  if "off" in rules:
    for rule in rules:
      if rule == "off":
        continue
      runs = []
      for q in ratios:
        for j, seed in enumerate(seeds):
          for name, on in (("off", False), (rule, True)):
            c = ds.sel({RULE: name, RATIO: q, "seed": seed})
            r = {"ratio": q, "cerebellum": on, "seed": seed,
                 "status": "ok" if int(c["status"]) == 0 else "failed"}
            r.update({m: float(c[m]) for m in CELL_METRICS})
            runs.append(r)
      for t in C.evaluate(runs):
        if t["claim"] in ("falls_with_cerebellum", "aftereffect_opposite",
                          "fast_stance_changes_less", "adapt_grows_with_ratio"):
          claim_rows.append({"rule": rule, **t})
  return {"provenance": prov, "rows": rows, "claims": claim_rows, "rules": rules,
          "ratios": ratios, "seeds": seeds}


def sensitivity_tables(path: Path, commit: str | None, alpha: float = 0.6,
                       updates_per_stride: float = 2.0, e_max: float = 0.01) -> dict:
  """e_t(d) per ratio (mean over seeds), d* (linear interpolation of the first sign change of
  the mean), mean slope e_0 / d*, local slope g* (least squares over the points within 0.25 rad
  of d*), and the linear rule's predicted strides to adapt
  N = ln(tol / e_0) / ln(1 - 2 alpha g*) / updates_per_stride (the reference file §7); and the
  bounded rule's ramp d* / (2 alpha e_max) / updates_per_stride (its tail near d* left out)."""
  ds = load(path)
  prov = provenance(ds, path, commit)
  y0 = np.array(json.loads(ds["cerebellum.y0"].attrs["values"]), float)
  d = y0[:, 1] - y0[:, 0]
  order = np.argsort(d)
  d = d[order]
  e = np.asarray(ds["late_split_asym_s"].values, float)[:, order]  # ratio x d x seed
  ok = np.asarray(ds["status"].values)[:, order] == 0
  e = np.where(ok, e, np.nan)
  ratios = [float(q) for q in ds[RATIO].values]
  rows, curves = [], []
  for i, q in enumerate(ratios):
    m = np.nanmean(e[i], axis=-1)
    sd = np.nanstd(e[i], axis=-1, ddof=1) if e.shape[-1] > 1 else np.zeros_like(m)
    curves.append({"ratio": q, "d": d.tolist(), "e_mean": m.tolist(), "e_sd": sd.tolist()})
    e0 = float(np.interp(0.0, d, m))
    pos = d >= 0
    dd, mm = d[pos], m[pos]
    cross = np.flatnonzero((mm[:-1] > 0) & (mm[1:] <= 0))
    row = {"ratio": q, "e0_s": e0, "d_star_rad": float("nan"), "g_mean_s_per_rad": float("nan"),
           "g_local_s_per_rad": float("nan"), "n_linear_pred": float("nan"),
           "n_bounded_ramp": float("nan")}
    if cross.size and e0 > TOL_S:  # (tied belts: no error to learn)
      k = cross[0]
      ds_ = float(dd[k] + mm[k] * (dd[k + 1] - dd[k]) / (mm[k] - mm[k + 1]))
      near = np.abs(dd - ds_) <= 0.25
      g = -float(np.polyfit(dd[near], mm[near], 1)[0]) if near.sum() >= 2 else float("nan")
      lam = 1 - 2 * alpha * g
      n = (math.log(TOL_S / e0) / math.log(abs(lam)) / updates_per_stride
           if 0 < abs(lam) < 1 else float("nan"))
      row.update(d_star_rad=ds_, g_mean_s_per_rad=e0 / ds_, g_local_s_per_rad=g, n_linear_pred=n,
                 n_bounded_ramp=ds_ / (2 * alpha * e_max) / updates_per_stride)
    rows.append(row)
  return {"provenance": prov, "rows": rows, "curves": curves, "alpha": alpha,
          "updates_per_stride": updates_per_stride, "e_max": e_max}


def _write_csv(path: Path, rows: list[dict]) -> None:
  if not rows:
    return
  with open(path, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)


def markdown(rules: dict | None, sens: dict | None) -> str:
  out = []
  if sens:
    out += ["### Sensitivity of e_t to the cerebellar output, per ratio", "", _source(sens["provenance"]), "",
            f"Learning off, y held at (-d/2, +d/2) (slow, fast) from the start; e_t = mean of the last "
            f"10 split strides, mean over seeds. d* = zero crossing; mean slope e_0 / d*; local slope "
            f"g* at d*; predicted strides to adapt of the linear rule (alpha {sens['alpha']:g} rad/s, "
            f"{sens['updates_per_stride']:g} updates per stride, tolerance {TOL_S * 1e3:g} ms): "
            "ln(tol / e_0) / ln(1 - 2 alpha g*) / 2; of the bounded rule (e_max "
            f"{sens['e_max'] * 1e3:g} ms), the ramp alone: d* / (2 alpha e_max) / 2.", "",
            "| ratio | e_0 (ms) | d* (rad) | e_0 / d* (ms/rad) | g* (ms/rad) | 2 alpha g* | predicted strides to adapt, linear | ramp strides, bounded |",
            "|---|---|---|---|---|---|---|---|"]
    for r in sens["rows"]:
      f = lambda v, s=1.0, p=3: "-" if not math.isfinite(v) else f"{v * s:.{p}g}"
      out.append(f"| {r['ratio']:g} | {f(r['e0_s'], 1e3)} | {f(r['d_star_rad'])} | "
                 f"{f(r['g_mean_s_per_rad'], 1e3)} | {f(r['g_local_s_per_rad'], 1e3)} | "
                 f"{f(2 * sens['alpha'] * r['g_local_s_per_rad'])} | {f(r['n_linear_pred'])} | "
                 f"{f(r['n_bounded_ramp'])} |")
    out.append("")
  if rules:
    out += ["### Strides to adapt per rule and ratio", "", _source(rules["provenance"]), "",
            f"Mean [95 % bootstrap CI over seeds] (n seeds where defined) of {len(rules['seeds'])} "
            f"seeds; strides to adapt: split strides until |e_t| <= {TOL_S * 1e3:g} ms for "
            f"{gait.ADAPT_RUN} strides (n/a: never).", ""]
    by = {(r["rule"], r["ratio"]): r for r in rules["rows"]}
    for i, (m, label, scale, unit) in enumerate(METRICS):  # strides to adapt first, untitled
      out += ([] if i == 0 else [f"{label} per rule and ratio:", ""]) + [
          "| rule | " + " | ".join(f"{q:g}x" for q in rules["ratios"]) + " |",
          "|---|" + "---|" * len(rules["ratios"])]
      for rule in rules["rules"]:
        cells = [_ci({k: by[(rule, q)][f"{m}_{k}"] for k in ("mean", "ci_low", "ci_high", "n")},
                     scale, unit) for q in rules["ratios"]]
        out.append(f"| {rule} | " + " | ".join(cells) + " |")
      out.append("")
    if rules["claims"]:
      out += ["### The paper's claims per rule (against the `off` cells of the same seeds)", "",
              "estimate [95 % CI] (n), p one-sided (Holm over the claims of that rule); "
              "`adapt_grows_with_ratio`: Spearman rho with Page's L test.", "",
              "| rule | claim | ratio | estimate [95 % CI] (n) | p | p (Holm) | holds |",
              "|---|---|---|---|---|---|---|"]
      for t in rules["claims"]:
        sc, u = (1e3, " ms") if t["unit"] == "s" else (1.0, "")
        est = _ci({"mean": t["estimate"], "ci_low": t["ci_low"], "ci_high": t["ci_high"],
                   "n": t["n"]}, sc, u)
        q = t["ratio"] if isinstance(t["ratio"], str) else f"{t['ratio']:g}"
        out.append(f"| {t['rule']} | `{t['claim']}` | {q} | {est} | {t['p_value']:.3g} | "
                   f"{t['p_holm']:.3g} | {'yes' if t['holds'] is True else '**no**' if t['holds'] is False else '-'} |")
      out.append("")
  return "\n".join(out)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m studies.learning_tables",
                               description=__doc__.splitlines()[0])
  ap.add_argument("--rules", type=Path)
  ap.add_argument("--sensitivity", type=Path)
  ap.add_argument("--out", type=Path, default=REPO / "docs" / "learning")
  ap.add_argument("--commit")
  ap.add_argument("--doc", type=Path, help="also write this Markdown document (docs/learning.md)")
  a = ap.parse_args(argv)
  a.out.mkdir(parents=True, exist_ok=True)
  rules = rule_tables(a.rules, a.commit) if a.rules else None
  sens = sensitivity_tables(a.sensitivity, a.commit) if a.sensitivity else None
  if rules:
    _write_csv(a.out / "rules.csv", rules["rows"])
    _write_csv(a.out / "rule_claims.csv", rules["claims"])
  if sens:
    _write_csv(a.out / "sensitivity.csv", sens["rows"])
    (a.out / "sensitivity_curves.json").write_text(json.dumps(
        {"provenance": sens["provenance"], "curves": sens["curves"]}, indent=1))
  meta = {k: v["provenance"] for k, v in (("rules", rules), ("sensitivity", sens)) if v}
  (a.out / "tables_sources.json").write_text(json.dumps(meta, indent=1))
  (a.out / "tables.md").write_text(markdown(rules, sens) + "\n")
  print(f"wrote {a.out}/tables.md")
  if a.doc:
    a.doc.write_text(document(rules, sens, a.out))
    print(f"wrote {a.doc}")
  return 0



# --- docs/learning.md ------------------------------------------------------------------------

def _rel(p: Path) -> str:
  p = Path(p).resolve()
  return str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)


def _rules_file_table() -> str:
  from mjx_mouse.config import learning as L
  lines = ["| rule | keys (the others neutral) |", "|---|---|"]
  for name, keys in L.rules().items():
    kv = ", ".join(f"`{k} = {str(v).lower() if isinstance(v, bool) else v}`"
                   for k, v in keys.items()) or "(none: the paper's rule)"
    lines.append(f"| `{name}` | {kv} |")
  return "\n".join(lines)


def _cell(rules: dict, rule: str, q: float, m: str = "strides_to_adapt", scale=1.0, unit=""):
  r = {(x["rule"], x["ratio"]): x for x in rules["rows"]}[(rule, q)]
  return _ci({"mean": r[f"{m}_mean"], "ci_low": r[f"{m}_ci_low"], "ci_high": r[f"{m}_ci_high"],
              "n": r[f"{m}_n"]}, scale, unit)


def _claim(rules: dict, rule: str, claim: str, ratio=None) -> dict | None:
  for t in rules["claims"]:
    if t["rule"] == rule and t["claim"] == claim and (ratio is None or (
        not isinstance(t["ratio"], str) and abs(float(t["ratio"]) - ratio) < 1e-9)):
      return t
  return None


PAPER_STRIDES = {1.5: 30, 1.7: 40, 2.0: 50}  # Jensen et al. 2020 (reference file §4)


def _default_section(rules: dict) -> list[str]:
  qs = [q for q in PAPER_STRIDES if q in rules["ratios"]]
  out = ["## Choosing the default rule", "",
         f"Summary of `{rules['provenance']['file']}` (above): strides to adapt at the paper's "
         "ratios (paper: about " + " / ".join(str(PAPER_STRIDES[q]) for q in qs) + "), their "
         "trend over all ratios (Spearman rho with its bootstrap CI over seeds, Page's L test), "
         "the late-split error at 2.0x, the after-effect at 1.5x, and claim 4 at 1.5x and 2.0x "
         "(|d slow| - |d fast| of the late-split stance, ms; holds = p < 0.05).", "",
         "| rule | " + " | ".join(f"strides at {q:g}x" for q in qs) +
         " | rho (ratio) [CI] | Page p | late split e_t at 2x | after-effect at 1.5x | claim 4 at 1.5x | claim 4 at 2x |",
         "|---|" + "---|" * (len(qs) + 6)]
  for rule in rules["rules"]:
    if rule == "off":
      continue
    t = _claim(rules, rule, "adapt_grows_with_ratio")
    rho = (f"{t['estimate']:.2f} [{t['ci_low']:.2f}, {t['ci_high']:.2f}]" if t else "-")
    page = f"{t['p_value']:.2g}" if t else "-"
    c4 = []
    for q in (1.5, 2.0):
      c = _claim(rules, rule, "fast_stance_changes_less", q)
      c4.append("-" if c is None else f"{c['estimate'] * 1e3:+.1f} ({'holds' if c['holds'] is True else 'fails'})")
    out.append(f"| {rule} | " + " | ".join(_cell(rules, rule, q) for q in qs) + f" | {rho} | {page} | "
               f"{_cell(rules, rule, 2.0, 'late_split_asym_s', 1e3, ' ms')} | "
               f"{_cell(rules, rule, 1.5, 'aftereffect_s', 1e3, ' ms')} | {c4[0]} | {c4[1]} |")
  out.append("")
  return out + _default_text(rules)


def _mean(rules, rule, q, m="strides_to_adapt"):
  r = {(x["rule"], x["ratio"]): x for x in rules["rows"]}[(rule, q)]
  return r[f"{m}_mean"]


def _default_text(rules: dict) -> list[str]:
  """The decision in words, with the numbers it rests on (read from the rules sweep)."""
  need = {"linear", "bounded"}
  if not need <= set(rules["rules"]) or not {1.5, 2.0} <= set(rules["ratios"]):
    return []
  lin = [_mean(rules, "linear", q) for q in (1.5, 2.0)]
  bnd = [_mean(rules, "bounded", q) for q in (1.5, 2.0)]
  scaled = 30 * lin[1] / lin[0]
  return [
      "**Default: the bounded rule stays** (`e_max = 10 ms` in `models/controller.toml` and "
      "`configs/paper.toml`, alpha 0.6 rad/s). Why, from the tables above:", "",
      f"- It is the only rule whose strides to adapt have the paper's size at all three ratios "
      f"({bnd[0]:.3g} at 1.5x and {bnd[1]:.3g} at 2.0x against about 30 and 50) and the most "
      "regular trend with the ratio. The mechanism is measured: while |e_t| >> e_max each DS "
      "end moves y by alpha e_max, so the strides are set by how far y must move (d*, which "
      "grows nearly linearly with the ratio; the ramp column of the sensitivity table "
      "predicts them before the tail near d*). It holds \"by construction\" only in this "
      "sense: the strides measure the output the body needs, not the error.",
      f"- The paper's linear rule does adapt in more strides at higher ratios here (Page's "
      f"test above), but by {100 * (lin[1] / lin[0] - 1):.0f} % from 1.5x to 2.0x against the "
      f"paper's 67 %, and {lin[0]:.3g} strides at 1.5x with alpha 0.6. Its strides are "
      "ln(e_0 / tol) / ln(1 - 2 alpha g*) / 2: e_0 grows by a factor under 2 over the ratio "
      "range and g* shows no trend (sensitivity table), so a smaller alpha slows every ratio "
      "alike; with strides "
      f"proportional to 1 / alpha (small 2 alpha g*), a linear rule slowed to 30 strides at "
      f"1.5x would need about {scaled:.0f} at 2.0x (an estimate from the two measured means, "
      "not a run).",
      "- The variants within the paper's text do not change this: the normalised error and one "
      "update per stride (at twice alpha: the same gain per stride) behave like the linear rule; moving "
      "only the flexion duration does not finish adapting at 2.0x within the split; moving "
      "only the E1 onset adapts in fewer strides at higher ratios (rho < 0) and leaves almost "
      "no after-effect.",
      "- Retention and the two-rate model give partial adaptation (late-split error above) by "
      "design; they are the rules for fitting slower, animal-like curves (next sections), not "
      "a replacement of the paper's fast adaptation.",
      "- Claim 4 at 2.0x fails for every rule that adapts fully, the bounded one included; the "
      "reason is in the gait without the cerebellum (next section), not in the rule.", ""]


def _claim4_by_rule(rules: dict | None) -> str:
  """Which rules pass claim 4 at 2.0x in the rules sweep, with their late-split e_t."""
  if not rules:
    return "the rules sweep was not given"
  held, failed = [], []
  for rule in rules["rules"]:
    t = _claim(rules, rule, "fast_stance_changes_less", 2.0)
    if t is None:
      continue
    late = _cell(rules, rule, 2.0, "late_split_asym_s", 1e3, " ms")
    (held if t["holds"] is True else failed).append(f"`{rule}` (late split e_t {late})")
  return (f"in `{rules['provenance']['file']}` claim 4 holds at 2.0x for "
          f"{', '.join(held) or 'no rule'} and fails for {', '.join(failed) or 'no rule'}")


def document(rules: dict | None, sens: dict | None, docs: Path) -> str:
  """The whole of docs/learning.md, from the tables and the committed result files under
  ``docs`` (fits.json, fit_check.json, claim4.json)."""
  cmd = " ".join(["python -m studies.learning_tables"] + sys.argv[1:])
  out = ["# Learning rules: the paper's rule, retention, two-rate learning, fitted to data", "",
         "<!-- generated by studies/learning_tables from output files; do not edit by hand -->", "",
         f"Generated by `{cmd}` on {time.strftime('%Y-%m-%d %H:%M %z')}. Every number below is "
         "read from the output file named with its table (commit and machine there). The sweep "
         "outputs are kept gzipped in `docs/learning/data/`; the whole page regenerates from them "
         "with `python -m studies.learning_fits fit --curves docs/learning/sensitivity_curves.json`, "
         "`python -m studies.learning_fits check --human docs/learning/data/learning_fit_human.nc.gz "
         "--mouse docs/learning/data/learning_fit_mouse.nc.gz`, the command above, and the "
         "notebook `notebooks/04_learning_fits.ipynb` with `MJX_MOUSE_NB_OUT=docs/learning` for "
         "the figures.", "",
         "## The rules", "",
         "One graph (`mjx_mouse/core/cerebellum.py`) with batchable parameters, so that every rule "
         "runs in the same compiled batch (a sweep axis `cerebellum.rule`); each neutral value "
         "gives the paper's rule back exactly (`tests/test_learning_rules.py`; short runs equal "
         "main f4bfaf4 value by value, and a sweep of the default rule on the issue-16 engine "
         "equals main 1ceaca1's in every event and metric, y to 2 float32 ulps, "
         "`tests/test_long_protocols.py`):", "",
         "1. teaching signal e = e_t, or e_t t_ref / T with `normalise` (T the mean of both legs' "
         "latest stride periods: DS as a fraction of the stride, in seconds at the reference "
         "period t_ref), then e_max tanh(e / e_max) with a finite `e_max`;",
         "2. y = y0 + x_1 + x_2 per leg, x_k <- a_k x_k -/+ b_k e (slow -, fast +): b_1 = `alpha`, "
         "a_1 = `retention`, b_2 = `alpha_slow`, a_2 = `retention_slow` (retention: a_1 < 1; "
         "two-rate: both processes);",
         "3. at every DS end, or with `once_per_stride` only at the end of the fast leg's DS;",
         "4. the flexion duration moves by `split_flexion` y, the E1 onset by `split_e1` y.", "",
         "Named rules (`models/learning_rules.toml`; select with `rule = \"NAME\"` in "
         "`[learning]` of a run spec or a config, or "
         "`\"cerebellum.rule\"` in a sweep's `[fixed]` / `[axes]`):", "", _rules_file_table(), ""]
  if sens:
    rows = [r for r in sens["rows"] if math.isfinite(r["d_star_rad"])]
    lo, hi = rows[0], rows[-1]
    out += ["## How the strides to adapt depend on the ratio: the linear and the bounded rule", "",
            markdown(None, sens), "",
            "Each update of the linear rule moves d = y_fast - y_slow by 2 alpha e(d). Near a "
            "linear e(d) = g (d* - d) the error falls by the factor 1 - 2 alpha g per update, so "
            "the strides to adapt are ln(tol / e_0) / ln(1 - 2 alpha g) / 2 (reference file §7): "
            "they depend on the ratio only through the logarithm of the initial error and "
            f"through g. From {lo['ratio']:g}x to {hi['ratio']:g}x the initial error e_0 grows "
            f"from {lo['e0_s'] * 1e3:.3g} to {hi['e0_s'] * 1e3:.3g} ms (ln(e_0 / tol) from "
            f"{math.log(lo['e0_s'] / TOL_S):.2f} to {math.log(hi['e0_s'] / TOL_S):.2f}), while "
            f"the output the body needs, d*, grows from {lo['d_star_rad']:.3g} to "
            f"{hi['d_star_rad']:.3g} rad, and the local slope g* stays within "
            f"{min(r['g_local_s_per_rad'] for r in rows) * 1e3:.3g}-"
            f"{max(r['g_local_s_per_rad'] for r in rows) * 1e3:.3g} ms/rad. The linear rule's "
            "strides to adapt therefore change little with the ratio (predicted column), "
            "whereas a rule whose update per DS end is bounded (e_max tanh) needs about "
            "d* / (2 alpha e_max) updates while |e| >> e_max: its strides to adapt grow with "
            "d*, i.e. nearly linearly with the ratio. The measured e(d) is not linear at the "
            "high ratios (flat for small d at 2x, then steep near d*: the gait changes from "
            "period-2 to 1:1 resets, see claim 4), which the prediction with g* ignores; the "
            "measured strides per rule follow in the next section.", ""]
  if rules:
    out += ["## Strides to adapt per rule and ratio", "", markdown(rules, None), ""]
    out += _default_section(rules)
  c4 = docs / "claim4.json"
  if c4.is_file():
    r = json.loads(c4.read_text())
    out += ["## Claim 4 at 2.0x: the fast leg's stance", "",
            f"Source: `{_rel(c4)}` (`studies/claim4_resets`), commit "
            f"`{r['commit'][:10]}`, {r['machine']['backend']} on {r['machine']['host']} "
            f"({r['machine']['cpus']} CPUs), created {r['created']}. Learning off, y held at "
            f"d = 0 and at d* (the adapted output), seeds {r['seeds']}, the last {r['window_s']:g} "
            f"s of a {r['duration_s']:g} s run; reset window [{r['reset_window_rad'][0]:g}, "
            f"{r['reset_window_rad'][1]:.4g}) rad, hip threshold {r['hip_threshold_rad']:.4g} rad.",
            "", "| ratio | d (rad) | seed | leg | stance (ms) | swing (ms) | stride (ms) | resets / stride | "
            "phase at reset (rad) | hip crossings before the window |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
      for limb in ("slow", "fast"):
        v = row[limb]
        f = lambda x, s=1.0: "-" if not math.isfinite(x) else f"{x * s:.3g}"
        out.append(f"| {row['ratio']:g} | {row['d_rad']:g} | {row['seed']} | {limb} | "
                   f"{f(v['stance_s'], 1e3)} | {f(v['swing_s'], 1e3)} | {f(v['stride_s'], 1e3)} | "
                   f"{f(v['resets_per_stride'])} | {f(v['phase_at_reset_rad'])} | "
                   f"{f(v['crossing_before_window'])} |")
    out.append("")
    by = {}
    for row in r["rows"]:
      by.setdefault((row["ratio"], row["d_rad"] > 0), []).append(row)
    mean = lambda rows, limb, k: float(np.mean([x[limb][k] for x in rows]))
    if (2.0, False) in by and (2.0, True) in by and (1.5, False) in by and (1.5, True) in by:
      z, a = by[(2.0, False)], by[(2.0, True)]
      z15, a15 = by[(1.5, False)], by[(1.5, True)]
      dd = lambda x, y, limb, k: 1e3 * (mean(y, limb, k) - mean(x, limb, k))
      spread = max(1e3 * (max(x[limb][k] for x in rows) - min(x[limb][k] for x in rows))
                   for rows in by.values() for limb in ("slow", "fast")
                   for k in ("stance_s", "swing_s", "stride_s"))
      c15 = abs(dd(z15, a15, 'slow', 'stance_s')) > abs(dd(z15, a15, 'fast', 'stance_s'))
      out += [
          f"What the table shows (means over the seeds, which differ by at most {spread:.1f} ms "
          "in any stance, swing or stride time): at "
          f"1.5x the adapted output lengthens the slow leg's stance by "
          f"{dd(z15, a15, 'slow', 'stance_s'):+.1f} ms and changes the fast leg's by "
          f"{dd(z15, a15, 'fast', 'stance_s'):+.1f} ms (the stride by "
          f"{dd(z15, a15, 'fast', 'stride_s'):+.1f} ms): |d slow| {'>' if c15 else '<='} "
          f"|d fast|, claim 4 {'holds' if c15 else 'fails'} there. At 2.0x without "
          f"learning the fast leg's hip crosses the reset threshold before the reset window "
          f"opens ({r['reset_window_rad'][0]:g} rad) in "
          f"{100 * mean(z, 'fast', 'crossing_before_window'):.0f} % of its cycles (at phase "
          f"{mean(z, 'fast', 'phase_at_hip_crossing_rad'):.2f} rad on average); the reset is "
          "edge-triggered, so those cycles run to 2 pi without a reset and both legs reset only "
          f"{mean(z, 'fast', 'resets_per_stride'):.2f} times per stride: a period-2 gait with a "
          f"long mean stride ({1e3 * mean(z, 'fast', 'stride_s'):.0f} ms). The fast leg is at "
          "its reset limit there. The adapted output (longer fast flexion, later E1) moves the "
          f"fast leg's hip crossing to {mean(a, 'fast', 'phase_at_hip_crossing_rad'):.2f} rad, "
          f"inside the window: every cycle resets "
          f"({mean(a, 'fast', 'resets_per_stride'):.2f} per stride), the stride shortens by "
          f"{-dd(z, a, 'fast', 'stride_s'):.1f} ms, and the fast leg's stance, whose swing is "
          f"held long by y_fast, absorbs it ({dd(z, a, 'fast', 'stance_s'):+.1f} ms) while the "
          f"slow leg's stance changes by {dd(z, a, 'slow', 'stance_s'):+.1f} ms. So at 2.0x "
          "claim 4 compares a 1:1 adapted gait with a period-2 gait without the cerebellum: "
          "the fast stance change is the removal of the missed resets, not a property of the "
          f"learning rule ({_claim4_by_rule(rules)}). A fix belongs to the "
          "controller (the reset window's lower edge, or a level-triggered reset, "
          "`stance_hold`), outside the learning rules (the gait's own files).", ""]
  out += _fits_section(docs)
  out += _long_section(docs)
  out += WHERE
  return "\n".join(out) + "\n"


def _long_section(docs: Path) -> list[str]:
  cp = docs / "fit_check.json"
  if not cp.is_file():
    return []
  check = json.loads(cp.read_text())
  long = {k: v for k, v in check.items() if k.startswith("mouse.")}
  if not long:
    return []
  out = ["## Long protocols", "",
         "The recorder's stride buffers are a ring; with `[sim] segment_s` > 0 the scan runs in "
         "segments and the host copies the strides out between them (`engine.driver.Driver`: "
         "`runner` for one run, the sweep's chunks), so the "
         "device holds `stream_strides` slots per leg whatever the protocol's length, and up to "
         "`max_strides` per leg are kept on the host. Tests (`tests/test_long_protocols.py`): "
         "a streamed run, and a streamed sweep, equal one scan value by value (ring reused "
         "several times); 4500 "
         "strides per leg pass through a 64-slot ring; the device state and the compiled "
         "segment's memory are the same for 512 or 8192 host strides and 3 s or 900 s; short "
         "runs equal main (f4bfaf4) value by value.", "",
         "The 10-minute split (`configs/learning_fit_mouse.toml`: 10 s tied, 600 s at 2.0x, 180 s "
         "tied; segments of 20 s, a 256-stride ring, 4096 strides per leg on the host):", "",
         "| rule | status of the cells | strides (split, post) per seed | host strides per leg |",
         "|---|---|---|---|"]
  for k, v in long.items():
    out.append(f"| {k.split('.', 1)[1]} | {v['provenance']['status']} | "
               f"{v['strides_split_post']} | {v['max_strides']} |")
  out.append("")
  return out


WHERE = [
    "## Where it ran", "",
    "Everything above ran on the 2-core CPU machine (shared, so wall times are long). The GPU "
    "version of the rules sweep, `configs/learning_rules.toml` (9 rules x 7 ratios x 6 seeds, "
    "40 s protocol) with the dense sensitivity grid `configs/learning_sensitivity_gpu.toml`, is "
    "one device call (`benchmarks/gpu_run.sh learning`); it did not run: the one call made "
    "(H100, session 4) lost its machine before finishing, after about 350 s of device time, and "
    "in session 5 no device machine came. The CPU variant `configs/learning_rules_short.toml` has the same rules "
    "and ratios with 5 seeds and a 22 s split. A sweep's dataset records the commit at its "
    "assembly (the end of the run; on the issue-16 engine, at the creation of its store); "
    "between the start and the end of every run here "
    "`mjx_mouse/` did not change and `models/` only gained the fitted rules' entries of "
    "`learning_rules.toml` (`git diff` of those paths).", "",
    "Engines: the rules sweep (`learning_rules_short`) was run again with the merged engine "
    "onto main's issue-16 sweep engine (Zarr store, 4000-step segments; the commit in its "
    "source line); against its first run on the pre-issue-16 engine (commit `ad5b198e42`, the "
    "same single batch of 315 cells) every event of 314 of the 315 cells is the same, y within "
    "5e-7 rad (float32 rounding of another compiled graph), and one cell (`e1_only`, 1.4x, seed "
    "1) has other events in its late split and post period; of the tables only `e1_only` at "
    "1.4x moved, inside the seeds' CIs, no claim changed. The sensitivity grid, the fits' "
    "checks and claim 4 are the branch's runs on the pre-issue-16 engine (commits in their "
    "source lines).", ""]


def _fits_section(docs: Path) -> list[str]:
  fp, cp = docs / "fits.json", docs / "fit_check.json"
  if not fp.is_file():
    return []
  f = json.loads(fp.read_text())
  check = json.loads(cp.read_text()) if cp.is_file() else {}
  s = f["sensitivity"]
  out = ["## Fits to the human two-rate curve and to a mouse-like DS adaptation", "",
         f"Source: `{_rel(fp)}` (`studies/learning_fits fit`), created "
         f"{f['created']}, plant e(d) from `{s['file']}` (commit `{s['commit']}`, device "
         f"{s['device']}); targets `{f['targets_file']}`. Grid over the rule's parameters, then "
         "least squares from the best grid point, on the surrogate loop (e = e(d) of the body "
         "at the target's ratio during the split, at tied belts in the washout; one update per "
         "stride). RMS error over the split and washout strides in units of the first split "
         "error e_0.", "",
         "| target | rule | ratio | grid points | RMS grid | RMS fitted | parameters | "
         "RMS full simulation, mean [95 % CI] (seeds) |", "|---|---|---|---|---|---|---|---|"]
  for key, x in f["fits"].items():
    full = [v for k, v in check.items() if k.startswith(x["target"] + ".") and x["kind"] in k]
    fr = _ci(full[0]["rms"]) if full else "not run"
    pars = ", ".join(f"{k} = {v:.4g}" for k, v in x["params"].items())
    out.append(f"| {x['target']} | {x['kind']} | {x['ratio']:g} | {x['grid_size']} | "
               f"{x['grid_rms']:.4f} | {x['rms']:.4f} | {pars} | {fr} |")
  out.append("")
  fits = f["fits"]
  if {"human_two_rate", "human_retention", "mouse_two_rate", "mouse_retention"} <= set(fits):
    w = lambda k, i=0: fits[k]["curve"][fits[k]["n_split"] + i]
    wt = lambda k, i=0: fits[k]["target_curve"][fits[k]["n_split"] + i]
    end = lambda k, c="curve": fits[k][c][fits[k]["n_split"] - 1]
    out += [
        f"Human curve: the two-rate rule fits it (RMS {fits['human_two_rate']['rms']:.3f} e_0 on "
        f"the surrogate); a one-state rule with retention cannot give the fast-then-slow shape "
        f"(RMS {fits['human_retention']['rms']:.3f}: it settles at "
        f"{end('human_retention'):.2f} e_0 within tens of strides where the reference still falls "
        f"to {end('human_retention', 'target_curve'):.2f}, and its washout error vanishes within "
        "tens of strides). Both fitted rules overshoot the first washout error "
        f"({w('human_two_rate'):.2f} and {w('human_retention'):.2f} against "
        f"{wt('human_two_rate'):.2f}): the body's error is more sensitive to y on tied belts than "
        "at 2.0x near d = 0 (sensitivity table: e(d) is flat for small d at 2x).", "",
        f"Mouse-like curve: the one-state rule with retention comes close in the split "
        f"(ends at {end('mouse_retention'):.2f} e_0, target {end('mouse_retention', 'target_curve'):.2f}) "
        f"but not the partial after-effect: its first washout error is {w('mouse_retention'):.2f} "
        f"e_0 against {wt('mouse_retention'):.2f}, for the same reason. The two-rate fit solves "
        "this with a fast process that forgets within a stride or two "
        f"(a_fast = {fits['mouse_two_rate']['params']['a_fast']:.2f}: a proportional term that "
        f"adds to d only while the error lasts) and a slow one "
        f"(a_slow = {fits['mouse_two_rate']['params']['a_slow']:.4f}): first washout error "
        f"{w('mouse_two_rate'):.2f}, then {w('mouse_two_rate', 1):.2f} one stride later. The "
        "full simulations follow the surrogate (figures), apart from a stride-to-stride zig-zag "
        "early in the split of the one-state mouse fit at 2.0x, where y is still small and the "
        "gait is period-2 (claim-4 section), and brief oscillations early in the split of the "
        "two-rate human fit; the RMS errors of the full simulations are in the table.", ""]
  for target in ("human", "mouse"):
    png = docs / "learning_fits" / f"fit_{target}.png"
    if png.is_file():
      out += [f"![{target}: reference, surrogate fits and full simulations (mean, 95 % band over "
              f"seeds)](learning/learning_fits/{png.name})", ""]
  if check:
    out += ["Figures: `notebooks/04_learning_fits.ipynb` run with "
            "`MJX_MOUSE_NB_OUT=docs/learning` (it reads only the files named here).", "",
            "Full simulations (`studies/learning_fits check`, `docs/learning/fit_check.json`, "
            "per-seed curves in `docs/learning/fit_runs.npz`; figure: "
            "`notebooks/04_learning_fits.ipynb`):", "",
            "| run | file | commit | device | created | sweep wall (s) | status | strides (split, post) per seed | max strides |",
            "|---|---|---|---|---|---|---|---|---|"]
    for k, v in check.items():
      p = v["provenance"]
      out.append(f"| {k} | `{p['file']}` | `{p['commit']}` | {p['device']} | {p['created']} | "
                 f"{p['wall_s']:.0f} | {p['status']} | {v['strides_split_post']} | "
                 f"{v['max_strides']} |")
    out.append("")
  return out


if __name__ == "__main__":
  sys.exit(main())
