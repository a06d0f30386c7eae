"""Tables of docs/controller_search.md from their files (issue 14, helper h14c).

1. Why the issue-14 controller loses the after-effect and the ratio ordering: per ratio, from
   ``docs/results_issue14_controller/strides.csv`` (8 seeds, the experiment with the cerebellum),
   the fast leg's y at the end of the split and of the post period, the early post-split e_t,
   and the post-period stance and double support of both legs; and the no-cerebellum split
   asymmetry per ratio.
2. The hand probes of ``search_swing.py --probe`` (CPU): per probe and condition, contact
   flickers per stride, resets per stride, stride frequency, flexion lead, and in split the
   no-cerebellum asymmetry early -> late and the touchdowns of each leg.
3. The experiment screens (``search_swing.py --screen-only``): seed means of the claims'
   quantities and the shared check's failures.

  python -m studies.controller_search.report_swing --doc docs/controller_search.md \\
      --probes studies/controller_search/records/probe*.json --screens studies/controller_search/records/screen*.json
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def f(x, nd=1, scale=1.0):
  try:
    x = float(x) * scale
  except (TypeError, ValueError):
    return "-"
  return "-" if not math.isfinite(x) else f"{x:.{nd}f}"


def diagnosis(path: Path) -> str:
  rows = list(csv.DictReader(open(path)))
  by = {}
  for r in rows:
    by.setdefault((float(r["ratio"]), r["cerebellum"] == "True", int(r["seed"]), r["limb"],
                   r["period"]), []).append(r)
  seeds = sorted({int(r["seed"]) for r in rows})
  out = [f"From `{path.relative_to(ROOT)}` ({len(seeds)} seeds; mean over seeds, min-max in "
         "brackets). y: the fast leg's cerebellar output (rad, y_max = 1); e_t = DS_slow - "
         "DS_fast; post: the tied period after the split (20 s).\n",
         "| ratio | no-cerebellum split e_t early / late (ms) | y_fast, last 10 split strides | "
         "y_fast, last 10 post strides | e_t, first 5 post strides (ms) | post stance slow / fast "
         "(ms) | post DS slow / fast (ms) |", "|---|---|---|---|---|---|---|"]

  def stat(vals, nd, scale=1.0):
    v = np.asarray(vals, float) * scale
    return f"{v.mean():.{nd}f} [{v.min():.{nd}f}, {v.max():.{nd}f}]"

  for q in sorted({float(r["ratio"]) for r in rows}):
    e0, e1, ys, yp, ae, st, ds = [], [], [], [], [], [], []
    for s in seeds:
      off = by[(q, False, s, "fast", "split")]
      e = [float(r["e_t"]) for r in off]
      e0.append(np.mean(e[:5])); e1.append(np.mean(e[-10:]))
      fs = by[(q, True, s, "fast", "split")]
      ys.append(np.mean([float(r["y"]) for r in fs[-10:]]))
      fp = by[(q, True, s, "fast", "post")]
      sp = by[(q, True, s, "slow", "post")]
      yp.append(np.mean([float(r["y"]) for r in fp[-10:]]))
      ae.append(np.mean([float(r["e_t"]) for r in fp[:5]]))
      st.append((np.mean([float(r["stance_time"]) for r in sp]),
                 np.mean([float(r["stance_time"]) for r in fp])))
      ds.append((np.nanmean([float(r["double_support"]) for r in sp]),
                 np.nanmean([float(r["double_support"]) for r in fp])))
    st, ds = np.asarray(st), np.asarray(ds)
    out.append(f"| {q:g} | {np.mean(e0) * 1e3:.0f} / {np.mean(e1) * 1e3:.0f} | {stat(ys, 3)} | "
               f"{stat(yp, 3)} | {stat(ae, 1, 1e3)} | {st[:, 0].mean() * 1e3:.0f} / "
               f"{st[:, 1].mean() * 1e3:.0f} | {ds[:, 0].mean() * 1e3:.1f} / {ds[:, 1].mean() * 1e3:.1f} |")
  return "\n".join(out) + "\n"


def probe_name(c: dict) -> str:
  p = c.get("probe")
  if not p:
    return "start file (no change)"
  return ", ".join(f"{k} {v}" for k, v in p.items())


def probes(paths: list[Path]) -> str:
  out = []
  for path in paths:
    d = json.loads(path.read_text())
    a = d.get("args", {})
    out.append(f"\n`{path.relative_to(ROOT)}`: {a.get('duration', '?')} s trials, measured from "
               f"{a.get('settle', '?')} s, split (fast right) from {a.get('t_split', '?')} s, "
               f"device {d.get('device', '?')}.\n")
    conds = d["conditions"]
    head = "| probe | " + " | ".join(conds) + " |"
    out += [head, "|---|" + "---|" * len(conds)]
    seen = set()
    for r in sorted(d["rounds"][0]["rows"], key=lambda r: probe_name(r["candidate"])):
      name = probe_name(r["candidate"])
      if name in seen:
        continue
      seen.add(name)
      cells = []
      for lab in conds:
        g = r["gaits"][lab]
        res = [x / max(n - 1, 1) for x, n in zip(g["resets_per_leg"], g["n_td"])]
        cell = (f"flk {f(g['flickers_per_stride'], 2)}, res {f(min(res), 2)}, "
                f"{f(g['stride_frequency_hz'], 2)} Hz, lead {f(g['lead_min_ms'], 0)} ms")
        if lab.startswith("split"):
          cell += (f", e_t {f(g.get('split_early_s'), 0, 1e3)} -> "
                   f"{f(g.get('split_late_s'), 0, 1e3)} ms, TD {g['n_td'][0]}:{g['n_td'][1]}")
        cells.append(cell)
      out.append(f"| {name} | " + " | ".join(cells) + " |")
  return "\n".join(out) + "\n"


def screens(paths: list[Path]) -> str:
  out = []
  for path in paths:
    d = json.loads(path.read_text())
    for key, sc in d.items():
      if not key.startswith("screen_"):
        continue
      pr = sc["protocol"]
      out.append(f"\n`{path.relative_to(ROOT)}` ({key}): {sc['seeds']} seed(s) per condition, "
                 f"split {pr['t_split_s']:g}-{pr['t_post_s']:g} s, end {pr['duration_s']:g} s, "
                 f"{sc['wall_s']:.0f} s on {sc['device']}; learning rule "
                 + ", ".join(f"{k} {v}" for k, v in sc.get("learning", {}).items()
                             if k in ("alpha", "e_max"))
                 + ". Seed means; the shared check's failures on them.\n")
      out += ["| candidate | no-cerebellum e_t early / late (ms), 1.5 / 1.7 / 2.0x | late e_t with "
              "(ms) | strides to adapt | after-effect (ms) | shared check fails |",
              "|---|---|---|---|---|---|"]
      names = {}
      if "rounds" in d:
        for k, r in enumerate(d["rounds"][0]["rows"]):
          names[f"0:{k}"] = probe_name(r["candidate"])
      for n, c in sc["candidates"].items():
        m = c["means"]
        qs = (1.5, 1.7, 2.0)
        out.append(
            f"| {names.get(n, n)} | " + ", ".join(
                f"{f(m[f'{q}_off']['early_split_asym_s'], 0, 1e3)} / "
                f"{f(m[f'{q}_off']['late_split_asym_s'], 0, 1e3)}" for q in qs)
            + " | " + " / ".join(f(m[f"{q}_on"]["late_split_asym_s"], 1, 1e3) for q in qs)
            + " | " + " / ".join(f(m[f"{q}_on"]["strides_to_adapt"], 0) for q in qs)
            + " | " + " / ".join(f(m[f"{q}_on"]["aftereffect_s"], 1, 1e3) for q in qs)
            + " | " + (", ".join(c["shared_check_failures"]) or "none") + " |")
  return "\n".join(out) + "\n"


def put(text: str, tag: str, body: str) -> str:
  a, b = f"<!-- {tag} -->", f"<!-- /{tag} -->"
  if a not in text:
    text += f"\n{a}\n{b}\n"
  i, j = text.index(a) + len(a), text.index(b)
  return text[:i] + "\n" + body + text[j:]


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--doc", required=True)
  ap.add_argument("--strides", default=str(ROOT / "docs" / "results_issue14_controller" / "strides.csv"))
  ap.add_argument("--probes", nargs="*", default=[])
  ap.add_argument("--screens", nargs="*", default=[])
  a = ap.parse_args(argv)
  doc = Path(a.doc)
  text = doc.read_text() if doc.exists() else ""
  text = put(text, "diagnosis", diagnosis(Path(a.strides).resolve()))
  text = put(text, "probes", probes([Path(p).resolve() for p in a.probes]))
  text = put(text, "screens", screens([Path(p).resolve() for p in a.screens]))
  doc.write_text(text)
  print(f"wrote {doc}")


if __name__ == "__main__":
  main()
