"""The Carey-lab protocol's tables and figure from a finished sweep of ``configs/carey.toml``
(or any split-belt sweep with tied-split-tied periods): the lab's metrics per individual
(``mjx_mouse.analysis.lab_metrics``), their mean, SD and 95 % CI over individuals, against the
mouse-like targets and the human two-rate curve (``models/learning_targets.toml``).

  python -m studies.carey RUN_DIR --out docs/carey [--doc docs/carey.md] [--select AXIS=VALUE ...]

Writes OUT/individuals.csv (one row per individual and component), OUT/components.csv (per
component and summary key: mean, sd, ci_low, ci_high, n), OUT/references.csv (the same keys of
the reference curves, normalised: initial 1), OUT/curves.png (per component the
symmetry per stride, normalised by each individual's initial perturbation, mean and 95 % band,
with the references) and OUT/meta.json (commit, run directory, machine); with ``--doc`` the
table goes between ``<!-- carey -->`` markers.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import platform
import re
import tomllib
from pathlib import Path

import numpy as np

from mjx_mouse.analysis import gait, lab_metrics as LM, learning_fit, stats
from mjx_mouse.engine import results
from studies.provenance import git_commit

LABELS = {"step_length_m": ("step length", 1e3, "mm"),
          "double_support_pct": ("double support", 1.0, "% of stride"),
          "centre_of_oscillation_m": ("centre of oscillation", 1e3, "mm"),
          "stance_phase": ("stance phase", 1.0, "of stride")}
CURVE_STRIDES = (100, None, None)  # strides drawn: the last 100 tied, all split, all washout


def cells(ds) -> list[dict]:
  """Per cell of the dataset (every axis flattened): its stride variables (2, K) with legs
  (slow, fast), as stored."""
  dims = [d for d in ds.dims if d not in ("limb", "stride")]
  flat = ds.stack(cell=dims) if dims else ds.expand_dims(cell=[0])
  out = []
  for i in range(flat.sizes["cell"]):
    c = flat.isel(cell=i)
    if "status" in c and int(c["status"]) != 0:
      continue
    out.append({n: np.asarray(c[n].transpose("limb", "stride").values, float)
                for n in gait.STRIDE_FIELDS if n in c})
  return out


def references(n_split: int, n_washout: int) -> dict:
  """The reference curves per component kind over the model's split and washout lengths
  (strides), normalised (initial 1): mouse-like targets (temporal: DS, spatial: centre of
  oscillation) and the human two-rate error curve."""
  t = copy.deepcopy(learning_fit.targets())
  for v in t.values():
    if isinstance(v, dict) and "split_strides" in v:
      v["split_strides"], v["washout_strides"] = int(n_split), int(n_washout)
  h = learning_fit.human_reference(t)
  out = {"human two-rate": (h["e"][h["split"]], h["e"][h["washout"]])}
  for key, name in (("mouse_ds", "mouse (temporal)"), ("mouse_spatial", "mouse (spatial)")):
    if key in t:
      m = learning_fit.mouse_reference(t, key)
      out[name] = (m["fit"][:m["n_split"]], m["fit"][m["n_split"]:])
  return out


def normalised_curves(sym: list[dict], summaries: list[dict], component: str) -> tuple:
  """(individuals, strides) of one component: the last 100 tied, the split and the washout
  strides (each period cut to the shortest individual's), minus the baseline and divided by
  the individual's initial perturbation; and the three periods' lengths."""
  parts = []
  for k, name in enumerate(gait.PERIODS):
    rows = [np.asarray(s[component][name], float) for s in sym]
    n = min(len(r) for r in rows)
    if CURVE_STRIDES[k]:
      n = min(n, CURVE_STRIDES[k])
      rows = [r[len(r) - n:] for r in rows]
    else:
      rows = [r[:n] for r in rows]
    parts.append(np.array(rows))
  cur = np.concatenate(parts, axis=1)
  b = np.array([s[component]["baseline"] for s in summaries])[:, None]
  d = np.array([s[component]["initial"] for s in summaries])[:, None]
  with np.errstate(invalid="ignore", divide="ignore"):
    return (cur - b) / d, [p.shape[1] for p in parts]


def figure(curves: dict, refs: dict, path: Path) -> list[Path]:
  import matplotlib
  matplotlib.use("Agg")
  from matplotlib import pyplot as plt
  fig, axes = plt.subplots(len(curves), 1, figsize=(9, 2.4 * len(curves)), sharex=True)
  for ax, (c, (rows, lens)) in zip(np.atleast_1d(axes), curves.items()):
    n0 = lens[0]
    x = np.arange(rows.shape[1]) - n0
    mean, lo, hi = stats.band(rows)
    ax.fill_between(x, lo, hi, alpha=0.3, lw=0)
    ax.plot(x, mean, lw=1, label=f"model ({rows.shape[0]} individuals)")
    kind = "temporal" if c in LM.TEMPORAL else "spatial"
    for name, (split, wash) in refs.items():
      if name.startswith("mouse") and kind not in name:
        continue
      ref = np.concatenate([np.zeros(n0), split[:lens[1]], wash[:lens[2]]])
      ax.plot(np.arange(len(ref)) - n0, ref, lw=1, ls="--", label=name)
    ax.axvline(0, color="k", lw=0.5)
    ax.axvline(lens[1], color="k", lw=0.5)
    ax.axhline(0, color="k", lw=0.3)
    ax.set_ylabel(f"{LABELS[c][0]}\n(fast - slow) / initial")
    ax.legend(fontsize=7, loc="upper right")
  ax.set_xlabel("stride (0 = split onset)")
  fig.tight_layout()
  out = [path.with_suffix(".png")]  # a PDF of 5000 strides per curve is 0.5 MB
  for p in out:
    fig.savefig(p, dpi=120)
  plt.close(fig)
  return out


def fmt(d: dict, scale: float = 1.0) -> str:
  return stats.fmt_ci(d, scale) + (f" (n = {d['n']})" if d["n"] else "")


def table(comp: dict, refs: dict) -> str:
  keys = ("initial", "residual_fraction", "tau_strides", "strides_to_63",
          "aftereffect_fraction", "strides_to_37_washout")
  head = ("| component | initial perturbation | late split / initial | tau (strides) | strides "
          "to 63 % | after-effect / initial | washout strides to 37 % |")
  lines = [head, "|---|---|---|---|---|---|---|"]
  for c, rows in comp.items():
    name, scale, unit = LABELS[c]
    cells_ = [fmt(rows["initial"], scale) + f" {unit}"] + [fmt(rows[k]) for k in keys[1:]]
    lines.append(f"| {name} | " + " | ".join(cells_) + " |")
  for name, r in refs.items():
    g = lambda v: f"{v:.3g}" if math.isfinite(v) else "-"
    lines.append(f"| *{name}* (reference) | 1 | " + " | ".join(g(r[k]) for k in keys[1:]) + " |")
  return "\n".join(lines)


def write_block(doc: Path, name: str, text: str) -> None:
  """Puts ``text`` between the ``<!-- name -->`` and ``<!-- /name -->`` markers of ``doc``."""
  body, n = re.subn(rf"<!-- {name} -->.*?<!-- /{name} -->",
                    lambda _: f"<!-- {name} -->\n{text}\n<!-- /{name} -->", doc.read_text(),
                    flags=re.S)
  if n != 1:
    raise SystemExit(f"{doc}: needs one <!-- {name} --> ... <!-- /{name} --> block")
  doc.write_text(body)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("run", help="sweep output directory (results.zarr) or dataset.nc")
  ap.add_argument("--out", required=True)
  ap.add_argument("--doc", default=None, help="markdown file with <!-- carey --> markers")
  ap.add_argument("--select", nargs="*", default=[], metavar="AXIS=VALUE",
                  help="only the cells at these axis values (e.g. cerebellum.alpha=0), one "
                       "condition of a grid such as configs/carey_lesions.toml")
  a = ap.parse_args(argv)
  ds = results.load(a.run)
  for item in a.select:
    name, _, value = item.partition("=")
    if name not in ds.dims:
      raise SystemExit(f"--select {item}: no axis {name!r} (axes: "
                       f"{[d for d in ds.dims if d not in ('limb', 'stride')]})")
    ds = ds.sel({name: float(value)})
  pr = tomllib.loads(ds.attrs["config"])["protocol"]
  t_split, t_post = pr["t_split_s"], pr["t_post_s"]
  runs = cells(ds)
  if not runs:
    raise SystemExit(f"{a.run}: no finished cell with status ok")
  fast = 1  # stored legs: (slow, fast)
  sym = [LM.symmetry(s, fast, t_split, t_post) for s in runs]
  summ = [{c: LM.component_summary(s[c]) for c in LM.COMPONENTS} for s in sym]
  comp = {c: {k: stats.describe([s[c][k] for s in summ]) for k in LM.SUMMARY_KEYS}
          for c in LM.COMPONENTS}
  n_split = int(np.median([len(x["double_support_pct"]["split"]) for x in sym]))
  n_wash = int(np.median([len(x["double_support_pct"]["post"]) for x in sym]))
  ref_curves = references(n_split, n_wash)
  refs = {n: LM.reference_summary(*v) for n, v in ref_curves.items()}
  out = Path(a.out)
  out.mkdir(parents=True, exist_ok=True)
  with open(out / "individuals.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["individual", "component"] + list(LM.SUMMARY_KEYS))
    for i, s in enumerate(summ):
      for c in LM.COMPONENTS:
        w.writerow([i, c] + [f"{s[c][k]:.6g}" for k in LM.SUMMARY_KEYS])
  with open(out / "components.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["component", "key"] + list(stats.STATS))
    for c, rows in comp.items():
      for k, d in rows.items():
        w.writerow([c, k] + [f"{d[s]:.6g}" for s in stats.STATS])
  with open(out / "references.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["reference"] + list(LM.SUMMARY_KEYS))
    for n, r in refs.items():
      w.writerow([n] + [f"{r[k]:.6g}" for k in LM.SUMMARY_KEYS])
  curves = {c: normalised_curves(sym, summ, c) for c in LM.COMPONENTS}
  figs = figure(curves, ref_curves, out / "curves")
  meta = {"run": str(a.run), "commit": git_commit(), "sweep_commit": ds.attrs.get("git_commit"),
          "device": ds.attrs.get("device"), "host": platform.node(), "individuals": len(runs),
          "t_split_s": t_split, "t_post_s": t_post, "fast_side": pr.get("fast_side"),
          "tied_m_per_min": pr.get("base_speed_m_per_min"), "select": a.select,
          "reference_strides": {"split": n_split, "washout": n_wash}}
  (out / "meta.json").write_text(json.dumps(meta, indent=1))
  text = table(comp, refs)
  print(text)
  if a.doc:
    write_block(Path(a.doc), "carey", text)
  print(f"wrote {out}/individuals.csv, components.csv, references.csv, meta.json, "
        + ", ".join(str(p) for p in figs))
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
