"""The lab's metrics per condition of a grid sweep (e.g. ``configs/carey_lesions.toml``: the
temporal and the spatial channel's rates, 0 = lesioned): per condition and component the mean
over individuals of the initial perturbation, late split / initial, tau and after-effect /
initial, as one small table.

  python -m studies.carey.conditions runs/carey_lesions --out docs/carey/lesions [--doc docs/carey.md]

Writes OUT/conditions.csv (condition axes, component, key, mean, ci_low, ci_high, n) and
OUT/meta.json; with ``--doc`` the table goes between ``<!-- carey_lesions -->`` markers.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import tomllib
from pathlib import Path

from mjx_mouse.analysis import lab_metrics as LM, stats
from mjx_mouse.engine import results
from studies.carey.__main__ import LABELS, cells, write_block
from studies.provenance import git_commit

KEYS = ("initial", "residual_fraction", "tau_strides", "aftereffect_fraction")
SHOWN = ("double_support_pct", "centre_of_oscillation_m", "step_length_m")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("run")
  ap.add_argument("--out", required=True)
  ap.add_argument("--doc", default=None)
  a = ap.parse_args(argv)
  ds = results.load(a.run)
  pr = tomllib.loads(ds.attrs["config"])["protocol"]
  axes = [d for d in ds.dims if d not in ("limb", "stride", "seed") and ds.sizes[d] > 1]
  rows, lines = [], []
  head = "| " + " | ".join(axes) + " | " + " | ".join(
      f"{LABELS[c][0]}: {k.replace('_', ' ')}" for c in SHOWN for k in KEYS) + " |"
  lines += [head, "|" + "---|" * (len(axes) + len(SHOWN) * len(KEYS))]
  for values in itertools.product(*(ds[x].values for x in axes)):
    sub = ds.sel(dict(zip(axes, values)))
    runs = cells(sub)
    summ = [LM.run_summary(s, 1, pr["t_split_s"], pr["t_post_s"]) for s in runs]
    cell_text = []
    for c in SHOWN:
      scale = LABELS[c][1]
      for k in KEYS:
        d = stats.describe([s[c][k] for s in summ])
        rows.append([*map(float, values), c, k, d["mean"], d["ci_low"], d["ci_high"], d["n"]])
        cell_text.append(stats.fmt_ci(d, scale if k == "initial" else 1.0))
    lines.append("| " + " | ".join(f"{float(v):g}" for v in values) + " | "
                 + " | ".join(cell_text) + " |")
  out = Path(a.out)
  out.mkdir(parents=True, exist_ok=True)
  with open(out / "conditions.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(axes + ["component", "key", "mean", "ci_low", "ci_high", "n"])
    for r in rows:
      w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
  (out / "meta.json").write_text(json.dumps(
      {"run": str(a.run), "commit": git_commit(), "sweep_commit": ds.attrs.get("git_commit"),
       "device": ds.attrs.get("device"), "axes": axes}, indent=1))
  text = "\n".join(lines)
  print(text)
  if a.doc:
    write_block(Path(a.doc), "carey_lesions", text)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
