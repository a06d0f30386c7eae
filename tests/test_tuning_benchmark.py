"""The tuning benchmark's bookkeeping (studies/tuning/benchmark.py): equal budgets per method and
the combined table of finished runs. No rollouts."""

import argparse
import json

import pytest

from mjx_mouse import tuning
from mjx_mouse.paths import CONFIGS_DIR, REPO as ROOT
from studies.tuning import benchmark as B


def _spent(method: str, o: dict) -> int:
  """Rollouts per start that the overrides make ``tune`` spend, as its history.json counts them
  (the CPU benchmark's summaries: 33 / 32 / 33 / 33 for budget 33): a gradient evaluation at
  the start and after each step, ``smooth_samples`` per smoothed evaluation, the start plus
  ``population`` per CMA-ES generation; hybrid: its generations, then one gradient at the ES best
  and one per step."""
  if method == "gradient":
    return o["tune.steps"] + 1
  if method == "smoothed":
    return (o["tune.steps"] + 1) * o["tune.smooth_samples"]
  if method == "cma_es":
    return 1 + o["tune.steps"] * o["tune.population"]
  return 1 + o["tune.es_generations"] * o["tune.population"] + 1 + o["tune.steps"]


@pytest.mark.parametrize("budget", [33, 161])
@pytest.mark.parametrize("method", B.METHODS)
def test_every_method_spends_at_most_the_budget_and_nearly_all_of_it(method, budget):
  o = B.method_overrides(method, budget, samples=8, population=16 if budget > 33 else 8)
  assert o["tune.method"] == method
  n = _spent(method, o)
  assert budget - 16 <= n <= budget, (method, budget, n)


def test_combined_table_keeps_every_row_and_names_each_source(tmp_path):
  row = {"problem": "p1", "method": "cma_es", "starts": 4, "budget_rollouts": 33,
         "physics_steps_per_rollout": 3600, "n_reached": 3, "success_rate": 0.75,
         "median_rollouts_to_success": 25.0, "median_best_loss": 0.662, "wall_s": 104.2}
  for i, (p, commit) in enumerate([("p1", "a" * 40), ("p2", "b" * 40)]):
    d = tmp_path / f"run{i}"
    d.mkdir()
    meta = {"commit": commit, "host": "vm", "gpu": None, "argv": ["--problems", p],
            "created": "2026-12-16T20:00:00+0000"}
    (d / "benchmark.json").write_text(json.dumps({"meta": meta, "rows": [dict(row, problem=p)]}))
  text = B.combined([str(tmp_path / "run0"), str(tmp_path / "run1")])
  body = [ln for ln in text.splitlines() if ln.startswith("| p") and "problem" not in ln]
  assert [ln.split(" | ")[0] for ln in body] == ["| p1", "| p2"]
  # a row without a stored interval gets its exact 95 % interval; without the check of the
  # initial points: "not checked"; no wall time: "-"
  assert "| 3 / 4 = 0.75 (0.19-0.99) | not checked | 25 | - | 0.662 | 104 |" in body[0]
  assert "`aaaaaaa`" in text and "`bbbbbbb`" in text and "--problems p2" in text


@pytest.mark.parametrize("method", B.METHODS)
def test_the_budget_model_matches_what_tune_counted(method):
  """The counting above against tune's own count (history.json) in the committed CPU runs."""
  for d in ("benchmark_cpu_p2_all", "benchmark_cpu_p3_all"):
    row = json.loads((ROOT / "docs" / "tuning" / d / f"{d.split('_')[2]}_{method}"
                      / "benchmark_row.json").read_text())
    assert _spent(method, row["overrides"]) == row["budget_rollouts"]


def test_clopper_pearson_interval_against_hand_values():
  """Exact binomial limits: 0 / 16 gives [0, 1 - 0.025^(1/16)], 16 / 16 its mirror, and
  12 / 16 the beta quantiles (R's binom.test(12, 16): 0.4762 - 0.9273)."""
  lo, hi = B.clopper_pearson(0, 16)
  assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 16), rel=1e-9)
  lo, hi = B.clopper_pearson(16, 16)
  assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 16), rel=1e-9)
  lo, hi = B.clopper_pearson(12, 16)
  assert (round(lo, 4), round(hi, 4)) == (0.4762, 0.9273)


def test_a_start_is_scored_at_the_iteration_of_its_best_loss(tmp_path):
  """found_at: per start, the rollouts and wall time of the row holding its lowest loss (a
  non-finite loss never counts)."""
  hist = {"loss": [[5.0, 4.0], [3.0, None], [4.0, 1.0], [3.5, 2.0]], "rollouts": [1, 17, 33, 49],
          "wall_s": [10.0, 20.0, 30.0, 40.0]}
  (tmp_path / "history.json").write_text(json.dumps(hist))
  assert B.found_at(tmp_path, 2) == ([17, 33], [20.0, 30.0])


def test_tables_of_a_directory_without_results_is_one_line(tmp_path, capsys):
  assert B.main(["--tables", str(tmp_path)]) == 2
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1 and str(tmp_path) in err and "benchmark.json" in err


def test_a_start_is_scored_at_the_iteration_of_its_chosen_candidate(tmp_path):
  """With the summary's candidates (tune.check_candidates) found_at takes each start's chosen
  point's iteration, not its lowest loss's; a start without a point has none."""
  hist = {"loss": [[5.0, 4.0], [3.0, None], [4.0, 1.0], [3.5, 2.0]], "rollouts": [1, 17, 33, 49],
          "wall_s": [10.0, 20.0, 30.0, 40.0]}
  (tmp_path / "history.json").write_text(json.dumps(hist))
  per = [{"rank": 1, "step": 3}, {"rank": 0, "step": None}]
  (tmp_path / "summary.json").write_text(json.dumps({"candidates": {"per_start": per}}))
  assert B.found_at(tmp_path, 2) == ([49, None], [40.0, None])


@pytest.mark.parametrize("k", [None, 0, 3])
def test_candidates_option_is_the_tune_key_and_the_spec_judges_it(k):
  """--candidates K becomes tune.check_candidates in the overrides (absent when not given);
  the problem's config judges it: 3 is accepted (p2 has [success]), 0 refused in one line."""
  args = argparse.Namespace(budget=33, samples=8, population=8, starts=2, candidates=k,
                            duration=None)
  over = B.run_overrides("cma_es", args)
  assert over.get("tune.check_candidates") == k and over["tune.starts"] == 2
  path = CONFIGS_DIR / "tuning" / B.PROBLEMS["p2"]
  if k == 0:
    with pytest.raises(tuning.ConfigError, match="tune.check_candidates = 0: must be an integer"):
      tuning.TuneSpec.from_toml(path, over)
  else:
    assert tuning.TuneSpec.from_toml(path, over).check_candidates == (k or 1)
