"""Statistics over seeds: bootstrap CI, exact sign-flip tests, Holm, the seed reduction of a
sweep dataset, and the claim tests on synthetic runs whose answer is known."""

import math

import numpy as np
import pytest
import xarray as xr

from mjx_mouse.analysis import claims as C, stats


def test_describe_is_nan_aware_and_deterministic():
  x = [1.0, 2.0, np.nan, 3.0, 4.0]
  d = stats.describe(x)
  assert d["n"] == 4 and d["mean"] == 2.5
  assert d["sd"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
  assert 1.0 <= d["ci_low"] < 2.5 < d["ci_high"] <= 4.0
  assert stats.describe(x) == d  # fixed generator: the same interval every time
  one = stats.describe([np.nan, 5.0])
  assert one["n"] == 1 and one["mean"] == 5.0 and math.isnan(one["sd"]) and math.isnan(one["ci_low"])
  none = stats.describe([np.nan])
  assert none["n"] == 0 and math.isnan(none["mean"])


def test_bootstrap_ci_covers_the_mean_at_about_the_nominal_rate():
  rng = np.random.default_rng(5)
  hits = 0
  for _ in range(200):
    lo, hi = stats.bootstrap_ci(rng.normal(1.0, 2.0, 30), n_boot=2000)
    hits += lo <= 1.0 <= hi
  assert 0.88 <= hits / 200 <= 0.99  # percentile bootstrap, n = 30: close to 95 %


def test_sign_flip_test_exact_values():
  # all 8 differences positive: only the identity flip is as extreme, p = 2^-8
  assert stats.sign_flip_test(np.arange(1.0, 9.0), "greater") == pytest.approx(1 / 256)
  assert stats.sign_flip_test(np.arange(1.0, 9.0), "two-sided") == pytest.approx(2 / 256)
  assert stats.sign_flip_test(np.arange(1.0, 9.0), "less") == pytest.approx(1.0)
  assert stats.sign_flip_test([1.0, -1.0], "two-sided") == pytest.approx(1.0)
  assert math.isnan(stats.sign_flip_test([np.nan]))
  with pytest.raises(ValueError, match="alternative"):
    stats.sign_flip_test([1.0], "bigger")


def test_holm_adjusts_and_keeps_nan():
  adj = stats.holm([0.01, np.nan, 0.04, 0.03])
  assert adj[0] == pytest.approx(0.03) and math.isnan(adj[1])
  assert adj[3] == pytest.approx(0.06) and adj[2] == pytest.approx(0.06)  # monotone


def test_clopper_pearson():
  lo, hi = stats.clopper_pearson(0, 8)
  assert lo == 0.0 and hi == pytest.approx(0.3694, abs=1e-3)


def _dataset():
  rng = np.random.default_rng(0)
  coords = {"protocol.ratio": [1.5, 2.0], "seed": [1, 2, 3, 4]}
  m = rng.normal(10.0, 1.0, (2, 4))
  m[0, 1] = np.nan  # undefined for one seed
  status = np.zeros((2, 4), np.int8)
  status[1, 3] = 1  # a diverged seed: its value never counts
  ds = xr.Dataset({"strides_to_adapt": (list(coords), m), "tau_sat_code": (list(coords), m),
                   "status": (list(coords), status),
                   "double_support": (list(coords) + ["stride"], rng.random((2, 4, 3)))},
                  coords=coords)
  return ds, m


def test_reduce_seeds_counts_only_ok_defined_seeds():
  ds, m = _dataset()
  red = stats.reduce_seeds(ds)
  assert "tau_sat_code_mean" not in red and "double_support_mean" not in red
  assert list(red["n_ok"].values) == [4, 3] and list(red["n_seeds"].values) == [4, 4]
  assert list(red["strides_to_adapt_n"].values) == [3, 3]
  np.testing.assert_allclose(red["strides_to_adapt_mean"].values,
                             [np.nanmean(m[0]), np.mean(m[1, :3])])
  np.testing.assert_allclose(red["strides_to_adapt_sd"].values[1], np.std(m[1, :3], ddof=1))
  table = stats.seed_table(ds)
  assert "3/4" in table and "n=3" in table
  with pytest.raises(ValueError, match="no 'seed' axis"):
    stats.reduce_seeds(ds.isel(seed=0))


def test_align_periods_cuts_each_period_to_the_shortest_seed():
  per = [np.array(["baseline"] * 3 + ["transition"] + ["early_split", "split"] + ["early_post"] * 2),
         np.array(["baseline"] * 2 + ["early_split", "split", "late_split"] + ["early_post"])]
  vals = [np.arange(8.0), 10 + np.arange(6.0)]
  t, rows = stats.align_periods(vals, per, vals)
  assert rows.shape == (2, 2 + 2 + 1)
  np.testing.assert_array_equal(rows[0], [1, 2, 4, 5, 6])
  np.testing.assert_array_equal(rows[1], [10, 11, 12, 13, 15])
  mean, lo, hi = stats.band(rows)
  assert np.all(lo <= mean) and np.all(mean <= hi)


# --- claims on synthetic runs -------------------------------------------------------------

def _runs(adapt=(30, 40, 50), after=-0.02, late_on=0.002, late_off=0.03, stance=(0.010, 0.002),
          n=8, period2=0.0):
  rng = np.random.default_rng(3)
  out = []
  for q, base in zip((1.5, 1.7, 2.0), adapt):
    for on in (False, True):
      for seed in range(1, n + 1):
        early = 0.03 + 0.001 * rng.standard_normal()
        r = {"ratio": q, "cerebellum": on, "seed": seed, "status": "ok",
             "early_split_asym_s": early,
             "late_split_asym_s": (late_on if on else late_off) + 0.0005 * rng.standard_normal(),
             "aftereffect_s": after + 0.001 * rng.standard_normal() if on else 0.0,
             "strides_to_adapt": base + rng.integers(-2, 3) if on else float("nan"),
             "late_split_stance_slow_s": 0.2 + (stance[0] if on else 0.0) + 1e-4 * rng.standard_normal(),
             "late_split_stance_fast_s": 0.12 + (stance[1] if on else 0.0) + 1e-4 * rng.standard_normal(),
             "period2_split": period2, "ds_lag1_split": -0.9 if period2 else 0.3}
        out.append(r)
  return out


def _by(tests, claim):
  return [t for t in tests if t["claim"] == claim]


def test_claims_hold_on_runs_that_show_them():
  tests = C.evaluate(_runs())
  for claim in ("constant_without_cerebellum", "falls_with_cerebellum", "aftereffect_opposite",
                "fast_stance_changes_less", "adapt_grows_with_ratio", "adapt_step"):
    got = _by(tests, claim)
    assert got and all(t["holds"] is True for t in got), (claim, got)
    assert all(t["p_value"] < 0.05 and t["n"] == 8 for t in got)
  trend = _by(tests, "adapt_grows_with_ratio")[0]
  assert trend["estimate"] > 0.8 and trend["ci_low"] > 0 and "Page" in trend["test"]
  assert all(t["p_holm"] >= t["p_value"] for t in tests if math.isfinite(t["p_value"]))
  p2 = _by(tests, "period2")
  assert len(p2) == 6 and all(t["estimate"] == 0.0 and t["holds"] == "" for t in p2)


def test_claims_fail_on_runs_that_do_not_show_them():
  tests = C.evaluate(_runs(adapt=(40, 40, 40), after=0.02, late_on=0.025, late_off=0.015,
                           stance=(0.002, 0.010), period2=1.0))
  for claim in ("constant_without_cerebellum", "falls_with_cerebellum", "aftereffect_opposite",
                "fast_stance_changes_less", "adapt_grows_with_ratio"):
    assert all(t["holds"] is False for t in _by(tests, claim)), claim
  assert all(t["estimate"] == 1.0 and t["note"].startswith("8 of 8") for t in _by(tests, "period2"))


def test_claims_never_adapted_ranks_slowest_and_failed_runs_are_left_out():
  runs = _runs()
  for r in runs:
    if r["cerebellum"] and r["ratio"] == 2.0:
      r["strides_to_adapt"] = float("nan")  # never adapted at 2.0x: slower than all
    if r["seed"] == 8:
      r["status"] = "no_gait"
  tests = C.evaluate(runs)
  trend = _by(tests, "adapt_grows_with_ratio")[0]
  assert trend["holds"] is True and trend["n"] == 7 and "7 of 21 runs never adapted" in trend["note"]
  step = [t for t in _by(tests, "adapt_step") if t["ratio"] == "1.7->2"][0]
  assert step["n"] == 0 and step["holds"] == ""
  assert all(t["n"] == 7 for t in _by(tests, "falls_with_cerebellum"))


@pytest.mark.slow
def test_claims_files_round_trip(tmp_path):
  import csv
  import json
  runs = _runs()
  with open(tmp_path / "runs.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(runs[0]))
    w.writeheader()
    w.writerows(runs)
  assert C.main([str(tmp_path)]) == 0
  rows = list(csv.DictReader(open(tmp_path / "claims.csv")))
  assert [r["claim"] for r in rows] == [t["claim"] for t in C.evaluate(runs)]
  data = json.loads((tmp_path / "claims.json").read_text())
  assert data["alpha"] == 0.05 and len(data["tests"]) == len(rows)
  # the strings of a CSV give the same tests as the numbers
  for a, b in zip(rows, C.evaluate(runs)):
    if b["p_value"] == b["p_value"]:
      assert float(a["p_value"]) == pytest.approx(b["p_value"], rel=1e-5)


def test_summarize_reduces_a_seed_axis(tmp_path, capsys):
  from mjx_mouse import cli
  ds, m = _dataset()
  ds.to_netcdf(tmp_path / "dataset.nc", engine="scipy")
  assert cli.main(["summarize", str(tmp_path)]) == 0
  out = capsys.readouterr().out
  assert "mean [95 % percentile bootstrap of the mean over seeds" in out
  d = stats.describe(m[1, :3])
  assert f"{d['mean']:.3g} [{d['ci_low']:.3g}, {d['ci_high']:.3g}] n=3" in out


def _mean_rows(change):
  """Seed-mean rows that pass every point check; ``change`` = {(ratio, on): {key: value}}."""
  rows = []
  for q in (1.5, 1.7, 2.0):
    for on in (False, True):
      r = {"ratio": q, "cerebellum": on, "early_split_asym_s": 0.05 * q,
           "late_split_asym_s": 0.05 * q if not on else 0.002, "aftereffect_s": -0.03,
           "strides_to_adapt": 20.0 * q}
      r.update(change.get((q, on), {}))
      rows.append(r)
  return rows


@pytest.mark.parametrize("change, failed", [
    ({}, []),
    ({(1.7, False): {"late_split_asym_s": 0.05 * 1.7 * 1.25}}, ["1.7x without"]),
    ({(2.0, True): {"late_split_asym_s": 0.06}}, ["2.0x with: |late|"]),
    ({(1.5, True): {"aftereffect_s": 0.01}}, ["1.5x with: after-effect"]),
    ({(2.0, True): {"strides_to_adapt": 30.0}}, ["strides to adapt not increasing"]),
])
def test_mean_checks_are_the_shared_checkers_point_checks(change, failed):
  bad, strides = C.mean_checks(_mean_rows(change))
  assert [b[:len(f)] for b, f in zip(bad, failed)] == failed and len(bad) == len(failed)
  assert len(strides) == 3
