"""``mjx-mouse tune``: tuning of controller parameters from a TOML config; the tuned controller
file, the loss curves and the check of start and best."""

from __future__ import annotations

import dataclasses
import math

from mjx_mouse import tuning
from mjx_mouse.app import ResultError, options_named
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.output import check_dir
from mjx_mouse.jaxsetup import enable_compilation_cache


def main(args) -> int:
  spec = tuning.TuneSpec.from_toml(args.config)  # ConfigError is a UsageError
  if args.steps is not None:
    with options_named({"tune.steps": "--steps"}):  # validated once, by the specification
      spec = spec.replace(method=dataclasses.replace(spec.method, steps=args.steps))
  if args.out is not None:
    check_dir("--out", args.out)
  else:
    check_dir("tune.output", spec.output, ConfigError)
  enable_compilation_cache()
  summary = tuning.tune(spec, out_dir=args.out, validate=not args.no_check)
  if not math.isfinite(summary["best"]["loss"]):
    raise ResultError(f"best loss = {summary['best']['loss']!r}: every start turned non-finite")
  return 0
