"""Figure standards on synthetic data: PNG + PDF, labelled axes with units, the split period
shaded, slow / fast colours from plots.COLORS; and experiment.load_results round trip."""

from pathlib import Path

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import numpy as np
import pytest

from mjx_mouse import experiment as X

from mjx_mouse.analysis import gait, plots

T_SPLIT, T_POST = 2.0, 5.0


def _result(n_seeds=1):
  cfg = {"protocol": {"base_speed_m_per_min": 6.0, "t_split_s": T_SPLIT, "t_post_s": T_POST,
                      "duration_s": 7.0, "fast_side": "right"},
         "runs": {"ratio": [1.5, 1.7, 2.0], "cerebellum": [False, True]},
         "cerebellum": {"alpha": 0.3, "y_max": 1.0, "signed_ds": True}}
  rng = np.random.default_rng(0)
  labels, strides, rows = [], [], []
  for q in cfg["runs"]["ratio"]:
    for on in cfg["runs"]["cerebellum"]:
      for seed in range(1, n_seeds + 1):
        k = 40
        td = np.stack([np.arange(k) * 0.17, np.arange(k) * 0.17 + 0.08]) + 0.01 * seed
        s = {n: 0.01 * rng.random((2, k)) for n in gait.STRIDE_FIELDS}
        s["t_touchdown"], s["t_liftoff"] = td, td + 0.09
        s["t_touchdown"][:, -3:] = np.nan  # unused buffer entries
        s["period"] = np.stack([X.period_labels(s["t_touchdown"][j], s["t_liftoff"][j], T_SPLIT,
                                                T_POST) for j in range(2)])
        labels.append({"ratio": q, "cerebellum": on, "seed": seed, "fast": 1})
        strides.append(s)
        rows.append({"ratio": q, "cerebellum": on, "seed": seed,
                     **{c: 0.001 for c in X.FIRST_METRICS}, "status": "ok"})
  return {"labels": labels, "strides": strides, "runs": rows, "summary": rows, "wall_s": 1.0,
          "config": cfg, "device": "cpu:0"}


def _check_saved(png: Path):
  assert png.suffix == ".png" and png.is_file() and png.stat().st_size > 5000
  assert png.with_name(png.name[:-4] + ".pdf").is_file()


def _figure_of(monkeypatch):
  """Keeps the last figure saved by plots._save (it closes it) for inspection."""
  seen = []
  orig = plots._save
  monkeypatch.setattr(plots, "_save", lambda fig, stem: (seen.append(fig), orig(fig, stem))[1])
  return seen


def _axes_labelled(fig):
  for ax in fig.axes:
    if not ax.get_visible() or ax.get_label() == "<colorbar>":
      continue
    if ax.get_ylabel():
      assert "(" in ax.get_ylabel(), ax.get_ylabel()  # a unit
  xl = [ax.get_xlabel() for ax in fig.axes if ax.get_xlabel()]
  assert xl and all("(" in x for x in xl), xl


def _limb_lines_coloured(fig):
  want = {k: mcolors.to_rgba(plots.COLORS[k]) for k in ("slow", "fast")}
  n = 0
  for ax in fig.axes:
    for line in ax.get_lines():
      lab = line.get_label()
      for limb, rgba in want.items():
        if lab.startswith(limb):
          assert mcolors.to_rgba(line.get_color()) == rgba, (lab, line.get_color())
          n += 1
  return n


def _split_shaded(fig):
  for ax in fig.axes:
    spans = [p for p in ax.patches if p.get_label() == "split belts"]
    assert len(spans) == 1
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    assert (x0, x1) == pytest.approx((T_SPLIT, T_POST))


@pytest.mark.parametrize("n_seeds", [1, 3])
@pytest.mark.parametrize("fn", ["learning", "gait_parameters", "double_support"])
def test_experiment_figures(fn, n_seeds, tmp_path, monkeypatch):
  seen = _figure_of(monkeypatch)
  png = {"learning": lambda r: plots.plot_learning(r, tmp_path),
         "gait_parameters": lambda r: plots.plot_gait_parameters(r, tmp_path, 1.5),
         "double_support": lambda r: plots.plot_double_support(r, tmp_path)}[fn](_result(n_seeds))
  _check_saved(png)
  fig = seen[-1]
  _axes_labelled(fig)
  _split_shaded(fig)
  from matplotlib.collections import PolyCollection
  bands = [c for ax in fig.axes for c in ax.collections if isinstance(c, PolyCollection)]
  named = [l for ax in fig.axes for l in ax.get_lines() if not l.get_label().startswith("_")]
  assert named
  if n_seeds > 1:  # the mean over seeds, with its CI band
    assert len(bands) == len(named) and all("(mean of 3)" in l.get_label() for l in named)
    assert "95 % bootstrap CI" in (fig._suptitle.get_text() if fig._suptitle else "")
  else:
    assert not bands
  if fn != "learning":
    assert _limb_lines_coloured(fig) >= 4
  else:  # ratio colours are none of the limb / leg colours
    used = {mcolors.to_rgba(l.get_color()) for ax in fig.axes for l in ax.get_lines()
            if "x, cerebellum" in l.get_label()}
    assert len(used) == 3
    assert not used & {mcolors.to_rgba(c) for c in plots.COLORS.values()}
  plt.close("all")


def test_sweep_figures(tmp_path, monkeypatch):
  import xarray as xr
  seen = _figure_of(monkeypatch)
  rng = np.random.default_rng(1)
  coords = {"protocol.ratio": [1.5, 2.0], "cerebellum.alpha": [0.1, 0.3, 1.0], "seed": [0, 1]}
  ds = xr.Dataset({m: (list(coords), rng.random((2, 3, 2))) for m in
                   ("tau_adapt_strides", "late_split_asym_s", "aftereffect_s")}, coords=coords)
  for m in ds.data_vars:
    plots.sweep_heatmap(ds, m, "cerebellum.alpha", "protocol.ratio", tmp_path / f"h_{m}")
    _check_saved(tmp_path / f"h_{m}.png")
    _axes_labelled(seen[-1])
    cbar = [ax for ax in seen[-1].axes if ax.get_label() == "<colorbar>"][0]
    assert "(" in cbar.get_ylabel() and "mean over seed" in cbar.get_ylabel()
    plots.sweep_lines(ds, m, "cerebellum.alpha", hue="protocol.ratio", path=tmp_path / f"l_{m}")
    _check_saved(tmp_path / f"l_{m}.png")
    _axes_labelled(seen[-1])
    assert "SD over 2 seeds" in seen[-1].axes[0].get_title()
  plt.close("all")


def test_load_results_round_trip(tmp_path):
  res = _result()
  X.write_results(res, tmp_path)
  back = X.load_results(tmp_path)
  assert back["labels"] == res["labels"] and back["config"] == res["config"]
  for a, b in zip(res["strides"], back["strides"]):
    ok = np.isfinite(a["t_touchdown"])
    k = b["t_touchdown"].shape[1]
    assert ok[:, k:].sum() == 0
    for n in gait.STRIDE_FIELDS:
      np.testing.assert_allclose(b[n][ok[:, :k]], a[n][:, :k][ok[:, :k]], rtol=1e-5)
    assert (b["period"][ok[:, :k]] == a["period"][:, :k][ok[:, :k]]).all()
  with pytest.raises(FileNotFoundError, match="run.json"):
    X.load_results(tmp_path / "nowhere")
