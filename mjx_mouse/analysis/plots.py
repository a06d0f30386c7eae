"""Figures (matplotlib, Agg). Every figure has labelled axes with units, the colours of
``COLORS``, the split period shaded in the time plots of split-belt runs, and is saved as PNG
and PDF."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mjx_mouse.analysis import stats  # noqa: E402

LEG_NAMES = ("left", "right")
# The one colour map of every figure and of the video overlay (mjx_mouse.render): limbs by their
# role on the split belt (slow / fast), legs by side (left / right, as the toes in
# models/hindlimb.xml), and the shading of the split period.
COLORS = {"slow": "tab:green", "fast": "tab:purple", "left": "tab:red", "right": "tab:blue",
          "split": "0.85"}
LEG_COLORS = {k: COLORS[k] for k in LEG_NAMES}
LIMB_COLORS = {k: COLORS[k] for k in ("slow", "fast")}
JOINT_LABELS = ("hip", "knee", "ankle")


def plot_trial(trace, muscle_names, path: str | Path, window_s: float = 2.0) -> Path:
  """Joint angles, muscle activations and foot contacts over the last ``window_s`` seconds.

  Saves ``path`` as PNG and PDF; returns the PNG path.
  """
  t = np.asarray(trace.time)
  m = t >= t[-1] - window_s
  t = t[m]
  ang = np.rad2deg(np.asarray(trace.angles))[m]
  act = np.asarray(trace.act)[m]
  con = np.asarray(trace.contact)[m]
  fig, axes = plt.subplots(6, 1, figsize=(9, 12), sharex=True,
                           gridspec_kw={"height_ratios": [1, 1, 1, 1.2, 1.2, 0.5]})
  for j in range(3):
    for leg, name in enumerate(LEG_NAMES):
      axes[j].plot(t, ang[:, leg, j], color=LEG_COLORS[name], label=name)
    axes[j].set_ylabel(f"{JOINT_LABELS[j]} (deg)")
  axes[0].legend(loc="upper right", ncol=2)
  cmap = plt.get_cmap("tab10")
  for leg, name in enumerate(LEG_NAMES):
    ax = axes[3 + leg]
    for i, mname in enumerate(muscle_names):
      ax.plot(t, act[:, leg, i], color=cmap(i), label=mname)
    ax.set_ylabel(f"activation {name} (-)")
    ax.set_ylim(0, 1.05 * max(0.05, float(act.max())))
  axes[3].legend(loc="upper right", ncol=4, fontsize=8)
  for leg, name in enumerate(LEG_NAMES):
    axes[5].fill_between(t, leg, leg + 0.8 * con[:, leg], step="post", color=LEG_COLORS[name])
  axes[5].set_yticks([0.4, 1.4], list(LEG_NAMES))
  axes[5].set_ylabel("stance")
  axes[5].set_xlabel("time (s)")
  fig.suptitle("Joint angles, muscle activations and foot contacts")
  fig.tight_layout()
  path = Path(path)
  fig.savefig(path.with_suffix(".png"), dpi=100)
  fig.savefig(path.with_suffix(".pdf"))
  plt.close(fig)
  return path.with_suffix(".png")


# --- Split-belt experiment figures --------------------------------------------------------

CEREBELLUM_STYLE = {False: dict(ls="--", alpha=0.8), True: dict(ls="-")}


# Speed ratios of one figure, in increasing order: none of the limb or leg colours.
RATIO_COLORS = ("tab:orange", "tab:cyan", "tab:brown", "tab:olive", "tab:pink", "tab:gray")


def ratio_color(ratio: float, ratios) -> str:
  """Colour of ``ratio`` among the figure's ``ratios`` (by rank)."""
  order = sorted({round(float(q), 6) for q in ratios})
  return RATIO_COLORS[order.index(round(float(ratio), 6)) % len(RATIO_COLORS)]


def _shade_split(ax, t_split, t_post):
  ax.axvspan(t_split, t_post, color=COLORS["split"], zorder=0, label="split belts")


def _save(fig, stem: Path) -> Path:
  """Saves ``stem``.png and ``stem``.pdf (the stem may contain dots, e.g. '1.5x')."""
  fig.tight_layout()
  png = stem.parent / f"{stem.name}.png"
  fig.savefig(png, dpi=100)
  fig.savefig(stem.parent / f"{stem.name}.pdf")
  plt.close(fig)
  return png


def conditions(result: dict) -> list[tuple[dict, list[dict]]]:
  """The runs of an experiment result grouped by condition (ratio, cerebellum), in order:
  [(label of the first run, [strides of each seed])]."""
  groups: dict = {}
  for lab, st in zip(result["labels"], result["strides"]):
    key = (lab["ratio"], lab["cerebellum"])
    groups.setdefault(key, (lab, []))[1].append(st)
  return list(groups.values())


def _mean_band(ax, strides: list[dict], key: str, limb: int, scale: float, time: str, color,
               label: str, **style):
  """Mean over seeds of one limb's per-stride ``key`` (strides aligned per period,
  ``stats.align_periods``) with its 95 % bootstrap CI band; one seed: the line alone."""
  t, rows = stats.align_periods([s[key][limb] for s in strides],
                                [s["period"][limb] for s in strides],
                                [s[time][limb] for s in strides])
  mean, lo, hi = stats.band(scale * rows)
  n = len(strides)
  ax.plot(t, mean, color=color, label=label + (f" (mean of {n})" if n > 1 else ""), **style)
  if n > 1:
    ax.fill_between(t, lo, hi, color=color, alpha=0.2, lw=0)


def _band_note(result: dict) -> str:
  n = len({lab.get("seed", 0) for lab in result["labels"]})
  return (f"; mean over {n} seeds, band: 95 % bootstrap CI" if n > 1 else "")


def plot_learning(result: dict, out: Path) -> Path:
  """e_t and y_fast per fast-limb stride (at its liftoff time), every ratio, split shaded:
  the mean over seeds with a 95 % CI band."""
  pr = result["config"]["protocol"]
  fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
  ratios = [lab["ratio"] for lab in result["labels"]]
  for lab, strides in conditions(result):
    color = ratio_color(lab["ratio"], ratios)
    style = CEREBELLUM_STYLE[lab["cerebellum"]]
    name = f"{lab['ratio']:g}x, cerebellum {'on' if lab['cerebellum'] else 'off'}"
    _mean_band(axes[0], strides, "e_t", 1, 1000, "t_liftoff", color, name, **style)
    if lab["cerebellum"]:
      _mean_band(axes[1], strides, "y", 1, 1, "t_liftoff", color, name, **style)
  for ax in axes:
    _shade_split(ax, pr["t_split_s"], pr["t_post_s"])
  axes[0].axhline(0, color="k", lw=0.5)
  axes[0].set_ylabel("e_t = DS_s - DS_f (ms)")
  axes[1].set_ylabel("y_fast (rad)")
  axes[1].set_xlabel("time (s)")
  axes[0].legend(fontsize=7, ncol=2)
  fig.suptitle("Cerebellar error and output (split period shaded" + _band_note(result) + ")",
               fontsize=10)
  return _save(fig, out / "learning")


def plot_gait_parameters(result: dict, out: Path, ratio: float = 1.5) -> Path:
  """Step length, step time, stance length, stance time, DS per stride; without | with;
  the mean over seeds with a 95 % CI band."""
  pr = result["config"]["protocol"]
  rows = [("step_length", 1000, "step length (mm)"), ("step_time", 1000, "step time (ms)"),
          ("stance_length", 1000, "stance length (mm)"), ("stance_time", 1000, "stance time (ms)"),
          ("double_support", 1000, "double support (ms)")]
  fig, axes = plt.subplots(len(rows), 2, figsize=(11, 12), sharex=True, sharey="row")
  for lab, strides in conditions(result):
    if abs(lab["ratio"] - ratio) > 1e-6:
      continue
    col = int(lab["cerebellum"])
    for r, (key, scale, label) in enumerate(rows):
      ax = axes[r, col]
      for j, limb in enumerate(("slow", "fast")):
        _mean_band(ax, strides, key, j, scale, "t_touchdown", LIMB_COLORS[limb], limb,
                   marker=".", ms=3, lw=0.8)
      _shade_split(ax, pr["t_split_s"], pr["t_post_s"])
      ax.set_ylabel(label)
  axes[0, 0].set_title(f"{ratio:g}x without cerebellum")
  axes[0, 1].set_title(f"{ratio:g}x with cerebellum")
  axes[0, 0].legend(fontsize=8)
  for ax in axes[-1]:
    ax.set_xlabel("time of touchdown (s)")
  if _band_note(result):
    fig.suptitle(_band_note(result)[2:], fontsize=9)
  return _save(fig, out / f"gait_parameters_{ratio:g}x")


def plot_double_support(result: dict, out: Path, ratios=(1.7, 2.0)) -> Path:
  """Double-support time per stride of both limbs at the given ratios, without | with; the
  mean over seeds with a 95 % CI band."""
  pr = result["config"]["protocol"]
  fig, axes = plt.subplots(len(ratios), 2, figsize=(11, 3.2 * len(ratios)), sharex=True,
                           sharey=True, squeeze=False)
  for lab, strides in conditions(result):
    if not any(abs(lab["ratio"] - q) < 1e-6 for q in ratios):
      continue
    r = [abs(lab["ratio"] - q) < 1e-6 for q in ratios].index(True)
    ax = axes[r, int(lab["cerebellum"])]
    for j, limb in enumerate(("slow", "fast")):
      _mean_band(ax, strides, "double_support", j, 1000, "t_touchdown", LIMB_COLORS[limb],
                 f"{limb} (DS_{limb[0]})", marker=".", ms=3, lw=0.8)
    _shade_split(ax, pr["t_split_s"], pr["t_post_s"])
    ax.set_title(f"{lab['ratio']:g}x {'with' if lab['cerebellum'] else 'without'} cerebellum",
                 fontsize=9)
    ax.set_ylabel("double support (ms)")
  axes[0, 0].legend(fontsize=8)
  for ax in axes[-1]:
    ax.set_xlabel("time of touchdown (s)")
  if _band_note(result):
    fig.suptitle(_band_note(result)[2:], fontsize=9)
  return _save(fig, out / "double_support")


# --- Sweep results ------------------------------------------------------------------------

def _label(name: str) -> str:
  units = {"protocol.ratio": "speed ratio (-)", "cerebellum.alpha": "learning rate alpha* (rad/s)",
           "cpg.omega": "omega (rad/s)", "cpg.k_phi": "K_phi (rad/s)",
           "cpg.hip_threshold": "hip threshold (rad)", "seed": "seed (-)",
           "protocol.base_speed": "base belt speed (m/s)", "cerebellum.y_max": "y_max (rad)",
           "muscle.f_max": "F_max (N)"}
  return units.get(name, name)


METRIC_LABELS = {
    "tau_adapt_strides": "adaptation time constant (strides)",
    "strides_to_adapt": "strides to adapt (strides)",
    "strides_to_deadapt": "strides to de-adapt (strides)",
    "early_split_asym_s": "early split asymmetry e_t (ms)",
    "late_split_asym_s": "residual asymmetry e_t, late split (ms)",
    "aftereffect_s": "after-effect e_t, early post (ms)",
    "baseline_asym_s": "baseline asymmetry e_t (ms)",
    "late_post_asym_s": "late post asymmetry e_t (ms)",
    "tau_sat_strides": "time constant of the bounded-rule model (strides)",
    "period2_split": "period-2 gait in split (fraction of seeds)",
    "ds_lag1_split": "lag-1 autocorrelation of DS in split (-)",
}


def _metric_label(name: str) -> str:
  if name in METRIC_LABELS:
    return METRIC_LABELS[name]
  if name.endswith("_s"):
    return f"{name[:-2]} (ms)"
  return f"{name} (strides)" if "strides" in name else name


def _scaled(da):
  return 1000 * da if da.name.endswith("_s") else da


def sweep_heatmap(ds, metric: str, x: str, y: str, path: str | Path | None = None):
  """Heatmap of ``metric`` over axes ``x`` and ``y`` (mean over every other axis, e.g. seed)."""
  da = _scaled(ds[metric])
  other = [d for d in da.dims if d not in (x, y)]
  mean = da.mean(other) if other else da
  fig, ax = plt.subplots(figsize=(7, 5))
  im = ax.pcolormesh(np.arange(ds.sizes[x] + 1), np.arange(ds.sizes[y] + 1),
                     mean.transpose(y, x).values, shading="flat", cmap="viridis")
  ax.set_xticks(np.arange(ds.sizes[x]) + 0.5, [f"{v:.3g}" for v in ds[x].values], rotation=45)
  ax.set_yticks(np.arange(ds.sizes[y]) + 0.5, [f"{v:.3g}" for v in ds[y].values])
  ax.set_xlabel(_label(x))
  ax.set_ylabel(_label(y))
  fig.colorbar(im, ax=ax, label=_metric_label(metric) + (" (mean over " + ", ".join(other) + ")" if other else ""))
  if path is not None:
    _save(fig, Path(path))
  return fig


def sweep_lines(ds, metric: str, x: str, hue: str | None = None, spread: str = "seed",
                path: str | Path | None = None):
  """``metric`` against axis ``x``, one line per ``hue`` value, mean +/- SD over ``spread``."""
  da = _scaled(ds[metric])
  fig, ax = plt.subplots(figsize=(7, 4.5))
  hues = ds[hue].values if hue else [None]
  shades = plt.get_cmap("YlOrBr")(np.linspace(0.35, 0.95, len(hues)))  # ordered like the values
  for h, shade in zip(hues, shades):
    sub = da.sel({hue: h}) if hue else da
    rest = [d for d in sub.dims if d not in (x, spread)]
    if rest:
      sub = sub.mean(rest)
    if spread in sub.dims:
      m, sd = sub.mean(spread), sub.std(spread)
    else:
      m, sd = sub, 0 * sub
    line, = ax.plot(ds[x].values, m.values, "o-", ms=3, color=shade if hue else None,
                    label=None if h is None else f"{_label(hue)} = {h:.3g}")
    ax.fill_between(ds[x].values, (m - sd).values, (m + sd).values, color=line.get_color(), alpha=0.2)
  xv = np.asarray(ds[x].values, float)
  if np.all(xv > 0) and xv.max() / xv.min() > 20:
    ax.set_xscale("log")  # log-spaced axes, e.g. learning rates
  ax.set_xlabel(_label(x))
  ax.set_ylabel(_metric_label(metric))
  if spread in ds.dims:
    ax.set_title(f"mean and +/- 1 SD over {ds.sizes[spread]} {spread}s", fontsize=9)
  if hue:
    ax.legend(fontsize=7)
  if path is not None:
    _save(fig, Path(path))
  return fig


def plot_losses(history: np.ndarray, path: Path, title: str) -> list[Path]:
  """Loss per start against optimiser step (PNG and PDF)."""
  fig, ax = plt.subplots(figsize=(5.5, 3.6))
  for i in range(history.shape[1]):
    ax.plot(np.arange(history.shape[0]), history[:, i], marker=".", label=f"start {i}")
  ax.set_yscale("log")
  ax.set_xlabel("optimiser step")
  ax.set_ylabel("loss")
  ax.set_title(title)
  ax.legend(fontsize=8)
  fig.tight_layout()
  out = [path.with_suffix(".png"), path.with_suffix(".pdf")]
  for p in out:
    fig.savefig(p, dpi=150)
  plt.close(fig)
  return out
