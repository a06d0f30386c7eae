"""Long protocols: the recorder's ring with strides streamed out between segments of the scan
(``engine.driver.runner`` with ``segment_s`` > 0). Memory on the device does not depend on the
protocol's length or on how many strides the host keeps; streamed results equal one scan value
by value; short-protocol results equal main's (f4bfaf4) value by value."""

import dataclasses
import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.config import spec as SP
from mjx_mouse.core import recorder
from mjx_mouse.core import rollout as R
from mjx_mouse.engine import driver as D
from mjx_mouse.paths import CONTROLLERS_DIR

# Every test here compiles and runs closed-loop rollouts or sweeps (segments, long protocols).
pytestmark = pytest.mark.slow

DATA = Path(__file__).parent / "data"
# The references were made with the controller models/controllers/random_search_6_12.toml (same
# values): these tests run with it.
V1 = CONTROLLERS_DIR / "random_search_6_12.toml"
FIELDS = recorder.BUFFERS + ("n_td", "n_lo", "overflow")


def _spec(duration=4.0, rule=None, sim=None, **learning):
  return SP.RunSpec(protocol=SP.ProtocolSpec(duration_s=duration, ratio=2.0, t_split_s=1.0,
                                             t_post_s=duration - 1.0),
                    learning=SP.LearningSpec(enabled=True, rule=rule, **learning), seed=3,
                    sim=sim or SP.SimSpec(max_strides=32))


def _nbytes(tree) -> int:
  return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(tree)))


@pytest.mark.xfail(strict=False, reason="the reference's values depend on the CPU XLA compiled "
                   "for: on a 2-core VM of another CPU model 7 of 64 td_t differ by one physics "
                   "step (0.25 ms), also with the code of 93a8feb; regenerate it on the "
                   "machine that checks it (tests/data/make_rollout_reference.py)")
def test_short_protocols_equal_main_value_by_value():
  """tests/data/rollout_reference_bounded_linear_off.npz: recorder buffers, final qpos and y of three 4-s runs
  (bounded, linear alpha 1, off; 2.0x split, seed 3) computed on main at f4bfaf4
  (tests/data/make_rollout_reference.py): every value is the same."""
  ref = np.load(DATA / "rollout_reference_bounded_linear_off.npz")
  for name, lr in (("bounded", {}), ("linear", dict(e_max=float("inf"), alpha=1.0)),
                   ("off", dict(enabled=False))):
    learning = dict(enabled=True) | lr
    spec = SP.RunSpec(protocol=SP.ProtocolSpec(duration_s=4.0, ratio=2.0, t_split_s=1.0,
                                               t_post_s=3.0),
                      learning=SP.LearningSpec(**learning), seed=3, sim=SP.SimSpec(max_strides=32),
                      controller=SP.ControllerSpec(file=str(V1)))
    r = SP.resolve(spec)
    s, _ = jax.jit(functools.partial(R.rollout, r.hindlimb, r.sim))(r.params)
    for f in FIELDS:
      np.testing.assert_array_equal(np.asarray(getattr(s.recorder, f)), ref[f"{name}.{f}"],
                                    err_msg=f"{name}.{f}")
    np.testing.assert_array_equal(np.asarray(s.data.qpos), ref[f"{name}.qpos"])
    np.testing.assert_array_equal(np.asarray(s.cerebellum.y), ref[f"{name}.cb_y"])


@pytest.mark.xfail(strict=False, reason="the reference's values depend on the CPU XLA compiled "
                   "for: on a 2-core VM of another CPU model 88 of 4096 double_support values "
                   "differ by one physics step (0.25 ms); the same sweeps of c4c513a's code and "
                   "of this code are value-identical there (benchmarks/equivalence.sh); "
                   "regenerate it on the machine that checks it (make_sweep_reference.py)")
def test_default_rule_sweep_equals_main(tmp_path):
  """tests/data/sweep_reference_alpha_seed_individuals.npz: every variable of a 4-cell sweep (the default bounded
  rule, two alphas, individuals' jitter, one chunk; tests/data/make_sweep_reference.py)
  run by main's engine at 1ceaca1, before the learning rules. Every event, stride parameter,
  metric and status is the same here, value by value; the recorded y only to 2 float32 ulps:
  XLA compiles the rules' one graph with other roundings of the update in some cells (here 2
  of the 4096 values, 2 ulps; 9 before cerebellum.update_states kept one product per sum),
  too small to move an event in this sweep."""
  import sys
  sys.path.insert(0, str(DATA))
  from make_sweep_reference import SWEEP
  from mjx_mouse import sweep as S
  p = tmp_path / "s.toml"
  p.write_text(SWEEP.replace("{out}", str(tmp_path / "out")) + f'[controller]\nfile = "{V1}"\n')
  flat = S.open_store(S.run(S.load_config(p), progress=False)).load()
  ref = np.load(DATA / "sweep_reference_alpha_seed_individuals.npz")
  # the stride variables added since the reference: the centre of oscillation (from the same
  # events' positions) and the spatial channel's output (off here: 0 at every recorded stride)
  newer = {"centre_of_oscillation", "y_spatial"}
  assert set(ref.files) == set(flat.data_vars) - newer
  ys = flat["y_spatial"].values
  np.testing.assert_array_equal(np.isfinite(ys), np.isfinite(ref["y"]))
  assert np.all(ys[np.isfinite(ys)] == 0.0)
  np.testing.assert_array_equal(np.isfinite(flat["centre_of_oscillation"].values),
                                np.isfinite(ref["stance_length"]))
  assert np.all(ref["status"] == 0) and np.isfinite(ref["y"]).sum() > 100
  for v in ref.files:
    if v != "y":
      np.testing.assert_array_equal(flat[v].values, ref[v], err_msg=v)
  y, want = flat["y"].values, ref["y"]
  np.testing.assert_array_equal(np.isfinite(y), np.isfinite(want))
  ok = np.isfinite(want)
  np.testing.assert_array_max_ulp(y[ok].astype(np.float32), want[ok].astype(np.float32), maxulp=2)


def test_streamed_run_equals_one_scan_value_by_value():
  """Segments of 0.5 s and a device ring of 8 strides (fewer than the run's ~13 per leg, so
  slots are reused) give the same strides, counts and final state as one scan; traces too."""
  one = SP.resolve(_spec(sim=SP.SimSpec(max_strides=64, record_every_s=0.01)))
  seg = SP.resolve(_spec(sim=SP.SimSpec(max_strides=64, record_every_s=0.01, segment_s=0.5,
                                        stream_strides=8)))
  a, ta = D.runner(one.hindlimb, one.sim)(one.params)
  b, tb = D.runner(seg.hindlimb, seg.sim)(seg.params)
  assert int(np.max(a.recorder.n_td)) > 8 and not bool(b.recorder.overflow)
  assert b.recorder.td_t.shape == (2, 64)
  for f in FIELDS:
    np.testing.assert_array_equal(np.asarray(getattr(a.recorder, f)),
                                  np.asarray(getattr(b.recorder, f)), err_msg=f)
  np.testing.assert_array_equal(np.asarray(a.data.qpos), np.asarray(b.data.qpos))
  np.testing.assert_array_equal(np.asarray(a.cerebellum.x), np.asarray(b.cerebellum.x))
  for x, y in zip(jax.tree.leaves(ta), jax.tree.leaves(tb)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_device_memory_is_flat_in_protocol_length_and_host_capacity():
  """While streaming, the device state holds a ring of ``stream_strides``: its size does not
  change with the host's ``max_strides`` (512 or 8192) or the duration (3 s or 900 s), and the
  compiled segments are the same (one length); without streaming the buffers are on the device
  (the check can fail)."""
  def device_bytes(max_strides, duration, segment_s):
    r = SP.resolve(_spec(duration=duration, sim=SP.SimSpec(max_strides=max_strides,
                                                           segment_s=segment_s)))
    return _nbytes(jax.eval_shape(lambda p: R.init(r.hindlimb, p, r.sim), r.params)), r
  b1, r1 = device_bytes(512, 3.0, 1.0)
  b2, r2 = device_bytes(8192, 900.0, 1.0)
  assert b1 == b2
  n1, _ = device_bytes(512, 3.0, 0.0)
  n2, _ = device_bytes(8192, 3.0, 0.0)
  assert n2 > n1 > b1
  # the one compiled segment: same length, same argument and temporary sizes
  mem = []
  for r in (r1, r2):
    seg = dataclasses.replace(r.sim, duration=1.0)
    state = R.init(r.hindlimb, r.params, r.sim)
    c = jax.jit(functools.partial(R.rollout, r.hindlimb, seg)).lower(r.params, state).compile()
    m = c.memory_analysis()
    mem.append((m.argument_size_in_bytes, m.output_size_in_bytes, m.temp_size_in_bytes))
  assert mem[0] == mem[1]


def test_ring_holds_4500_strides_per_leg_through_a_small_device_buffer():
  """4500 synthetic strides per leg (1 ms steps, 8-step cycle) through the recorder with a ring
  of 64 slots, drained every 400 steps as ``engine.driver`` does: every stride reaches the
  host buffer of 5000 with its own touchdown and liftoff time, no overflow."""
  cycle = np.array([[1, 1], [1, 0], [1, 0], [1, 1], [1, 1], [0, 1], [0, 1], [1, 1]], bool)
  n_strides, seg = 4500, 400  # 50 strides per segment, within the ring of 64
  contact = np.tile(cycle, (n_strides + 1, 1))
  steps = len(contact)

  @jax.jit
  def segment(rec, start):
    def body(r, i):
      r, _, _ = recorder.step(r, jnp.asarray(contact_dev)[i], i.astype(jnp.float32) * 1e-3,
                              jnp.zeros(2), 1)
      return r, None
    return jax.lax.scan(body, rec, start + jnp.arange(seg))[0]

  contact_dev = jnp.asarray(np.concatenate([contact, np.zeros((seg, 2), bool)]))
  rec = recorder.init(64)
  sink = D.StrideSink(5000)  # the host side of streaming: 5000 strides per leg
  release = jax.jit(recorder.release)
  for start in range(0, steps, seg):
    rec = segment(rec, jnp.int32(start))
    n_new = sink.drain(jax.device_get(rec))
    rec = release(rec, jnp.asarray(n_new))
  sink.drain(jax.device_get(rec))
  host = sink.host
  assert host["td_t"].shape == (2, 5000) and host["td_t"].dtype == np.float32
  assert not bool(rec.overflow) and rec.td_t.shape == (2, 64)
  n = np.asarray(rec.n_td)
  assert np.all(n >= n_strides)
  td = host["td_t"][:, :n_strides]
  assert np.all(np.isfinite(td))
  np.testing.assert_allclose(np.diff(td[:, 1:], axis=1), 8e-3, atol=2e-5)  # a stride per 8 steps
  lo = host["lo_t"][:, :n_strides]
  assert np.all(np.isfinite(lo)) and np.all(lo > td)
  # the same ring without draining keeps only its first 64 strides and flags the rest
  rec = segment(segment(recorder.init(64), jnp.int32(0)), jnp.int32(seg))  # 100 strides
  assert bool(rec.overflow) and np.all(np.isfinite(np.asarray(rec.td_t)))


def test_bad_stream_settings_are_refused():
  from mjx_mouse.config.errors import ConfigError
  with pytest.raises(ConfigError, match="sim.segment_s = -1.0: must be >= 0"):
    SP.SimSpec(segment_s=-1.0)
  with pytest.raises(ConfigError, match="sim.stream_strides = 1: must be >= 2"):
    SP.SimSpec(stream_strides=1)
  r = SP.resolve(_spec(sim=SP.SimSpec(segment_s=0.0105, record_every_s=0.01)))
  with pytest.raises(ValueError, match="segment_s = 0.0105: must be a multiple of the record"):
    D.runner(r.hindlimb, r.sim)


def test_streamed_sweep_equals_the_sweep_in_one_piece(tmp_path):
  """The sweep engine with ``[sim] segment_s`` (segments of 0.5 s, a device ring of 6 strides
  per leg, fewer than a cell's ~15 in tests/test_sweep.py's 5-s protocol) stores the same
  dataset as with its 4000-step segments without streaming, value by value; a list-valued axis
  is labelled by the value's index."""
  import json
  from mjx_mouse import sweep as S
  from conftest import sweep_config as _config
  ds = {}
  for name, sim in (("whole", ""), ("streamed", "[sim]\nsegment_s = 0.5\nstream_strides = 6\n")):
    cfg = S.load_config(_config(tmp_path, name, **{
        "[fixed]": sim + "[fixed]", "chunk_memory_mb = 0.3": "chunk_memory_mb = 1.0",
        '"protocol.ratio" = { list = [1.5, 2.0] }': '"protocol.ratio" = { list = [2.0] }',
        '"cerebellum.alpha" = { log = [0.1, 1.0, 2] }':
        '"cerebellum.y0" = { list = [[-0.02, 0.02], 0.0] }'}))
    assert S.plan(cfg)["n_chunks"] == 1  # one batch of both cells in each (batch composition)
    log = []
    ds[name] = S.load(S.run(cfg, progress=False, log=log.append))
    if sim:
      assert any("strides streamed out after each (device ring 6 per leg)" in s for s in log), log
  a, b = ds["whole"], ds["streamed"]
  assert np.all(a["status"].values == 0)
  assert int(np.isfinite(a["t_touchdown"].values).sum(axis=-1).max()) > 6  # the ring was reused
  assert set(a.data_vars) == set(b.data_vars)
  for v in a.data_vars:
    np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
  assert a["cerebellum.y0"].values.tolist() == [0.0, 1.0]
  assert json.loads(b["cerebellum.y0"].attrs["values"]) == [[-0.02, 0.02], 0.0]
