"""A batch of runs: a base :class:`~mjx_mouse.config.spec.RunSpec` and axes (a grid in C order,
the last axis fastest), validated once, and the one vectorised resolver of a slice of it.

Axis names: ``seed`` (the individual: initial phases, and the parameter jitter of
``individual_sd``), ``cerebellum.rule`` (a named learning rule, ``config/learning.py``), a
dotted parameter name (``protocol.ratio``, ``cerebellum.alpha``, ``cerebellum.y0``; a value is
a number, a bool or a list of numbers broadcast to the leaf), or any other name whose values
are mappings ``{dotted name: value}`` (several leaves set together per value, e.g. the points
of a search x belt speeds).

``BatchSpec(base)`` without axes is one run: :func:`resolve_batch` gives a batch of one equal
to ``spec.resolve(base)``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import types
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import numpy as np

from mjx_mouse.config import bounds as B
from mjx_mouse.config import learning as L
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.config.tables import check
from mjx_mouse.core import params as P

SEED = "seed"               # axis of individuals
RULE = "cerebellum.rule"    # axis / [fixed] name of a named learning rule (config/learning.py)


def check_value(name: str, value, defaults) -> None:
  """One value of the axis (or ``[fixed]`` key) ``name`` against the leaf of the same name in
  ``defaults`` (Params) and the bounds table: one-line ConfigError naming name and value."""
  if name == SEED:
    B.check("seed", value, error=ConfigError)
    return
  if name == RULE:
    L.check_rule(value, name)
    return
  try:
    leaf = P.get(defaults, name)
  except KeyError as e:
    raise ConfigError(f"{name} = {value!r}: {e.args[0]}") from None
  arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else np.asarray(value)
  check(arr.dtype != object, name, value, "must be a number, a bool or a list of numbers")
  if arr.dtype.kind == "f" and name not in B.PARAMS:  # bounded leaves: checked below
    check(bool(np.all(np.isfinite(arr))), name, value, "must be finite (no NaN or inf)")
  try:
    np.broadcast_to(arr, np.shape(leaf))
  except ValueError:
    raise ConfigError(f"{name} = {value!r}: shape {arr.shape} does not fit the parameter's "
                      f"shape {np.shape(leaf)}") from None
  if name in B.PARAMS:
    B.check(name, value, error=ConfigError)


def check_grid(lengths: Mapping[str, int], key: str = "axes") -> int:
  """The number of cells of axes of these lengths; a one-line ConfigError naming the axes if it
  exceeds ``bounds.GRID_CELLS`` (from the lengths alone: nothing is allocated)."""
  n = math.prod(int(v) for v in lengths.values())
  if not B.GRID_CELLS.ok(n):
    grid = " x ".join(f"{v} {k}" for k, v in lengths.items())
    raise ConfigError(f"{key} = {grid}: {n} cells, must be {B.GRID_CELLS.allowed()}")
  return n


def defaults(base: SP.RunSpec):
  """The Params of ``base``'s controller and muscle files (what axis values are checked
  against: their leaves' shapes)."""
  return resolve(SP.RunSpec(controller=base.controller)).params


def _freeze(v):
  """Lists as tuples, mappings as read-only mappings (of frozen values)."""
  if isinstance(v, Mapping):
    return types.MappingProxyType({str(k): _freeze(x) for k, x in v.items()})
  if isinstance(v, (list, tuple)):
    return tuple(_freeze(x) for x in v)
  return v


def _plain(v):
  if isinstance(v, Mapping):
    return {k: _plain(x) for k, x in v.items()}
  return [_plain(x) for x in v] if isinstance(v, tuple) else v


@dataclasses.dataclass(frozen=True)
class BatchSpec:
  """A grid of runs: ``base`` with every combination of the ``axes`` values (name -> values,
  C order, last fastest). Checked at construction: the grid's size (``bounds.GRID_CELLS``)
  before anything else, then every value (:func:`check_value`)."""
  base: SP.RunSpec = SP.RunSpec()
  axes: Mapping[str, tuple] = dataclasses.field(default_factory=dict)

  def __post_init__(self):
    if not isinstance(self.base, SP.RunSpec):
      raise ConfigError(f"base = {self.base!r}: must be a RunSpec")
    if not isinstance(self.axes, Mapping):
      raise ConfigError(f"axes = {self.axes!r}: must be a mapping of axis name -> values")
    lengths = {}
    for name, vals in self.axes.items():
      check(isinstance(name, str) and name != "", "axes", name, "axis names are strings")
      check(isinstance(vals, (list, tuple, np.ndarray)) and len(vals) > 0, f"axes.{name}",
            vals, "must be a non-empty list of values")
      lengths[name] = len(vals)
    check_grid(lengths)
    axes = types.MappingProxyType({k: tuple(_freeze(v) for v in vals)
                                   for k, vals in self.axes.items()})
    object.__setattr__(self, "axes", axes)
    if SEED in axes and self.base.seed:
      raise ConfigError(f"seed = {self.base.seed!r}: a batch with a seed axis needs the base "
                        "seed 0")
    p = defaults(self.base)
    for name, vals in axes.items():
      for v in vals:
        if isinstance(v, Mapping):
          for k, x in v.items():
            check(k not in (SEED, RULE), f"axes.{name}", _plain(v),
                  f"a mapping sets parameters by dotted name, not {k!r}")
            check_value(k, _plain(x), p)
        else:
          check(name != SEED and name != RULE or not isinstance(v, tuple), name, _plain(v),
                "must be a single value")
          check_value(name, _plain(v), p)

  @property
  def names(self) -> tuple[str, ...]:
    return tuple(self.axes)

  @property
  def shape(self) -> tuple[int, ...]:
    return tuple(len(v) for v in self.axes.values())

  @property
  def n_cells(self) -> int:
    return math.prod(self.shape)

  def index(self, i: int) -> tuple[int, ...]:
    """The axis indices of cell ``i`` (C order)."""
    check(isinstance(i, (int, np.integer)) and 0 <= i < self.n_cells, "cell", i,
          f"must be an integer in [0, {self.n_cells})")
    return tuple(int(j) for j in np.unravel_index(int(i), self.shape)) if self.shape else ()

  def cells(self) -> list[tuple[int, ...]]:
    """Every cell as its tuple of axis indices, C order (last axis fastest)."""
    return list(itertools.product(*[range(n) for n in self.shape]))

  def values(self, i: int) -> dict[str, Any]:
    """Axis name -> its value in cell ``i`` (lists as lists, mappings as dicts)."""
    return {n: _plain(self.axes[n][j]) for n, j in zip(self.names, self.index(i))}

  def cell(self, i: int) -> SP.RunSpec:
    """The run specification of cell ``i``: ``seed`` sets the individual, a mapping its
    leaves and any other axis its own leaf, as ``fixed`` overrides (resolves to the cell's
    row of :func:`resolve_batch`)."""
    spec = self.base
    for name, v in self.values(i).items():
      if name == SEED:
        spec = spec.replace(seed=int(v))
      elif isinstance(v, dict):
        spec = spec.with_fixed(**v)
      else:
        spec = spec.with_fixed(**{name: v})
    return spec

  def coords(self) -> dict[str, np.ndarray]:
    """Axis name -> its value in every cell (C order); seeds as int64, the rest as
    :func:`axis_coord` labels them."""
    if not self.shape:
      return {}
    idx = np.unravel_index(np.arange(self.n_cells), self.shape)
    return {n: (np.asarray(v, np.int64) if n == SEED else axis_coord(n, v)[0])[idx[a]]
            for a, (n, v) in enumerate(self.axes.items())}


def axis_coord(name: str, vals) -> tuple[np.ndarray, dict]:
  """The coordinate of an axis and its attributes: the values as float64, ``cerebellum.rule``
  as strings; an axis of lists (e.g. ``"cerebellum.y0" = {list = [[-0.1, 0.1], ...]}``) or of
  mappings is labelled by the value's index, its values (JSON) in the attribute ``values``."""
  if name == RULE:
    return np.asarray(vals, dtype=str), {}
  if any(isinstance(v, Mapping) for v in vals):
    return np.arange(len(vals), dtype=float), {"values": json.dumps(
        [{k: np.asarray(x, float).tolist() for k, x in v.items()} for v in vals])}
  if any(isinstance(v, (list, tuple)) for v in vals):
    return np.arange(len(vals), dtype=float), {"values": json.dumps(
        [np.asarray(v, float).tolist() for v in vals])}
  return np.asarray(vals, float), {}


def precision(spec: SP.RunSpec):
  """The context every array of a run or batch of ``spec`` is made in: ``jax.enable_x64``
  with ``model.x64`` (the float64 reference mode)."""
  return jax.enable_x64(bool(spec.model.x64))


def resolve(spec: SP.RunSpec) -> SP.Resolved:
  """``spec.resolve(spec)`` in the spec's precision (:func:`precision`)."""
  with precision(spec):
    return SP.resolve(spec)


class ResolvedBatch(NamedTuple):
  """What the core runs for a slice of a batch: ``params`` leaves have a leading batch axis."""
  hindlimb: Any   # core.model.Hindlimb
  sim: Any        # core.rollout.SimConfig
  params: Any     # core.params.Params of NumPy arrays, leading axis = the batch
  batch: BatchSpec


def resolve_batch(batch: BatchSpec, start: int = 0, stop: int | None = None,
                  size: int | None = None) -> ResolvedBatch:
  """The cells [start, stop) of the grid (C order; default all) as one params pytree of NumPy
  arrays with a leading axis of ``size`` (default stop - start; extra rows repeat the last
  cell), built with array ops in the batch's precision: ``spec.resolve(base)``, then each
  axis's values cast once to the leaf's dtype and shape and gathered by the cells' axis
  indices, then each seed's individual jitter (``spec.apply_individual``: float64 factors on
  the leaves' current values). Row j equals ``spec.resolve(batch.cell(start + j)).params``
  leaf by leaf and dtype by dtype (test)."""
  stop = batch.n_cells if stop is None else stop
  check(isinstance(start, int) and isinstance(stop, int) and 0 <= start < stop <= batch.n_cells,
        "cells", (start, stop), f"must be a slice start < stop of [0, {batch.n_cells}]")
  r = resolve(batch.base)
  base = r.params
  flat = np.arange(start, stop)
  if size is not None and size > len(flat):
    flat = np.concatenate([flat, np.full(size - len(flat), stop - 1)])
  idx = np.unravel_index(flat, batch.shape) if batch.shape else ()
  n = len(flat)
  p = _broadcast(base, n)
  seeds = np.zeros(n, np.int64)
  for a, (name, vals) in enumerate(batch.axes.items()):
    if name == SEED:
      table = np.stack([SP.seed_phase0(v) for v in vals])
      seeds = np.asarray([int(v) for v in vals], np.int64)[idx[a]]
      p = P.set_leaf(p, "phase0", table.astype(np.asarray(base.phase0).dtype)[idx[a]])
    elif name == RULE:  # a named rule sets several cerebellum leaves, as L.apply_rule
      rules = [L.rule_leaves(v) for v in vals]
      p = _set_some(p, {f"cerebellum.{k}": [r.get(k) for r in rules]
                        for k in dict.fromkeys(k for r in rules for k in r)}, idx[a])
    elif any(isinstance(v, Mapping) for v in vals):  # several leaves per value
      p = _set_some(p, {k: [v.get(k) for v in vals]
                        for k in dict.fromkeys(k for v in vals for k in v)}, idx[a])
    else:
      leaf = P.get(base, name)
      table = np.stack([np.broadcast_to(np.asarray(_plain(v)), np.shape(leaf)) for v in vals])
      p = P.set_leaf(p, name, table.astype(np.asarray(leaf).dtype)[idx[a]])
  sd = batch.base.individual_sd
  if sd:
    shapes = {m: np.shape(P.get(base, m)) for m in SP.INDIVIDUAL_PARAMS}
    fac = {int(s): SP.individual_factors(int(s), sd, shapes) for s in np.unique(seeds) if s}
    for m in SP.INDIVIDUAL_PARAMS:
      leaf = np.asarray(P.get(p, m))
      f = np.stack([fac[int(s)][m] if s else np.ones(shapes[m]) for s in seeds])
      new = np.where(_expand(seeds != 0, leaf.ndim), leaf.astype(np.float64) * f, leaf)
      p = P.set_leaf(p, m, new.astype(leaf.dtype))
  return ResolvedBatch(r.hindlimb, r.sim, p, batch)


def _broadcast(params, n: int):
  return jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), params)


def _set_some(p, leaves: dict[str, list], idx: np.ndarray):
  """Sets each leaf (dotted name -> one value per axis value, None = unchanged) in the cells
  whose axis index is ``idx``."""
  for name, per_value in leaves.items():
    cur = np.asarray(P.get(p, name))  # (n, ...): the cells' values so far
    sets = np.asarray([v is not None for v in per_value])[idx]
    table = np.stack([np.broadcast_to(np.asarray(_plain(v) if v is not None else 0),
                                      cur.shape[1:]) for v in per_value]).astype(cur.dtype)
    p = P.set_leaf(p, name, np.where(_expand(sets, cur.ndim), table[idx], cur))
  return p


def _expand(mask: np.ndarray, ndim: int) -> np.ndarray:
  return mask.reshape(mask.shape + (1,) * (ndim - 1))
