"""Figures (matplotlib, Agg). Left/right colours are fixed across all plots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LEG_NAMES = ("left", "right")
LEG_COLORS = {"left": "tab:red", "right": "tab:blue"}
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
