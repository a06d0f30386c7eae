"""The paper's claims on the split-belt experiment, each tested over seeds ("individual mice").

A claim is a statistic per seed (paired where one seed ran several conditions: the same
individual), its mean with a percentile-bootstrap 95 % CI over seeds (``stats.bootstrap_ci``)
and a p value (exact sign-flip test of the paired values, or Page's trend test over the speed
ratios); it ``holds`` when p < :data:`ALPHA`. The claims (Jensen et al. 2020, and the thresholds
of ``shared/checks/experiment_summary.py``):

1. ``constant_without_cerebellum`` (per ratio): without the cerebellum the split asymmetry
   stays constant: r = (late - early) / |early| per seed lies within +/- 20 %, an equivalence
   test (two one-sided sign-flip tests, TOST; p = the larger one).
2. ``falls_with_cerebellum`` (per ratio): with it, |late| / |early| < 0.5 (one-sided).
3. ``aftereffect_opposite`` (per ratio): after-effect x sign(early split asymmetry) < 0 s.
4. ``adapt_grows_with_ratio``: strides to adapt increase with the ratio: Page's L test
   (blocks = seeds, treatments = ratios in increasing order; a seed that never adapted counts
   as slower than every one that did; seeds with a failed run are left out; with two ratios
   the sign test of the within-seed order, which Page's L then is), with Spearman's
   rho over all (ratio, seed) values as the effect size and its bootstrap CI over seeds; and
   ``adapt_step`` per pair of neighbouring ratios: the paired difference > 0 (seeds that
   adapted at both).
5. ``fast_stance_changes_less`` (per ratio): the change of late-split stance time that learning
   causes (with - without cerebellum, same seed) is smaller for the fast limb than for the slow
   limb: |d_slow| - |d_fast| > 0 s.
6. ``period2`` (per ratio, cerebellum and period; no test: ``holds`` empty): seeds whose DS
   zig-zags stride to stride (``period2_<period>`` = 1), k of n with a Clopper-Pearson CI.

p values are per test; ``p_holm`` adjusts them over all tests of one evaluation (Holm).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats as sps

from mjx_mouse.analysis import stats

ALPHA = 0.05
EQUIVALENCE = 0.2   # claim 1: |late - early| <= 20 % of |early|
FALL_RATIO = 0.5    # claim 2: |late| <= 50 % of |early|
FIELDS = ("claim", "ratio", "cerebellum", "period", "statistic", "unit", "estimate", "ci_low",
          "ci_high", "n", "test", "p_value", "p_holm", "holds", "note")


def mean_checks(rows: list[dict], ratios=(1.5, 1.7, 2.0)) -> tuple[list[str], list[float]]:
  """The point checks of ``shared/checks/experiment_summary.py`` on seed means (a screen, no
  test): ``rows`` one dict per (``ratio``, ``cerebellum``) with ``early_split_asym_s``,
  ``late_split_asym_s``, ``aftereffect_s``, ``strides_to_adapt``. Returns the failed checks,
  one line each, and the strides to adapt per ratio with the cerebellum."""
  by = {(round(float(r["ratio"]), 2), bool(r["cerebellum"])): r for r in rows}
  bad, strides = [], []
  for q in ratios:
    off, on = by[(q, False)], by[(q, True)]
    e0, e1 = off["early_split_asym_s"], off["late_split_asym_s"]
    if not abs(e1 - e0) <= EQUIVALENCE * abs(e0):
      bad.append(f"{q}x without: late {e1:.4f} not within 20% of early {e0:.4f}")
    l0, l1 = on["early_split_asym_s"], on["late_split_asym_s"]
    if not abs(l1) <= FALL_RATIO * abs(l0):
      bad.append(f"{q}x with: |late| {abs(l1):.4f} > 0.5 |early| {abs(l0):.4f}")
    if not on["aftereffect_s"] * l0 < 0:
      bad.append(f"{q}x with: after-effect {on['aftereffect_s']:.4f} not opposite to {l0:.4f}")
    strides.append(on["strides_to_adapt"])
  if not all(a < b for a, b in zip(strides, strides[1:])):
    bad.append(f"strides to adapt not increasing with ratio: {strides}")
  return bad, strides


def _ok(r) -> bool:
  return r.get("status", "ok") == "ok"


def _on(r) -> bool:
  return str(r["cerebellum"]).strip().lower() in ("1", "true", "on", "yes")


def _f(r, name) -> float:
  v = r.get(name, float("nan"))
  try:
    return float(v)
  except (TypeError, ValueError):
    return float("nan")


def _index(runs) -> dict:
  """{(ratio, cerebellum): {seed: row}}"""
  out: dict = {}
  for r in runs:
    out.setdefault((round(float(r["ratio"]), 6), _on(r)), {})[int(r.get("seed", 0))] = r
  return out


def _row(claim, statistic, unit, values, test, p, holds, ratio="", cerebellum="", period="",
         note="", estimate=None):
  d = stats.describe(values)
  return {"claim": claim, "ratio": ratio, "cerebellum": cerebellum, "period": period,
          "statistic": statistic, "unit": unit,
          "estimate": d["mean"] if estimate is None else estimate,
          "ci_low": d["ci_low"], "ci_high": d["ci_high"], "n": d["n"], "test": test,
          "p_value": p, "p_holm": float("nan"), "holds": holds, "note": note}


def _holds(p) -> bool | str:
  return bool(p < ALPHA) if math.isfinite(p) else ""


def evaluate(runs: list[dict]) -> list[dict]:
  """The claims (module docstring) on per-run rows (``runs.csv``: ratio, cerebellum, seed,
  metrics, status): one dict per test with :data:`FIELDS`."""
  idx = _index(runs)
  ratios = sorted({q for q, _ in idx})
  out = []
  for q in ratios:
    off, on = idx.get((q, False), {}), idx.get((q, True), {})
    # 1. constant without cerebellum: TOST on r = (late - early) / |early|
    r = np.array([(_f(x, "late_split_asym_s") - _f(x, "early_split_asym_s"))
                  / abs(_f(x, "early_split_asym_s")) for x in off.values() if _ok(x)], float)
    if len(r):
      p = max(stats.sign_flip_test(r + EQUIVALENCE, "greater"),
              stats.sign_flip_test(r - EQUIVALENCE, "less"))
      out.append(_row("constant_without_cerebellum", "(late - early) / |early| split asymmetry",
                      "1", r, f"TOST sign-flip, margin +/-{EQUIVALENCE:g}", p, _holds(p), q,
                      False))
    # 2. falls with cerebellum: |late| / |early| < 0.5
    r = np.array([abs(_f(x, "late_split_asym_s")) / abs(_f(x, "early_split_asym_s"))
                  for x in on.values() if _ok(x)], float)
    if len(r):
      p = stats.sign_flip_test(r - FALL_RATIO, "less")
      out.append(_row("falls_with_cerebellum", "|late| / |early| split asymmetry", "1", r,
                      f"sign-flip, one-sided, vs {FALL_RATIO:g}", p, _holds(p), q, True))
    # 3. after-effect of the opposite sign
    a = np.array([_f(x, "aftereffect_s") * np.sign(_f(x, "early_split_asym_s"))
                  for x in on.values() if _ok(x)], float)
    if len(a):
      p = stats.sign_flip_test(a, "less")
      out.append(_row("aftereffect_opposite", "after-effect x sign(early split asymmetry)", "s",
                      a, "sign-flip, one-sided, vs 0", p, _holds(p), q, True))
    # 5. learning changes the fast limb's stance less than the slow limb's
    both = sorted(set(on) & set(off))
    d = []
    for seed in both:
      x, y = on[seed], off[seed]
      if _ok(x) and _ok(y):
        ds_ = _f(x, "late_split_stance_slow_s") - _f(y, "late_split_stance_slow_s")
        df_ = _f(x, "late_split_stance_fast_s") - _f(y, "late_split_stance_fast_s")
        d.append(abs(ds_) - abs(df_))
    if d:
      p = stats.sign_flip_test(d, "greater")
      out.append(_row("fast_stance_changes_less",
                      "|d slow| - |d fast|, d = late-split stance time with - without cerebellum",
                      "s", d, "sign-flip, one-sided, vs 0 (paired by seed)", p, _holds(p), q,
                      True))
  # 4. strides to adapt grow with the ratio (cerebellum on)
  on = {q: idx.get((q, True), {}) for q in ratios}
  if len(ratios) >= 2 and all(on.values()):
    seeds = sorted(set.intersection(*[set(v) for v in on.values()]))
    blocks, defined = [], []
    for seed in seeds:
      rows = [on[q][seed] for q in ratios]
      if not all(_ok(x) for x in rows):
        continue
      v = [_f(x, "strides_to_adapt") for x in rows]
      blocks.append([x if math.isfinite(x) else math.inf for x in v])  # never: slowest
      defined.append(v)
    blocks = np.array(blocks, float)
    note = ""
    if len(blocks) >= 2:
      never = int(np.sum(~np.isfinite(blocks)))
      note = f"{never} of {blocks.size} runs never adapted (ranked slowest)" if never else ""
      if len(ratios) >= 3:
        test = "Page's L trend test, one-sided (blocks = seeds)"
        p = float(sps.page_trend_test(blocks, ranked=False, method="exact" if len(blocks) <= 12
                                      else "asymptotic").pvalue)
      else:  # two ratios: Page's L is the sign test of the within-seed order
        test = "sign test, one-sided (blocks = seeds)"
        with np.errstate(invalid="ignore"):  # inf - inf (never at both): a tie
          diff = np.nan_to_num(blocks[:, 1] - blocks[:, 0], nan=0.0)
        up, down = int(np.sum(diff > 0)), int(np.sum(diff < 0))
        p = (float(sps.binomtest(up, up + down, alternative="greater").pvalue) if up + down
             else float("nan"))
      rho = _spearman(blocks, ratios)
      lo, hi = _seed_bootstrap(blocks, ratios)
      row = _row("adapt_grows_with_ratio", "Spearman rho(strides to adapt, ratio)", "1", [],
                 test, p, _holds(p),
                 "/".join(f"{x:g}" for x in ratios), True, note=note, estimate=rho)
      row.update(ci_low=lo, ci_high=hi, n=len(blocks))
      out.append(row)
    defined = np.array(defined, float).reshape(-1, len(ratios))
    for i in range(len(ratios) - 1):
      d = defined[:, i + 1] - defined[:, i]
      d = d[np.isfinite(d)]
      p = stats.sign_flip_test(d, "greater") if len(d) else float("nan")
      out.append(_row("adapt_step", f"strides to adapt at {ratios[i + 1]:g}x - {ratios[i]:g}x",
                      "strides", d, "sign-flip, one-sided, vs 0 (paired by seed)", p,
                      _holds(p), f"{ratios[i]:g}->{ratios[i + 1]:g}", True,
                      note="seeds that adapted at both ratios"))
  # 6. period-2 gaits, per condition and period
  for (q, cb), runs_q in sorted(idx.items()):
    for period in ("baseline", "split", "post"):
      flags = [_f(x, f"period2_{period}") for x in runs_q.values() if _ok(x)]
      flags = [v for v in flags if math.isfinite(v)]
      if not flags:
        continue
      k, n = int(sum(flags)), len(flags)
      lo, hi = stats.clopper_pearson(k, n)
      r1 = stats.describe([_f(x, f"ds_lag1_{period}") for x in runs_q.values() if _ok(x)])
      out.append({"claim": "period2", "ratio": q, "cerebellum": cb, "period": period,
                  "statistic": "fraction of seeds with lag-1 DS autocorrelation < -0.5",
                  "unit": "1", "estimate": k / n, "ci_low": lo, "ci_high": hi, "n": n,
                  "test": "Clopper-Pearson 95 % CI", "p_value": float("nan"),
                  "p_holm": float("nan"), "holds": "",
                  "note": f"{k} of {n} seeds; mean lag-1 r = {r1['mean']:.2f}"})
  adj = stats.holm([r["p_value"] for r in out])
  for r, p in zip(out, adj):
    r["p_holm"] = p
  return out


def _spearman(blocks: np.ndarray, ratios) -> float:
  x = np.repeat(np.asarray(ratios, float)[None], len(blocks), 0).ravel()
  y = blocks.ravel()
  if np.all(y == y[0]):
    return float("nan")
  return float(sps.spearmanr(x, y).statistic)


def _seed_bootstrap(blocks: np.ndarray, ratios) -> tuple[float, float]:
  """Percentile CI of Spearman's rho, resampling seeds (whole blocks)."""
  rng = np.random.default_rng(stats.BOOT_SEED)
  n = len(blocks)
  vals = []
  for _ in range(2000):
    v = _spearman(blocks[rng.integers(0, n, n)], ratios)
    if math.isfinite(v):
      vals.append(v)
  if len(vals) < 100:
    return float("nan"), float("nan")
  lo, hi = np.quantile(vals, [0.025, 0.975])
  return float(lo), float(hi)


def write(tests: list[dict], out: str | Path) -> dict[str, Path]:
  """``claims.csv`` (one row per test, :data:`FIELDS`) and ``claims.json`` in ``out``."""
  out = Path(out)
  paths = {"claims_csv": out / "claims.csv", "claims_json": out / "claims.json"}
  with open(paths["claims_csv"], "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(FIELDS))
    w.writeheader()
    for r in tests:
      w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
  paths["claims_json"].write_text(json.dumps(
      {"alpha": ALPHA, "ci": "95 % percentile bootstrap over seeds", "tests": tests},
      indent=1, default=float) + "\n")
  return paths


def format_table(tests: list[dict]) -> str:
  """The tests as a text table (period-2 rows in one line per condition)."""
  lines = [f"{'claim':28} {'ratio':>9} {'cereb':>5}  {'estimate [95 % CI]':>30} {'n':>3} "
           f"{'p':>8} {'p_holm':>8}  holds"]
  for r in tests:
    if r["claim"] == "period2":
      continue
    g = lambda v: f"{v:.3g}" if isinstance(v, float) and math.isfinite(v) else "nan"
    est = f"{g(r['estimate'])} [{g(r['ci_low'])}, {g(r['ci_high'])}] {r['unit']}"
    holds = {True: "yes", False: "NO", "": "-"}[r["holds"]]
    lines.append(f"{r['claim']:28} {str(r['ratio']):>9} {'on' if r['cerebellum'] else 'off':>5}  "
                 f"{est:>30} {r['n']:>3} {g(r['p_value']):>8} {g(r['p_holm']):>8}  {holds}")
  p2 = [r for r in tests if r["claim"] == "period2"]
  if p2:
    by: dict = {}
    for r in p2:
      by.setdefault((r["ratio"], r["cerebellum"]), []).append(f"{r['period']} {r['note'].split(';')[0]}")
    lines.append("period-2 gaits (lag-1 DS autocorrelation < -0.5):")
    for (q, cb), parts in by.items():
      lines.append(f"  {q:g}x cerebellum {'on' if cb else 'off'}: " + ", ".join(parts))
  lines.append(f"holds: p < {ALPHA:g} (per test; p_holm: Holm-adjusted over the {sum(math.isfinite(r['p_value']) for r in tests)} tests)")
  return "\n".join(lines)


def main(argv=None) -> int:
  """``python -m mjx_mouse.analysis.claims DIR``: evaluates ``DIR/runs.csv`` again, prints
  the table and rewrites ``DIR/claims.csv`` / ``claims.json``."""
  argv = sys.argv[1:] if argv is None else argv
  if len(argv) != 1:
    print("usage: python -m mjx_mouse.analysis.claims EXPERIMENT_DIR", file=sys.stderr)
    return 2
  d = Path(argv[0])
  with open(d / "runs.csv", newline="") as f:
    runs = list(csv.DictReader(f))
  tests = evaluate(runs)
  write(tests, d)
  print(format_table(tests))
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
