"""Split-belt experiment: config validation, protocol, and a short batched end-to-end run."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse import cli, experiment as X

from mjx_mouse.core import protocol

PAPER = Path(__file__).resolve().parent.parent / "configs" / "paper.toml"


def _write(tmp_path, text):
  p = tmp_path / "c.toml"
  p.write_text(text)
  return p


def _paper_with(**edits):
  text = PAPER.read_text()
  for old, new in edits.items():
    assert old in text
    text = text.replace(old, new)
  return text


def test_paper_config_is_valid():
  cfg = X.load_config(PAPER)
  assert cfg["runs"]["ratio"] == [1.5, 1.7, 2.0] and cfg["runs"]["cerebellum"] == [False, True]
  assert X.seeds_of(cfg) == list(range(1, 9))  # >= 8 individuals by default
  del cfg["individuals"]["n"]
  assert X.seeds_of(cfg) == list(range(1, X.DEFAULT_SEEDS + 1)) and X.DEFAULT_SEEDS >= 8


@pytest.mark.parametrize("old, new, needle", [
    ("base_speed_m_per_min = 6.0", "base_speed_m_per_min = -6.0", "protocol.base_speed_m_per_min = -6.0: must be > 0"),
    ("ratio = [1.5, 1.7, 2.0]", "ratio = [0.8, 1.7]", "runs.ratio = 0.8: must be >= 1 and <= 10"),
    ("t_split_s = 10.0", "t_split_s = 40.0", "need 0 <= t_split_s < t_post_s <= duration_s"),
    ('fast_side = "right"', 'fast_side = "up"', "protocol.fast_side = 'up'"),
    ("alpha = 0.4", 'alpha = "fast"', "learning.alpha = 'fast': must be >= 0"),
    ("alpha = 0.4", "alpha = nan", "learning.alpha = nan: must be >= 0"),
    ("y_max = 1.0", "y_max = 1.0\nbeta = 2", "learning.beta = 2: unknown key"),
    ("signed_ds = true", "signed_ds = 1", "learning.signed_ds = 1: must be true or false"),
    ("e_max = 0.01", "e_max = -0.01", "learning.e_max = -0.01: must be > 0 s"),
    ("n = 8", "n = 0", "individuals.n = 0: must be an integer >= 1"),
    ("n = 8", "n = 8\nsd = -0.1", "individuals.sd = -0.1: must be >= 0"),
    ("[learning]", "[model]\nx64 = \"yes\"\n[learning]", "model.x64 = 'yes': must be true or false"),
    ("[learning]", "[cerebellum]", "[cerebellum]: unknown table (did you mean 'learning'?)"),
    ("[learning]", "[sim]\nx64 = true\n[learning]", "sim.x64 = True: unknown key (did you mean 'model.x64'?)"),
    ("cerebellum = [false, true]", "cerebellum = [false, true]\nseeds = 4", "runs.seeds = 4: unknown key (did you mean 'individuals.n'?)"),
    ("y_max = 1.0", "y_max = 1.0\nenabled = true", "learning.enabled = True: not used by an experiment file"),
    ("t_split_s = 10.0", "t_split_s = 10.0\nratio = 1.5", "protocol.ratio = 1.5: not used by an experiment file"),
])
def test_bad_config_is_refused(tmp_path, old, new, needle):
  path = _write(tmp_path, _paper_with(**{old: new}))
  with pytest.raises(X.ConfigError) as e:
    X.load_config(path)
  assert needle in str(e.value)
  assert cli.main(["experiment", "--config", str(path)]) == 2


def test_protocol_schedule():
  p = protocol.split_belt(0.1, 1.5, 10.0, 30.0, fast_side=protocol.RIGHT)
  for t, want in ((5.0, [0.1, 0.1]), (10.0, [0.1, 0.15]), (29.9, [0.1, 0.15]), (30.0, [0.1, 0.1])):
    np.testing.assert_allclose(np.asarray(protocol.belt_speed(p, jnp.float32(t))), want, rtol=1e-6)
  p = protocol.split_belt(0.1, 2.0, 1.0, 2.0, fast_side=protocol.LEFT)
  np.testing.assert_allclose(np.asarray(protocol.belt_speed(p, jnp.float32(1.5))), [0.2, 0.1])
  s, f = protocol.slow_fast(p)
  assert int(s) == 1 and int(f) == 0


def test_period_labels():
  t = np.arange(20.0)
  lab = X.period_labels(t, t + 0.5, 5.0, 15.0)
  assert list(lab[:5]) == ["baseline"] * 5
  assert list(lab[5:10]) == ["early_split"] * 5 and list(lab[10:15]) == ["late_split"] * 5
  assert list(lab[15:20]) == ["early_post"] * 5
  # a stance that straddles the split onset belongs to no period
  lab = X.period_labels(t, t + 0.5, 4.2, 15.0)
  assert lab[4] == "transition" and lab[5] == "early_split" and lab[3] == "baseline"


@pytest.fixture(scope="module")
def short_experiment(tmp_path_factory):
  """1.5x and 2.0x, with and without cerebellum: 6 s baseline, 10 s split, 6 s post."""
  text = _paper_with(**{"t_split_s = 10.0": "t_split_s = 6.0", "t_post_s = 30.0": "t_post_s = 16.0",
                        "duration_s = 50.0": "duration_s = 22.0",
                        "ratio = [1.5, 1.7, 2.0]": "ratio = [1.5, 2.0]"})
  path = _write(tmp_path_factory.mktemp("cfg"), text)
  cfg = X.load_config(path)
  cfg = X.with_seeds(cfg, 2)  # two individuals (the default is 8)
  res = X.run_experiment(cfg, progress=lambda *a: None)
  out = tmp_path_factory.mktemp("exp")
  X.write_results(res, out)
  return res, out


@pytest.mark.slow
def test_short_experiment_shapes_and_signs(short_experiment):
  res, out = short_experiment
  assert res["seeds"] == [1, 2] and len(res["runs"]) == 8 and len(res["summary"]) == 4
  runs = {(r["ratio"], r["cerebellum"], r["seed"]): r for r in res["runs"]}
  assert all(r["status"] == "ok" for r in runs.values())
  for q in (1.5, 2.0):
    for seed in (1, 2):
      off, on = runs[(q, False, seed)], runs[(q, True, seed)]
      assert off["early_split_asym_s"] > 0.005          # the split creates a DS asymmetry
      assert abs(off["baseline_asym_s"]) < 0.002        # none on tied belts
      assert abs(on["late_split_asym_s"]) < abs(on["early_split_asym_s"])  # learning reduces it
      assert on["aftereffect_s"] < 0                     # opposite sign after the split
  # two seeds are two individuals: their runs differ
  assert runs[(1.5, True, 1)]["early_split_asym_s"] != runs[(1.5, True, 2)]["early_split_asym_s"]
  # y is mirror-symmetric and grows for the fast leg
  s = res["strides"][[lab["cerebellum"] for lab in res["labels"]].index(True)]
  assert np.nanmax(s["y"][1]) > 0.05
  lines = (out / "summary.csv").read_text().splitlines()
  head = lines[0].split(",")
  assert head[:4] == ["ratio", "cerebellum", "n_seeds", "n_ok"]
  for m in ("strides_to_adapt", "early_split_asym_s", "aftereffect_s", "tau_sat_strides",
            "period2_split"):
    for st in ("mean", "sd", "ci_low", "ci_high", "n"):
      assert f"{m}_{st}" in head
  assert "tau_sat_code_mean" not in head and len(lines) == 5
  assert (out / "strides.csv").read_text().splitlines()[0].startswith("ratio,cerebellum,seed,limb")
  assert len((out / "runs.csv").read_text().splitlines()) == 9


@pytest.mark.slow
def test_summary_is_the_statistics_of_the_runs(short_experiment):
  """Every summary column is what stats.describe gives for the ok runs of that condition."""
  from mjx_mouse.analysis import stats
  res, out = short_experiment
  for row in res["summary"]:
    runs = [r for r in res["runs"] if (r["ratio"], r["cerebellum"]) == (row["ratio"], row["cerebellum"])]
    assert row["n_seeds"] == len(runs) == 2 and row["n_ok"] == 2
    for m in ("early_split_asym_s", "late_split_asym_s", "aftereffect_s", "strides_to_adapt"):
      d = stats.describe([r[m] for r in runs])
      for st in stats.STATS:
        got, want = row[f"{m}_{st}"], d[st]
        assert (got == want) or (np.isnan(got) and np.isnan(want)), (m, st, got, want)


@pytest.mark.slow
def test_claims_and_the_shared_check_read_the_files(short_experiment):
  import json
  import subprocess
  import sys
  res, out = short_experiment
  tests = json.loads((out / "claims.json").read_text())["tests"]
  names = {t["claim"] for t in tests}
  assert {"constant_without_cerebellum", "falls_with_cerebellum", "aftereffect_opposite",
          "fast_stance_changes_less", "adapt_grows_with_ratio", "period2"} <= names
  for t in tests:
    if t["claim"] == "aftereffect_opposite":  # shown by every seed above
      assert t["n"] == 2 and t["estimate"] < 0 and t["p_value"] == pytest.approx(0.25)
  check = Path("/work/shared/checks/experiment_summary.py")
  if check.is_file():  # reads NAME_mean; 1.7x is missing from this short config
    r = subprocess.run([sys.executable, str(check), str(out / "summary.csv")], capture_output=True,
                       text=True)
    assert "1.5x: without" in r.stdout and "1.7x: missing" in r.stdout, r.stdout + r.stderr
  back = X.load_results(out)
  assert back["runs"] == json.loads(json.dumps(res["runs"], default=str))
  assert [lab["seed"] for lab in back["labels"]] == [lab["seed"] for lab in res["labels"]]


@pytest.mark.slow
def test_online_ds_matches_appendix_a(short_experiment):
  """The cerebellum's online DS equals the Appendix A DS of every stride (to a timestep).

  The paper config uses the signed estimate; the clipped one is Appendix A clipped at 0.
  """
  res, _ = short_experiment
  signed = res["config"]["learning"]["signed_ds"]
  for s in res["strides"]:
    ds, online = s["double_support"], s["ds_online"]
    ok = np.isfinite(ds) & np.isfinite(online)
    assert ok.sum() > 40
    want = ds[ok] if signed else np.maximum(ds[ok], 0.0)
    np.testing.assert_allclose(online[ok], want, atol=2.6e-4)  # one step
    if signed:
      assert (ds[ok] < 0).any()  # the split really produces airborne gaps


@pytest.mark.slow
def test_docs_are_generated_from_the_files(short_experiment, tmp_path):
  import csv
  import importlib.util
  res, out = short_experiment
  spec = importlib.util.spec_from_file_location("generate", Path(__file__).parents[1] / "docs" / "generate.py")
  gen = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(gen)
  page = tmp_path / "results.md"
  assert gen.main([str(out), "--out", str(page)]) == 0
  text = page.read_text()
  row = next(r for r in csv.DictReader(open(out / "summary.csv")) if r["cerebellum"] == "True")
  assert gen.ci(row, "aftereffect_s", 1000) in text  # the file's numbers, as written there
  assert "commit `" in text and res["machine"]["host"] in text and "Run time" in text
  import json
  for t in json.loads((out / "claims.json").read_text())["tests"]:
    if t["claim"] != "period2":
      assert f"| `{t['claim']}` | {t['ratio']} |" in text and f"| {gen.g(t['p_value'])} |" in text
