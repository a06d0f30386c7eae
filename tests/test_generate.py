"""docs/generate.py's comparison of batch ranges with another experiment's seed spread."""

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "generate", Path(__file__).resolve().parents[1] / "docs" / "generate.py")
G = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(G)


def test_batch_ranges_are_counted_against_the_other_runs_ci_half_width(tmp_path):
  summary = tmp_path / "summary.csv"
  summary.write_text(
      "ratio,cerebellum,strides_to_adapt_sd,strides_to_adapt_ci_low,strides_to_adapt_ci_high\n"
      "1.5,True,2.0,30.0,34.0\n"      # half-width 2
      "2.0,True,0.0,49.0,49.0\n")     # no spread: SD 0 gives no ratio
  table = [{"metric": "strides_to_adapt", "ratio": 1.5, "cerebellum": True, "batch_range_max": 1.0},
           {"metric": "strides_to_adapt", "ratio": 2.0, "cerebellum": True, "batch_range_max": 3.0},
           {"metric": "strides_to_adapt", "ratio": 1.7, "cerebellum": True, "batch_range_max": 0.0},
           {"metric": "aftereffect_s", "ratio": 1.5, "cerebellum": True, "batch_range_max": 0.0}]
  inside, n, ratios = G._inside_other_spread(table, summary)
  assert (inside, n) == (1, 2)   # 1.7x and the absent metric are not compared
  assert ratios == [0.5]
