"""The sweep's Zarr store (mjx_mouse.engine.store) without a simulation: xarray opens it without a
warning (consolidated metadata, kept through attribute updates), regions read back as written."""

import warnings

import numpy as np
import xarray as xr

from mjx_mouse.engine import store as ST


def _store(tmp_path):
  path = tmp_path / ST.NAME
  assert ST.create(path, n_cells=4, chunk=2, n_strides=3, metrics=("m",), stride_vars=("s",),
                   coords={"alpha": np.array([0.1, 0.2, 0.3, 0.4])}, attrs={"run": 1})
  assert not ST.create(path, n_cells=4, chunk=2, n_strides=3, metrics=("m",),
                       stride_vars=("s",), coords={"alpha": np.zeros(4)}, attrs={})
  return path


def test_xarray_opens_the_store_without_a_warning_after_writes_and_attribute_updates(tmp_path):
  path = _store(tmp_path)
  ST.write_region(path, 2, {"status": np.zeros(2, np.int8), "m": np.array([1.0, 2.0]),
                            "s": np.ones((2, 2, 3))})
  ST.set_attrs(path, {"done": True})
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    ds = xr.open_zarr(str(path))
  assert ds.attrs == {"run": 1, "done": True}
  np.testing.assert_array_equal(ds["status"].values, [-1, -1, 0, 0])
  np.testing.assert_array_equal(ds["m"].values, [np.nan, np.nan, 1.0, 2.0])
  np.testing.assert_array_equal(ds["alpha"].values, [0.1, 0.2, 0.3, 0.4])
  assert ST.attrs(path)["done"] is True


def test_a_region_reads_back_and_its_checksums_change_with_its_values(tmp_path):
  path = _store(tmp_path)
  assert ST.chunk_cells(path) == 2
  ST.write_region(path, 0, {"m": np.array([3.0, 4.0])})
  before = ST.checksums(path, ["m"], 0, 2)
  np.testing.assert_array_equal(ST.read_region(path, 0, 2, ["m"])["m"], [3.0, 4.0])
  ST.write_region(path, 0, {"m": np.array([3.0, 5.0])})
  assert ST.checksums(path, ["m"], 0, 2) != before
  flat = ST.open_flat(path)
  np.testing.assert_array_equal(flat["m"].values[:2], [3.0, 5.0])
