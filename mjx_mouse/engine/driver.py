"""The compiled device side of a batch of runs (or of one run): init, rollout segments (state
donated), the fetch of the recorder buffers, and the streaming of strides out of the
recorder's ring between segments; one driver for the sweep's chunks and for a single long run
(:func:`runner`).

Long protocols (``sim.segment_s`` > 0): the segments are ``segment_s`` long and the recorder on
the device is a ring of ``stream_strides`` per leg; after each segment the host copies the new
strides out (:class:`StrideSink`) and the ring releases their slots (``recorder.release``), so
the device memory per simulation does not depend on the protocol's length; the host keeps
``max_strides`` per leg. The physics steps are the same as in one scan.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_mouse.analysis.cells import RECORDER_FIELDS
from mjx_mouse.core import recorder as REC, rollout as R

SEGMENT_STEPS = 4000  # physics steps per device call without streaming (1 s at 0.25 ms)
FETCH = RECORDER_FIELDS + ("overflow",)  # what comes back of a chunk's recorder


class StrideSink:
  """The host side of streaming: buffers of ``max_strides`` per leg, filled from the device
  ring after each segment (:meth:`drain`, whose result the caller passes to
  ``recorder.release``)."""

  def __init__(self, max_strides: int):
    self.max_strides = max_strides
    self.host = None

  def drain(self, rec) -> np.ndarray:
    """Copies the new strides of ``rec`` (a NumPy ``RecorderState``, leading batch axes) out;
    returns the new ``n_drained``."""
    if self.host is None:
      self.host = {b: np.full(rec.td_t.shape[:-1] + (self.max_strides,), np.nan, rec.td_t.dtype)
                   for b in REC.BUFFERS}
    return drain(rec, self.host)

  def recorder(self, rec):
    """``rec`` (NumPy, after the last drain) with the host buffers: the layout of an
    unsegmented run; ``overflow`` also where a leg made more strides than ``max_strides``."""
    full = np.asarray(rec.n_td) > self.max_strides
    return rec._replace(**self.host, overflow=np.asarray(rec.overflow) | np.any(full, axis=-1))


def drain(rec, host: dict) -> np.ndarray:
  """Copies the strides ``n_drained`` .. ``n_td - 1`` of the device ring ``rec`` (NumPy, leading
  batch axes) into the host buffers (index = stride number, those past their length dropped);
  returns the new ``n_drained``: every stride but the latest of each leg, which may still get
  its liftoff and learning values (it is copied again next time)."""
  k = rec.td_t.shape[-1]
  cap = next(iter(host.values())).shape[-1]
  lo = np.asarray(rec.n_drained).reshape(-1)
  hi = np.asarray(rec.n_td).reshape(-1)
  width = int(np.max(hi - lo, initial=0))
  if width > 0:
    j = lo[:, None] + np.arange(width)[None, :]
    ok = (j < hi[:, None]) & (j < cap)
    rows = np.broadcast_to(np.arange(lo.size)[:, None], j.shape)[ok]
    j = j[ok]
    for b in REC.BUFFERS:
      dst = host[b].reshape(-1, cap)
      dst[rows, j] = np.asarray(getattr(rec, b)).reshape(-1, k)[rows, j % k]
  n_new = np.maximum(np.asarray(rec.n_td) - 1, np.asarray(rec.n_drained))
  return np.maximum(n_new, 0).astype(np.int32)


def segment_steps(hl, sim) -> int:
  """Physics steps per segment: ``sim.segment_s`` while streaming, else :data:`SEGMENT_STEPS`
  (at most the run's steps)."""
  n = sim.n_steps(hl.timestep)
  stream = sim.events and sim.segment_s > 0
  return max(1, min(n, round(sim.segment_s / hl.timestep) if stream else SEGMENT_STEPS))


class Driver:
  """Compiled once (ahead of time) for params shaped as ``like`` (leaves or ShapeDtypeStructs;
  of one run; with ``batch``, a leading axis of that many runs is added, vmapped and, with ``shard``, split over the
  local devices on that axis); ``steps`` physics steps per segment (default
  :func:`segment_steps`). ``compile_s`` and ``memory`` (XLA's buffer assignment per call) say
  what compiling cost."""

  def __init__(self, hl, sim, like, batch: int | None = None, shard: bool = True,
               steps: int | None = None):
    n = sim.n_steps(hl.timestep)
    self.stream = sim.events and sim.segment_s > 0
    self.max_strides = sim.max_strides
    self.trace = sim.record_every > 0
    seg = min(n, steps) if steps else segment_steps(hl, sim)
    self.segments = [seg] * (n // seg) + ([n % seg] if n % seg else [])
    self.steps = n
    self.batched = batch is not None
    vm = jax.vmap if batch is not None else (lambda f: f)
    if batch is not None and shard:
      mesh = jax.sharding.Mesh(np.array(jax.local_devices()), ("batch",))
      self.shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
      one = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
      sh = self.shard  # every batched input and output split on the batch axis
      jit = lambda f, i, o, **kw: jax.jit(f, in_shardings=i, out_shardings=o, **kw)
    else:
      self.shard = sh = one = None
      jit = lambda f, i, o, **kw: jax.jit(f, **kw)

    def roll(m):
      f = vm(functools.partial(R.rollout, hl, dataclasses.replace(sim, duration=m * hl.timestep)))

      def g(p, st):
        st, trace = f(p, st)
        return (st, jnp.max(st.step)) + ((trace,) if self.trace else ())
      return g

    init = jit(vm(lambda p: R.init(hl, p, sim)), sh, sh)
    rolls = {m: jit(roll(m), (sh, sh), (sh, one) + ((sh,) if self.trace else ()),
                    donate_argnums=1) for m in set(self.segments)}
    fetch = jit(lambda st: ({k: getattr(st.recorder, k) for k in FETCH}, st.finite), sh, sh)
    release = jit(lambda st, k: st._replace(recorder=vm(REC.release)(st.recorder, k)),
                  (sh, sh), sh, donate_argnums=0)
    lead = (batch,) if batch is not None else ()
    spec = jax.tree.map(lambda x: jax.ShapeDtypeStruct(lead + tuple(np.shape(x)),
                                                       np.dtype(x.dtype), sharding=sh), like)
    t = time.perf_counter()
    self.init = init.lower(spec).compile()
    st_spec = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sh),
                           jax.eval_shape(init, spec))
    self.roll = {m: f.lower(spec, st_spec).compile() for m, f in rolls.items()}
    self.fetch = fetch.lower(st_spec).compile()
    if self.stream:
      n_spec = jax.ShapeDtypeStruct(lead + (2,), np.int32, sharding=sh)
      self.release = release.lower(st_spec, n_spec).compile()
    self.compile_s = time.perf_counter() - t
    self.memory = {}  # XLA's buffer assignment per call: arguments + outputs + temporaries
    for name, c in [("init", self.init), ("segment", self.roll[seg])]:
      try:
        m = c.memory_analysis()
        self.memory[name] = int(m.argument_size_in_bytes + m.output_size_in_bytes
                                + m.temp_size_in_bytes - m.alias_size_in_bytes)
      except Exception:  # noqa: BLE001 - a backend without the analysis
        pass

  def _put(self, x):
    return jax.device_put(x, self.shard) if self.shard is not None else jax.device_put(x)

  def _segments(self, p, on_segment):
    """Init, then every segment enqueued in order; while streaming each waits for its strides
    to reach the host and their slots to be freed. Returns (state, sink, last host copy of the
    recorder, traces)."""
    st = self.init(p)
    sink = StrideSink(self.max_strides) if self.stream else None
    last, traces = None, []
    for s in self.segments:
      st, tick, *trace = self.roll[s](p, st)
      on_segment(tick)
      if trace:
        traces.append(jax.device_get(trace[0]))
      if sink is not None:  # waits for the segment: its strides to the host, their slots freed
        last = jax.device_get(st.recorder)
        st = self.release(st, self._put(sink.drain(last)))
    return st, sink, last, traces

  def dispatch(self, params_host, on_segment=lambda tick: None):
    """Enqueues one batch; returns (recorder buffers :data:`FETCH`, finite) as device arrays
    (host arrays while streaming).

    ``on_segment(tick)`` gets, as each rollout segment is enqueued, a scalar that becomes ready
    when that segment is done (progress). On the CPU enqueuing returns at once; on the GPU
    (measured on an H100) each call returned only when its computation was about done, so the
    sweep calls this in its own thread. The outputs' device-to-host copies are requested here,
    before anything later is enqueued."""
    st, sink, last, _ = self._segments(self._put(params_host), on_segment)
    if sink is None:
      out = self.fetch(st)
    else:  # the last copy holds every stride: the release after it only clears copied slots
      rec = sink.recorder(last)
      out = ({k: getattr(rec, k) for k in FETCH}, st.finite)
    for leaf in jax.tree.leaves(out):
      if isinstance(leaf, jax.Array):
        leaf.copy_to_host_async()
    return out

  def run(self, params):
    """The final state and the trace (the segments' traces concatenated, or None); while
    streaming the state's recorder is a NumPy ``RecorderState`` with buffers of
    ``max_strides`` (the layout of an unsegmented run)."""
    st, sink, last, traces = self._segments(self._put(params), lambda tick: None)
    trace = None
    if traces:
      axis = 1 if self.batched else 0
      trace = jax.tree.map(lambda *xs: np.concatenate(xs, axis=axis), *traces)
    if sink is not None:
      st = st._replace(recorder=sink.recorder(jax.device_get(st.recorder)))
    return st, trace


def runner(hl, sim, batched: bool = False):
  """``params -> (State, Trace | None)`` over ``sim.duration`` (vmapped over a leading batch
  axis of ``params`` with ``batched``).

  With ``sim.segment_s`` = 0 it is ``jax.jit(partial(rollout, hl, sim))`` (asynchronous). With
  ``segment_s`` > 0 a :class:`Driver` runs the scan in segments of that length, the strides
  streamed out between them: the returned state's recorder is then a NumPy ``RecorderState``
  with buffers of ``max_strides`` (``overflow`` also when a leg made more strides than that),
  its trace the segments' traces concatenated."""
  if sim.segment_s <= 0:
    fn = functools.partial(R.rollout, hl, sim)
    return jax.jit(jax.vmap(fn) if batched else fn)
  dt = hl.timestep
  seg = max(1, int(round(sim.segment_s / dt)))
  if sim.record_every > 0 and seg % sim.record_every:
    raise ValueError(f"segment_s = {sim.segment_s!r}: must be a multiple of the record interval "
                     f"({sim.record_every} steps of {dt} s)")
  drivers = {}

  def run(params):
    key = tuple((np.shape(x), np.dtype(x.dtype)) for x in jax.tree.leaves(params))
    if key not in drivers:
      n = len(jax.tree.leaves(params)[0]) if batched else None
      like = jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x)[1 if batched else 0:],
                                                         np.dtype(x.dtype)), params)
      drivers[key] = Driver(hl, sim, like, batch=n, shard=False, steps=seg)
    return drivers[key].run(params)

  return run
