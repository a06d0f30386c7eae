"""Tables of the learning-rule evidence (docs/learning.md) from the sweep output files.

  python sweeps/learning_tables.py [--rules DIR] [--sensitivity DIR] [--out docs/learning]
                                   [--commit HASH]

- ``--rules``: a ``sweeps/learning_rules*.toml`` output (rule x ratio x seed): strides to adapt
  (and the other split metrics) per rule and ratio, mean with a 95 % bootstrap CI over seeds;
  the paper's claims per rule (``analysis/claims.py``, the rule against the ``off`` cells of the
  same seeds); the trend of strides to adapt with the ratio per rule.
- ``--sensitivity``: a ``sweeps/learning_sensitivity*.toml`` output (ratio x y0 x seed, learning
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
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from mjx_mouse import sweep as S  # noqa: E402
from mjx_mouse.analysis import claims as C, gait, stats  # noqa: E402

RULE = "cerebellum.rule"
RATIO = "protocol.ratio"
TOL_S = gait.ADAPT_TOL_S
METRICS = (("strides_to_adapt", "strides to adapt", 1.0, ""),
           ("early_split_asym_s", "early split e_t", 1e3, " ms"),
           ("late_split_asym_s", "late split e_t", 1e3, " ms"),
           ("aftereffect_s", "after-effect", 1e3, " ms"),
           ("tau_adapt_strides", "tau exp.", 1.0, ""),
           ("strides_to_deadapt", "strides to de-adapt", 1.0, ""))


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
  ds = S.load(path)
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
            r.update({m: float(c[m]) for m in S.METRICS})
            runs.append(r)
      for t in C.evaluate(runs):
        if t["claim"] in ("falls_with_cerebellum", "aftereffect_opposite",
                          "fast_stance_changes_less", "adapt_grows_with_ratio"):
          claim_rows.append({"rule": rule, **t})
  return {"provenance": prov, "rows": rows, "claims": claim_rows, "rules": rules,
          "ratios": ratios, "seeds": seeds}


def sensitivity_tables(path: Path, commit: str | None, alpha: float = 0.6,
                       updates_per_stride: float = 2.0) -> dict:
  """e_t(d) per ratio (mean over seeds), d* (linear interpolation of the first sign change of
  the mean), mean slope e_0 / d*, local slope g* (least squares over the points within 0.25 rad
  of d*), and the linear rule's predicted strides to adapt
  N = ln(tol / e_0) / ln(1 - 2 alpha g*) / updates_per_stride (the reference file §7)."""
  ds = S.load(path)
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
           "g_local_s_per_rad": float("nan"), "n_linear_pred": float("nan")}
    if cross.size and e0 > TOL_S:  # (tied belts: no error to learn)
      k = cross[0]
      ds_ = float(dd[k] + mm[k] * (dd[k + 1] - dd[k]) / (mm[k] - mm[k + 1]))
      near = np.abs(dd - ds_) <= 0.25
      g = -float(np.polyfit(dd[near], mm[near], 1)[0]) if near.sum() >= 2 else float("nan")
      lam = 1 - 2 * alpha * g
      n = (math.log(TOL_S / e0) / math.log(abs(lam)) / updates_per_stride
           if 0 < abs(lam) < 1 else float("nan"))
      row.update(d_star_rad=ds_, g_mean_s_per_rad=e0 / ds_, g_local_s_per_rad=g, n_linear_pred=n)
    rows.append(row)
  return {"provenance": prov, "rows": rows, "curves": curves, "alpha": alpha,
          "updates_per_stride": updates_per_stride}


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
            "ln(tol / e_0) / ln(1 - 2 alpha g*) / 2.", "",
            "| ratio | e_0 (ms) | d* (rad) | e_0 / d* (ms/rad) | g* (ms/rad) | 2 alpha g* | predicted strides to adapt |",
            "|---|---|---|---|---|---|---|"]
    for r in sens["rows"]:
      f = lambda v, s=1.0, p=3: "-" if not math.isfinite(v) else f"{v * s:.{p}g}"
      out.append(f"| {r['ratio']:g} | {f(r['e0_s'], 1e3)} | {f(r['d_star_rad'])} | "
                 f"{f(r['g_mean_s_per_rad'], 1e3)} | {f(r['g_local_s_per_rad'], 1e3)} | "
                 f"{f(2 * sens['alpha'] * r['g_local_s_per_rad'])} | {f(r['n_linear_pred'])} |")
    out.append("")
  if rules:
    out += ["### Strides to adapt per rule and ratio", "", _source(rules["provenance"]), "",
            f"Mean [95 % bootstrap CI over seeds] (n seeds where defined) of {len(rules['seeds'])} "
            f"seeds; strides to adapt: split strides until |e_t| <= {TOL_S * 1e3:g} ms for "
            f"{gait.ADAPT_RUN} strides (n/a: never).", "",
            "| rule | " + " | ".join(f"{q:g}x" for q in rules["ratios"]) + " |",
            "|---|" + "---|" * len(rules["ratios"])]
    by = {(r["rule"], r["ratio"]): r for r in rules["rows"]}
    for m, label, scale, unit in METRICS:
      if m != "strides_to_adapt":
        continue
      for rule in rules["rules"]:
        cells = []
        for q in rules["ratios"]:
          r = by[(rule, q)]
          cells.append(_ci({"mean": r[f"{m}_mean"], "ci_low": r[f"{m}_ci_low"],
                            "ci_high": r[f"{m}_ci_high"], "n": r[f"{m}_n"]}, scale, unit))
        out.append(f"| {rule} | " + " | ".join(cells) + " |")
    out.append("")
    for m, label, scale, unit in METRICS[1:]:
      out += [f"{label} per rule and ratio:", "",
              "| rule | " + " | ".join(f"{q:g}x" for q in rules["ratios"]) + " |",
              "|---|" + "---|" * len(rules["ratios"])]
      for rule in rules["rules"]:
        cells = []
        for q in rules["ratios"]:
          r = by[(rule, q)]
          cells.append(_ci({"mean": r[f"{m}_mean"], "ci_low": r[f"{m}_ci_low"],
                            "ci_high": r[f"{m}_ci_high"], "n": r[f"{m}_n"]}, scale, unit))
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
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--rules", type=Path)
  ap.add_argument("--sensitivity", type=Path)
  ap.add_argument("--out", type=Path, default=REPO / "docs" / "learning")
  ap.add_argument("--commit")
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
  return 0


if __name__ == "__main__":
  sys.exit(main())
