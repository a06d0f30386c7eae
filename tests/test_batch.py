"""BatchSpec: one run is a batch of one, the grid's size is refused before anything is
allocated, axes of mappings set several leaves per value."""

import time

import jax
import numpy as np
import pytest

from mjx_mouse.config import batch as BA, spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import params as P

from conftest import sweep_config as _config


def _assert_rows_equal(batch_params, i, params):
  for name in P.leaf_names(params):
    a, b = np.asarray(P.get(batch_params, name))[i], np.asarray(P.get(params, name))
    assert a.dtype == b.dtype and a.shape == b.shape, name
    np.testing.assert_array_equal(a, b, err_msg=name)


@pytest.mark.parametrize("base", [
    SP.RunSpec(),
    SP.RunSpec(protocol=SP.ProtocolSpec(ratio=2.0, t_split_s=1.0, t_post_s=2.0, duration_s=3.0),
               seed=3, individual_sd=0.05, fixed=(("cpg.omega", 17.0),)),
    SP.RunSpec(model=SP.ModelSpec(x64=True), seed=2, individual_sd=0.1)])
def test_a_batch_without_axes_is_one_run(base):
  batch = BA.BatchSpec(base)
  assert batch.n_cells == 1 and batch.shape == () and batch.cell(0) == base
  r = BA.resolve_batch(batch)
  want = BA.resolve(base)
  assert r.sim == want.sim and r.hindlimb is want.hindlimb
  assert all(np.shape(x)[0] == 1 for x in jax.tree.leaves(r.params))
  _assert_rows_equal(r.params, 0, want.params)
  if base.model.x64:
    assert r.params.cpg.omega.dtype == np.float64


def test_a_grid_too_large_is_refused_from_its_lengths_before_allocation(tmp_path):
  axes = {"protocol.ratio": [1.5] * 1000, "cerebellum.alpha": [0.1] * 1000, "seed": [0] * 1000}
  t = time.perf_counter()
  with pytest.raises(ConfigError) as e:
    BA.BatchSpec(SP.RunSpec(), axes)
  msg = str(e.value)
  assert msg == ("axes = 1000 protocol.ratio x 1000 cerebellum.alpha x 1000 seed: 1000000000 "
                 "cells, must be an integer >= 1 and <= 10000000")
  # the sweep file: refused from the axis kinds' lengths, before any value is generated
  path = _config(tmp_path, **{'"cerebellum.alpha" = { log = [0.1, 1.0, 2] }':
                              '"cerebellum.alpha" = { log = [0.1, 1.0, 1000000] }\n'
                              'seed = { linear = [0, 1, 1000] }'})
  from mjx_mouse import sweep as S
  with pytest.raises(ConfigError) as e:
    S.load_config(path)
  assert str(e.value).startswith("axes = 2 protocol.ratio x 1000000 cerebellum.alpha x 1000 "
                                 "seed: 2000000000 cells") and "\n" not in str(e.value)
  assert time.perf_counter() - t < 1.0


def test_an_axis_of_mappings_sets_several_leaves_per_value():
  base = SP.RunSpec(protocol=SP.ProtocolSpec(duration_s=2.0))
  points = [{"cpg.omega": 15.0, "cpg.hip_threshold": 0.1}, {"cpg.omega": 18.0}]
  speeds = [{"protocol.base_speed": 0.1}, {"protocol.base_speed": 0.15}]
  batch = BA.BatchSpec(base, {"point": points, "speed": speeds, "seed": [0, 4]})
  assert batch.shape == (2, 2, 2) and batch.values(5) == {"point": points[1], "speed": speeds[0],
                                                          "seed": 4}
  assert batch.cell(5) == base.with_fixed(**{"cpg.omega": 18.0, "protocol.base_speed": 0.1}
                                          ).replace(seed=4)
  p = BA.resolve_batch(batch).params
  for i in range(batch.n_cells):
    _assert_rows_equal(p, i, SP.resolve(batch.cell(i)).params)
  default = float(SP.resolve(base).params.cpg.hip_threshold)
  np.testing.assert_array_equal(np.asarray(p.cpg.hip_threshold),
                                np.float32([0.1] * 4 + [default] * 4))
  coord, attrs = BA.axis_coord("point", batch.axes["point"])
  assert coord.tolist() == [0.0, 1.0] and "cpg.hip_threshold" in attrs["values"]
  with pytest.raises(ConfigError, match=r"^cpg.omega = 900.0: must be >= 0.001 and <= 200"):
    BA.BatchSpec(base, {"point": [{"cpg.omega": 900.0}]})
  with pytest.raises(ConfigError, match=r"^cpg.nope = 1.0: unknown parameter"):
    BA.BatchSpec(base, {"point": [{"cpg.nope": 1.0}]})
