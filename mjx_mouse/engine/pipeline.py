"""Running a sweep: one dispatcher thread enqueues the chunks on the device (their params from
``config.batch.resolve_batch``, the rollout in segments: ``engine.driver``), at most
:data:`IN_FLIGHT` ahead of the host; the host analyses chunk k (``analysis.cells``, in worker
processes on an accelerator's host) and writes it into its region of ``OUTPUT/results.zarr``
(``engine.store``) while chunk k+1 computes, then marks it done (``engine.resume``: its
timeline and the checksums of its region). A timeline line is logged per chunk and the run's
wall time split at the end (also in ``OUTPUT/timing/`` and, once complete, the store's
attributes).
"""

from __future__ import annotations

import concurrent.futures
import json
import math
import multiprocessing
import os
import queue
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from mjx_mouse.analysis import cells as AC
from mjx_mouse.config.batch import precision, resolve_batch
from mjx_mouse.config.tables import check
from mjx_mouse.engine import provenance, resume as RS, store as ST
from mjx_mouse.engine.driver import FETCH, Driver
from mjx_mouse.engine.plan import plan

IN_FLIGHT = 2  # chunks enqueued on the device and not yet fetched by the host


def analysis_workers() -> int:
  """Worker processes of the host analysis: ``MJX_MOUSE_ANALYSIS_WORKERS`` if set; else none
  on the CPU backend (the device computation uses the host's cores; the analysis runs in the
  main process, beside it), else the host's cores less two (the dispatcher and the writer)."""
  env = os.environ.get("MJX_MOUSE_ANALYSIS_WORKERS")
  if env is not None:
    n = int(env)
    check(n >= 0, "MJX_MOUSE_ANALYSIS_WORKERS", env, "must be an integer >= 0")
    return n
  if jax.default_backend() == "cpu":
    return 0
  try:
    cores = len(os.sched_getaffinity(0))
  except AttributeError:
    cores = os.cpu_count() or 1
  return max(0, min(32, cores - 2))


def run(sweep, resume: bool = False, progress: bool = True, stop_after: int | None = None,
        process: tuple[int, int] | None = None, pl: dict | None = None, log=None) -> Path:
  """Runs every missing chunk of this process's share of ``sweep`` (a ``SweepSpec``) into
  ``OUTPUT/results.zarr``; returns the store once every chunk of the sweep is in it (else the
  output directory).

  Per chunk: its params are built as arrays (``resolve_batch``), the rollout runs in segments
  (progress), the recorder buffers come back and the host analyses them (``analysis.cells``:
  status, metrics, per-stride parameters; in :func:`analysis_workers` processes); the next
  chunk is enqueued by a dispatcher thread before the host fetches and writes the last one, so
  the device keeps computing while the host analyses and writes. Each chunk's region of the
  store is written, then its marker ``chunks/chunk_K.done`` (its timeline and checksums); a
  killed sweep rerun with ``resume`` checks every marked region against its checksums (a
  region whose files no longer match is named on stderr and recomputed) and computes only the
  chunks without a valid marker.

  ``process = (index, count)`` (default ``(jax.process_index(), jax.process_count())``, i.e.
  the ``jax.distributed`` job, or (0, 1)): this process takes chunks k with
  k % count == index. Processes share nothing but the output directory (a shared file system
  past one host); whichever finishes last writes the final attributes. Runs inside the
  sweep's precision (float64 with ``[model] x64 = true``); ``pl``: a plan the caller printed.
  """
  with precision(sweep.spec):
    return _SweepRun(sweep, resume, process, pl).run(progress, stop_after, log)


def _fmt_s(x: float) -> str:
  return f"{x:7.1f} s"


class _SweepRun:
  """One process's run of a sweep: its output, chunks, workers, driver and timeline."""

  def __init__(self, sweep, resume: bool, process, pl):
    self.t0 = time.perf_counter()
    self.sweep = sweep
    index, count = process or (jax.process_index(), jax.process_count())
    check(isinstance(count, int) and count >= 1, "process count", count,
          "must be an integer >= 1")
    check(isinstance(index, int) and 0 <= index < count, "process index", index,
          f"must be an integer in [0, {count})")
    self.index, self.count = index, count
    self.pl = pl = pl or plan(sweep)
    self.out = RS.check_output(sweep, pl, resume, (index, count))
    self.path = self.out / ST.NAME
    self.chunk, self.n_chunks = RS.layout(self.out, pl)
    self.mine = [k for k in range(self.n_chunks) if k % count == index]

  def cells_of(self, k: int) -> int:
    return min(self.pl["n_cells"], (k + 1) * self.chunk) - k * self.chunk

  def bounds(self, k: int) -> tuple[int, int]:
    return k * self.chunk, k * self.chunk + self.cells_of(k)

  def prepare(self) -> list[int]:
    """Creates the output (config, store) and checks the marked chunks of this process; returns
    the chunks to compute."""
    out, sweep, pl = self.out, self.sweep, self.pl
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    config = out / "config.toml"
    if not config.exists():
      config.write_text(sweep.text)
    ST.create(self.path, n_cells=pl["n_cells"], chunk=self.chunk, n_strides=pl["sim"].max_strides,
              metrics=AC.METRICS, stride_vars=AC.STRIDE_VARS, coords=sweep.batch.coords(),
              attrs=provenance.sweep_attrs(sweep, pl, self.chunk),
              status_meaning=provenance.STATUS_MEANING)
    for k in self.mine:  # --resume keeps only regions that read back as written; the rest is redone
      if RS.marker(out, k).exists():
        try:
          RS.check_chunk(out, k, *self.bounds(k))
        except RS.ChunkError as e:
          print(f"sweep: {out / 'chunks'}/{e}; recomputing it", file=sys.stderr, flush=True)
          RS.marker(out, k).unlink()
    return [k for k in self.mine if not RS.marker(out, k).exists()]

  def run(self, progress: bool, stop_after: int | None, log) -> Path:
    todo = self.prepare()
    done_before = sum(self.cells_of(k) for k in self.mine if k not in todo)
    if stop_after is not None:
      todo = todo[:stop_after]
    if not todo:
      return finish(self.out, self.n_chunks, time.perf_counter() - self.t0)
    self.say = (lambda s: tqdm.write(s)) if progress else (log or (lambda s: None))
    n_dev = jax.local_device_count()
    self.batch = math.ceil(self.chunk / n_dev) * n_dev
    self.start_workers()
    self.driver = Driver(self.pl["hindlimb"], self.pl["sim"], self.pl["base"], self.batch)
    self.timing = self.timing_head(n_dev)
    self.say_compiled(n_dev)
    self.check_workers()
    n_mine = sum(self.cells_of(k) for k in self.mine)
    steps = self.driver.steps
    desc = self.sweep.name + (f" [process {self.index}/{self.count}]" if self.count > 1 else "")
    self.bar = tqdm(total=n_mine * steps, initial=done_before * steps, unit="env-step",
                    unit_scale=True, disable=not progress,
                    mininterval=1.0 if sys.stderr.isatty() else 30.0, desc=desc)
    self.lock = threading.Lock()
    self.events: dict[int, dict] = {}
    self.slots = threading.Semaphore(IN_FLIGHT)  # chunks enqueued and not yet fetched
    self.abort = threading.Event()
    try:
      timeline = self.pipeline(todo)
    finally:
      if self.pool is not None:
        self.pool.shutdown(wait=False, cancel_futures=True)
    self.bar.close()
    wall = time.perf_counter() - self.t0
    self.write_timing(timeline, wall)
    return finish(self.out, self.n_chunks, wall)

  # --- host analysis workers ---------------------------------------------------------------

  def start_workers(self) -> None:
    """Starts the analysis worker processes (they start while the driver compiles)."""
    self.workers = analysis_workers()
    self.pool, self.warm = None, []
    if self.workers:
      self.pool = concurrent.futures.ProcessPoolExecutor(
          self.workers, mp_context=multiprocessing.get_context("spawn"))
      self.warm = [self.pool.submit(AC.warm_up) for _ in range(self.workers)]

  def check_workers(self) -> None:
    """Falls back to analysing in this process if the workers did not start."""
    if self.pool is None:
      return
    concurrent.futures.wait(self.warm)
    bad = next((f.exception() for f in self.warm if f.exception() is not None), None)
    if bad is not None:  # e.g. a script without an `if __name__ == "__main__":` guard
      self.say(f"note: the analysis worker processes did not start ({type(bad).__name__}: "
               f"{str(bad).splitlines()[0] if str(bad) else ''}); analysing in this process")
      self.pool.shutdown(wait=False, cancel_futures=True)
      self.pool, self.workers = None, 0
      self.timing["analysis_workers"] = 0

  def analyse(self, rec, finite, pr) -> tuple[dict, float]:
    n, duration = len(finite), self.sweep.spec.protocol.duration_s
    args = lambda a, b: ({f: rec[f][a:b] for f in FETCH}, finite[a:b], pr["fast"][a:b],
                         pr["t_split"][a:b], pr["t_post"][a:b], pr["e_max"][a:b], duration)
    if self.pool is None:
      return AC.timed_analyse_batch(*args(0, n))
    parts = [self.pool.submit(AC.timed_analyse_batch, *args(a, b))
             for a, b in AC.slices(n, 4 * self.workers)]
    done = [f.result() for f in parts]
    return AC.merge([r for r, _ in done]), sum(c for _, c in done)

  # --- the chunks: enqueued by the dispatcher thread, finished by the host ----------------

  def pipeline(self, todo: list[int]) -> list[dict]:
    """One dispatcher thread enqueues the chunks in order, at most IN_FLIGHT ahead of the host,
    which fetches, analyses and writes chunk k while chunk k+1 computes."""
    timeline, prev_ready = [], None
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sweep-dispatch") as ex:
      futures = [ex.submit(self.launch, k) for k in todo]
      try:
        for f in futures:
          timeline.append(self.finish_chunk(f.result()))
          prev_ready = self.log_chunk(timeline[-1], prev_ready)
      except BaseException:
        self.abort.set()
        for f in futures:
          f.cancel()
        for _ in range(IN_FLIGHT):
          self.slots.release()
        raise
    return timeline

  def watch(self, k: int, q: queue.SimpleQueue, n: int) -> None:
    """Background, per chunk: waits for each segment in order (progress), then the outputs."""
    for s in self.driver.segments:
      q.get().block_until_ready()
      with self.lock:
        self.bar.update(n * s)
    jax.block_until_ready(q.get())
    self.events[k]["ready"] = time.perf_counter() - self.t0
    self.say(f"chunk {k}: device done {_fmt_s(self.events[k]['ready'])}")

  def launch(self, k: int) -> dict | None:
    """In the dispatcher thread: builds chunk k's params and enqueues it (in the sweep's
    precision: ``jax.enable_x64`` is per thread)."""
    self.slots.acquire()
    if self.abort.is_set():
      return None
    with precision(self.sweep.spec):
      lo, hi = self.bounds(k)
      t = time.perf_counter()
      params = resolve_batch(self.sweep.batch, lo, hi, size=self.batch).params
      ev = self.events[k] = {"params_s": time.perf_counter() - t,
                             "dispatch": time.perf_counter() - self.t0}
      self.say(f"chunk {k}: dispatched {_fmt_s(ev['dispatch'])} (cells {lo}..{hi})")
      q = queue.SimpleQueue()
      th = threading.Thread(target=self.watch, args=(k, q, hi - lo), daemon=True)
      th.start()
      out_tree = self.driver.dispatch(params, on_segment=q.put)
      q.put(out_tree)
      ev["enqueued"] = time.perf_counter() - self.t0
      return {"k": k, "lo": lo, "hi": hi, "out": out_tree, "watcher": th, "params": params}

  def finish_chunk(self, launched: dict) -> dict:
    """Fetches chunk k (waiting for it), analyses it, writes its region and marks it done."""
    k, lo, hi, th = launched["k"], launched["lo"], launched["hi"], launched["watcher"]
    rec_d, fin_d = launched.pop("out")  # the future keeps the dict, not the device arrays
    n = hi - lo
    rec = {f: np.asarray(v)[:n] for f, v in rec_d.items()}  # waits for chunk k
    finite = np.asarray(fin_d)[:n]
    del rec_d, fin_d
    self.slots.release()
    ev = self.events[k]
    ev["fetched"] = time.perf_counter() - self.t0
    th.join()
    ev["ready"] = min(ev.get("ready", ev["fetched"]), ev["fetched"])
    p = launched.pop("params")
    pr = {"fast": np.asarray(p.protocol.fast_side)[:n],
          "t_split": np.asarray(p.protocol.t_split)[:n],
          "t_post": np.asarray(p.protocol.t_post)[:n], "e_max": np.asarray(p.cerebellum.e_max)[:n]}
    data, cpu = self.analyse(rec, finite, pr)
    ev["analysed"] = time.perf_counter() - self.t0
    ev["analysis_cpu_s"] = cpu
    ST.write_region(self.path, lo, data)
    ev["written"] = time.perf_counter() - self.t0
    counts = {s: int(np.sum(data["status"] == i)) for i, s in enumerate(AC.STATUS)}
    ev.update(chunk=k, lo=lo, hi=hi, cells=n, status=counts,
              process=f"{self.index}/{self.count}")
    ev["checksums"] = ST.checksums(self.path, list(data), lo, n)
    ev["marked"] = time.perf_counter() - self.t0
    RS.write_marker(self.out, k, ev, str(self.index))
    return ev

  # --- what is said and recorded -------------------------------------------------------------

  def timing_head(self, n_dev: int) -> dict:
    d, pl = self.driver, self.pl
    return {"process": f"{self.index}/{self.count}", "device": str(jax.devices()[0].device_kind),
            "n_devices": n_dev, "chunk_cells": self.chunk, "batch": self.batch,
            "steps_per_cell": d.steps, "chunks": 0, "cells": 0, "compile_s": d.compile_s,
            "device_s": 0.0, "host_analysis_s": 0.0, "writing_s": 0.0,
            "analysis_workers": self.workers, "budget_bytes": pl.get("budget_bytes"),
            "budget_source": pl.get("budget_source")}

  def say_compiled(self, n_dev: int) -> None:
    d, sim = self.driver, self.pl["sim"]
    self.say(f"compiled in {d.compile_s:.1f} s (chunk {self.chunk} cells, batch {self.batch} on "
             f"{n_dev} device(s), {len(d.segments)} segments of <= {d.segments[0]} steps"
             + (f", strides streamed out after each (device ring {sim.stream_strides} per leg)"
                if d.stream else "") + "; XLA memory per "
             f"call " + ", ".join(f"{k} {v / 2**30:.2f} GiB" for k, v in d.memory.items())
             + f"; host analysis in {self.workers or 'no'} worker process(es))")

  def log_chunk(self, ev: dict, prev_ready: float | None) -> float:
    start = max(ev["dispatch"], prev_ready or 0.0)
    rate = ev["cells"] * self.driver.steps / max(ev["ready"] - start, 1e-9)
    self.say(f"chunk {ev['chunk']}: dispatched {_fmt_s(ev['dispatch'])}, device done "
             f"{_fmt_s(ev['ready'])}, fetched {_fmt_s(ev['fetched'])}, analysed "
             f"{_fmt_s(ev['analysed'])}, written {_fmt_s(ev['marked'])} ({ev['cells']} cells, "
             f"{rate:.3g} env-steps/s on the device, host analysis "
             f"{ev['analysis_cpu_s']:.1f} CPU-s; "
             + ", ".join(f"{v} {s}" for s, v in ev["status"].items() if v) + ")")
    return ev["ready"]

  def write_timing(self, timeline: list[dict], wall: float) -> None:
    """The run's wall time split (said, and written to ``OUTPUT/timing/``)."""
    steps, timing = self.driver.steps, self.timing
    busy, last = 0.0, 0.0
    for ev in timeline:  # device busy: from when it could start (dispatched, or the last done)
      busy += ev["ready"] - max(ev["dispatch"], last)
      last = ev["ready"]
    n_done = sum(ev["cells"] for ev in timeline)
    tail = timeline[-1]["marked"] - timeline[-1]["ready"] if timeline else 0.0
    timing.update(chunks=len(timeline), cells=n_done, device_s=busy, wall_s=wall,
                  host_analysis_s=sum(ev["analysed"] - ev["fetched"] for ev in timeline),
                  host_analysis_cpu_s=sum(ev["analysis_cpu_s"] for ev in timeline),
                  writing_s=sum(ev["marked"] - ev["analysed"] for ev in timeline),
                  params_s=sum(ev["params_s"] for ev in timeline),
                  host_tail_s=tail, env_steps=n_done * steps,
                  sustained_env_steps_per_s=n_done * steps / max(wall - self.driver.compile_s,
                                                                 1e-9),
                  device_env_steps_per_s=n_done * steps / max(busy, 1e-9),
                  timeline=timeline, finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    self.say(format_timing(timing))
    (self.out / "timing").mkdir(exist_ok=True)
    name = f"run_{time.strftime('%Y%m%dT%H%M%S')}_{os.getpid()}_p{self.index}.json"
    (self.out / "timing" / name).write_text(json.dumps(timing, indent=1))


def format_timing(t: dict) -> str:
  """One line of a run's timing (``OUTPUT/timing/run_*.json``)."""
  w = t["wall_s"]
  pct = lambda x: f"{100 * x / w:.1f} %" if w > 0 else "-"
  return (f"wall {w:.1f} s = compile {t['compile_s']:.1f} s ({pct(t['compile_s'])}), device "
          f"{t['device_s']:.1f} s ({pct(t['device_s'])}), host analysis "
          f"{t['host_analysis_s']:.2f} s ({pct(t['host_analysis_s'])}; "
          f"{t['host_analysis_cpu_s']:.1f} CPU-s in {t['analysis_workers'] or 'no'} worker(s)), "
          f"writing {t['writing_s']:.2f} s ({pct(t['writing_s'])}); analysis and writing overlap "
          f"the device except after the last chunk: {t['host_tail_s']:.2f} s "
          f"({pct(t['host_tail_s'])}); {t['cells']} cells x {t['steps_per_cell']} steps: "
          f"sustained {t['sustained_env_steps_per_s']:.3g} env-steps/s (wall less compile), "
          f"{t['device_env_steps_per_s']:.3g} while the device was busy")


def finish(out: Path, n_chunks: int, wall_s: float) -> Path:
  """Once every chunk is marked: the timing of every run so far into the store's attributes,
  and ``wall_s`` (this process's ``run``, compile included; two processes finishing together
  write one or the other); returns the store (else the output directory)."""
  if any(not RS.marker(out, k).exists() for k in range(n_chunks)):
    return out
  runs = [json.loads(p.read_text()) for p in sorted((out / "timing").glob("run_*.json"))] \
      if (out / "timing").exists() else []
  keys = ("compile_s", "device_s", "host_analysis_s", "host_analysis_cpu_s", "writing_s",
          "wall_s", "env_steps")
  total = {k: float(sum(r.get(k, 0.0) for r in runs)) for k in keys}
  busy_wall = sum(r.get("wall_s", 0.0) - r.get("compile_s", 0.0) for r in runs)
  attrs = {f"timing_{k}": v for k, v in total.items()}
  attrs["timing_sustained_env_steps_per_s"] = total["env_steps"] / busy_wall if busy_wall else 0.0
  attrs["timing_runs"] = json.dumps([{k: v for k, v in r.items() if k != "timeline"}
                                     for r in runs])
  attrs["wall_s"] = float(wall_s)
  attrs["complete"] = True
  attrs["completed"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
  ST.set_attrs(out / ST.NAME, attrs)
  return out / ST.NAME
