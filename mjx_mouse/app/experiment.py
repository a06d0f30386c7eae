"""``mjx-mouse experiment``: the paper's split-belt conditions as one batch; per-stride results,
summary.csv, the claim tests and figures."""

from __future__ import annotations

import json
import sys

from mjx_mouse import experiment as X
from mjx_mouse.analysis import claims as C, plots
from mjx_mouse.app import ResultError, options_named
from mjx_mouse.config.output import check_dir
from mjx_mouse.jaxsetup import enable_compilation_cache


def main(args) -> int:
  cfg = X.load_config(args.config)  # ConfigError is a UsageError
  if args.seeds is not None:
    with options_named({"individuals.n": "--seeds"}):
      cfg = X.with_seeds(cfg, args.seeds)
  out = check_dir("--out", args.out)
  enable_compilation_cache()
  log = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
  result = X.run_experiment(cfg, out, progress=log)  # the sweep's files in out/sweep
  paths = X.write_results(result, out)
  figs = [plots.plot_learning(result, out), plots.plot_gait_parameters(result, out, 1.5),
          plots.plot_double_support(result, out)]
  if args.json:
    print(json.dumps({"summary": result["summary"], "claims": C.evaluate(result["runs"])},
                     default=float))
  else:
    print(X.format_summary(result["summary"]))
    print()
    print(C.format_table(C.evaluate(result["runs"])))
    print("wrote " + ", ".join(str(p) for p in paths.values()) + ", "
          + ", ".join(str(f) for f in figs))
  bad = [r for r in result["runs"] if r["status"] != "ok"]
  if bad:
    raise ResultError(f"{len(bad)} of {len(result['runs'])} runs failed: " + "; ".join(
        f"ratio {r['ratio']:g} cerebellum {'on' if r['cerebellum'] else 'off'} seed "
        f"{r['seed']}: {r['status']}" for r in bad))
  return 0
