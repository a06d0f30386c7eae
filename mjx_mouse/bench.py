"""Throughput benchmark: the closed loop against bare MJX physics and native MuJoCo C.

Three numbers, in simulated env-steps per second (one step = one physics timestep of one world):

- ``closed``: the whole closed loop of ``rollout.step`` (muscles, CPG, cerebellum, gait
  recorder, belts, ``mjx.step``) in ``lax.scan``, vmapped over a batch of parameter sets on a
  1.5x split-belt protocol;
- ``bare``: ``mjx.step`` alone on the same model and contact pairs, belts driven the same way,
  with open-loop applied joint torques;
- ``replay``: ``mjx.step`` alone replaying the closed loop's own torques and belt speeds, so the
  physics follows the same trajectories (the ceiling the controller can approach);
- ``mujoco_c``: native MuJoCo C (``mujoco.rollout``, all host threads) on the same model with
  the same open-loop torques (what a user without a GPU gets at best).

Also compile time and memory per simulation (XLA's buffer assignment for the compiled batch:
arguments + outputs + temporaries, divided by the batch), which must not depend on the protocol
length. Each timing runs the compiled function once to warm up and then ``repeats`` times,
reporting the best. Used by ``mjx-mouse bench`` and ``benchmarks/bench.py``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mr

from mjx_mouse.config import spec as SP
from mjx_mouse.core import model, params as P, rollout as R

# Open-loop torques (N m) for the bare-physics and C baselines: a 3 Hz stepping-like pattern of
# the size of the closed loop's joint torques (hip, knee, ankle), left and right in anti-phase.
OPEN_LOOP_AMPLITUDE = np.array([2e-3, 1.5e-3, 1e-3])
OPEN_LOOP_HZ = 3.0


@dataclasses.dataclass(frozen=True)
class Variant:
  """Settings a throughput run can change (None = the model's / controller's own)."""
  name: str = "default"
  iterations: int | None = None      # solver iterations (model: 4)
  ls_iterations: int | None = None   # line-search iterations (model: 8)
  muscle_substeps: int | None = None  # l_CE Euler sub-steps per physics step (8)
  timestep: float | None = None      # s (model: 0.25 ms)
  unroll: int = 1                    # lax.scan unroll

  @classmethod
  def parse(cls, text: str) -> "Variant":
    """``name:key=value,key=value`` e.g. ``it2:iterations=2,ls_iterations=4``."""
    name, _, rest = text.partition(":")
    kw = {}
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    for item in filter(None, rest.split(",")):
      k, _, v = item.partition("=")
      if k not in types or k == "name":
        raise ValueError(f"variant {text!r}: unknown setting {k!r}; allowed: "
                         f"{sorted(set(types) - {'name'})}")
      kw[k] = float(v) if k == "timestep" else int(v)
    return cls(name=name, **kw)


def run_spec(duration: float, v: Variant = Variant(), backend: str = "jax") -> SP.RunSpec:
  """The benchmark's closed loop: 6 m/min, a 1.5x split from 10 % of ``duration`` on, the
  cerebellum learning, with the variant's model and simulation settings, on MJX's ``backend``."""
  return SP.RunSpec(
      protocol=SP.ProtocolSpec(base_speed_m_per_min=6.0, duration_s=duration, ratio=1.5,
                               t_split_s=0.1 * duration, t_post_s=duration),
      model=SP.ModelSpec(timestep_s=v.timestep, solver_iterations=v.iterations,
                         ls_iterations=v.ls_iterations, backend=backend),
      learning=SP.LearningSpec(enabled=True),
      sim=SP.SimSpec(scan_unroll=v.unroll, muscle_substeps=v.muscle_substeps))


def load_hindlimb(v: Variant, backend: str = "jax", worlds: int = 1) -> model.Hindlimb:
  """The variant's model on ``backend``, for vmapped calls of ``worlds`` worlds."""
  return model.with_worlds(SP.load_model(run_spec(1.0, v, backend).model), worlds)


def _batch(base: P.Params, b: int) -> P.Params:
  batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (b,) + jnp.shape(x)), base)
  if b > 1:  # distinct worlds: spread the CPG frequency and the learning rate
    batch = P.replace(batch, "cpg.omega", jnp.linspace(18.5, 19.5, b))
    batch = P.replace(batch, "cerebellum.alpha", jnp.linspace(0.1, 0.5, b))
  return batch


def _memory(compiled, b: int) -> float:
  """Bytes per simulation from XLA's buffer assignment (NaN where the backend has none)."""
  try:
    ma = compiled.memory_analysis()
    total = ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes
    return total / b
  except Exception:  # noqa: BLE001 - not every backend reports it
    return float("nan")


def _time(fn, args, repeats: int):
  """(best of ``repeats`` timed calls in s, the warm-up call's output)."""
  out = jax.block_until_ready(fn(*args))  # warm-up
  best = float("inf")
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    best = min(best, time.perf_counter() - t0)
  return best, out


def _measure(kind: str, v: "Variant", b: int, n: int, fn, args, repeats: int,
             backend: str = "jax"):
  """Compiles ``jax.jit(fn)`` for ``args`` and times it; returns (table row without
  ``finite``, the output). With Warp, ``compile_s`` is XLA's compilation only: Warp builds
  its kernels at the first (warm-up) call, which is not timed."""
  t0 = time.perf_counter()
  compiled = jax.jit(fn).lower(*args).compile()
  t_compile = time.perf_counter() - t0
  t_run, out = _time(compiled, args, repeats)
  return {"kind": kind, "variant": v.name, "backend": backend, "batch": b, "steps": n,
          "compile_s": t_compile, "run_s": t_run, "steps_per_s": b * n / t_run,
          "bytes_per_sim": _memory(compiled, b)}, out


def _closed_setup(b: int, duration: float, v: Variant, backend: str = "jax"):
  """Model, static config, step count and a batch of ``b`` parameter sets (1.5x split)."""
  hl, cfg, base, _ = SP.resolve(run_spec(duration, v, backend))
  hl = model.with_worlds(hl, b)
  return hl, cfg, cfg.n_steps(hl.timestep), _batch(base, b)


def closed_loop(b: int, duration: float, v: Variant = Variant(), repeats: int = 1,
                backend: str = "jax") -> dict:
  """Closed-loop rollout of ``b`` worlds for ``duration`` s of simulated time."""
  hl, cfg, n, batch = _closed_setup(b, duration, v, backend)
  row, (state, _) = _measure("closed", v, b, n, jax.vmap(functools.partial(R.rollout, hl, cfg)),
                             (batch,), repeats, backend)
  return {**row, "finite": int(np.sum(np.asarray(state.finite)))}


def open_loop_torque(hl: model.Hindlimb, t):
  """Applied generalised forces (nv,) N m at time t: the benchmarks' open-loop pattern."""
  w = 2 * np.pi * OPEN_LOOP_HZ
  amp = jnp.asarray(OPEN_LOOP_AMPLITUDE)
  tau = jnp.stack([amp * jnp.sin(w * t), amp * jnp.sin(w * t + jnp.pi)])
  return jnp.zeros(hl.mj_model.nv).at[hl.joint_dof.reshape(-1)].set(tau.reshape(-1))


def bare_mjx(b: int, duration: float, v: Variant = Variant(), repeats: int = 1,
             backend: str = "jax") -> dict:
  """``mjx.step`` alone (same model, contacts and belt drive), open-loop torques."""
  hl = load_hindlimb(v, backend, worlds=b)
  n = int(round(duration / hl.timestep))
  speed = jnp.array([0.1, 0.15])

  def run(phase):
    d = model.initial_data(hl)

    def one(d, i):
      t = i.astype(jnp.float32) * hl.timestep + phase
      d = model.drive_belts(hl, d.replace(qfrc_applied=open_loop_torque(hl, t)), speed)
      return model.mjx.step(hl.mjx_model, d), None

    d, _ = jax.lax.scan(one, d, jnp.arange(n), unroll=v.unroll)
    return d.qpos

  row, qpos = _measure("bare", v, b, n, jax.vmap(run), (jnp.linspace(0.0, 0.3, b),), repeats,
                       backend)
  return {**row, "finite": int(np.sum(np.all(np.isfinite(np.asarray(qpos)), -1)))}


def replay_mjx(b: int, duration: float, v: Variant = Variant(), repeats: int = 1,
               backend: str = "jax") -> dict:
  """Bare ``mjx.step`` replaying the closed loop's own applied torques and belt speeds: the
  physics of exactly the closed-loop trajectories without the controller (the fair ceiling).

  The closed loop runs once (untimed) to record the torques, (b, steps, nv) floats in memory.
  """
  hl, cfg, n, batch = _closed_setup(b, duration, v, backend)

  def record(p):
    def one(s, _):
      s, _ = R.step(hl, cfg, p, s)
      return s, s.data.qfrc_applied
    s, qfrc = jax.lax.scan(one, R.init(hl, p, cfg), None, length=n)
    return s.data.qpos, qfrc

  qpos_closed, qfrc = jax.block_until_ready(jax.jit(jax.vmap(record))(batch))

  def run(p, qfrc):
    def one(d, inp):
      i, q = inp
      t = i.astype(jnp.float32) * hl.timestep
      d = model.drive_belts(hl, d.replace(qfrc_applied=q), R.belt_speed(p, t))
      return model.mjx.step(hl.mjx_model, d), None
    d, _ = jax.lax.scan(one, model.initial_data(hl), (jnp.arange(n), qfrc), unroll=v.unroll)
    return d.qpos

  row, qpos = _measure("replay", v, b, n, jax.vmap(run), (batch, qfrc), repeats, backend)
  qpos = np.asarray(qpos)
  joints = hl.joint_qpos.reshape(-1)  # belts are re-centred: compare the joints
  return {**row, "finite": int(np.sum(np.all(np.isfinite(qpos), -1))),
          "max_joint_diff_rad": float(np.max(np.abs(qpos[:, joints] -
                                                    np.asarray(qpos_closed)[:, joints])))}


def mujoco_c(b: int, duration: float, nthread: int | None = None, repeats: int = 1) -> dict:
  """Native MuJoCo C via ``mujoco.rollout`` on ``nthread`` host threads (default: all)."""
  hl = model.load()
  m = hl.mj_model
  nthread = nthread or os.cpu_count()
  n = int(round(duration / hl.timestep))
  d = mujoco.MjData(m)
  d.qpos[:] = hl.init_qpos
  mujoco.mj_forward(m, d)
  spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
  s0 = np.zeros(mujoco.mj_stateSize(m, spec))
  mujoco.mj_getState(m, d, s0, spec)
  t = np.arange(n) * hl.timestep
  ctrl = np.asarray(jax.vmap(lambda ti: open_loop_torque(hl, ti))(t))[None]  # (1, n, nv)
  ctrl = np.ascontiguousarray(np.broadcast_to(ctrl, (b, n, m.nv)))
  datas = [mujoco.MjData(m) for _ in range(nthread)]
  cspec = mujoco.mjtState.mjSTATE_QFRC_APPLIED
  init = np.tile(s0, (b, 1))
  state = np.empty((b, n, s0.size))

  def go():
    mr.rollout(m, datas, init, ctrl, control_spec=cspec, state=state, persistent_pool=True)

  best, _ = _time(go, (), repeats)  # the warm-up starts the thread pool
  return {"kind": "mujoco_c", "variant": f"{nthread} threads", "backend": "c", "batch": b,
          "steps": n,
          "compile_s": 0.0, "run_s": best, "steps_per_s": b * n / best,
          "bytes_per_sim": float("nan"), "finite": int(np.sum(np.all(np.isfinite(state[:, -1]), -1)))}


def environment() -> dict:
  dev = jax.devices()[0]
  return {"device": getattr(dev, "device_kind", str(dev)), "backend": jax.default_backend(),
          "n_devices": jax.device_count(), "jax": jax.__version__, "mujoco": mujoco.__version__,
          "host_cpus": os.cpu_count(), "host": platform.processor() or platform.machine(),
          "timestep_s": model.load().timestep}


COLUMNS = ("kind", "variant", "backend", "batch", "steps", "compile_s", "run_s", "steps_per_s",
           "bytes_per_sim", "finite")


def format_table(rows: list[dict]) -> str:
  head = (f"{'kind':>9} {'variant':>12} {'backend':>7} {'batch':>7} {'steps':>6} {'compile s':>9} "
          f"{'run s':>8} {'steps/s':>10} {'KiB/sim':>8} {'finite':>7}")
  lines = [head]
  for r in rows:
    lines.append(f"{r['kind']:>9} {r['variant']:>12} {r.get('backend', 'jax'):>7} "
                 f"{r['batch']:7d} {r['steps']:6d} "
                 f"{r['compile_s']:9.1f} {r['run_s']:8.3f} {r['steps_per_s']:10.3g} "
                 f"{r['bytes_per_sim'] / 1024:8.1f} {r['finite']:7d}")
  return "\n".join(lines)


def write(rows: list[dict], env: dict, out: Path) -> list[Path]:
  out.mkdir(parents=True, exist_ok=True)
  (out / "bench.json").write_text(json.dumps({"environment": env, "rows": rows}, indent=1))
  with open(out / "bench.csv", "w") as fh:
    fh.write(",".join(COLUMNS) + "\n")
    for r in rows:
      fh.write(",".join(str(r[c]) for c in COLUMNS) + "\n")
  return [out / "bench.json", out / "bench.csv"]


def plot(rows: list[dict], env: dict, stem: Path) -> Path:
  """Throughput against batch size, one line per kind (default variant), log-log."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(6, 4))
  for kind, style in (("closed", "o-"), ("replay", "d-."), ("bare", "s--"), ("mujoco_c", "^:")):
    for backend in sorted({r.get("backend", "jax") for r in rows}):
      rs = sorted((r for r in rows if r["kind"] == kind and r.get("backend", "jax") == backend
                   and (r["variant"] == "default" or kind == "mujoco_c")), key=lambda r: r["batch"])
      if rs:
        label = {"closed": "closed loop (MJX)", "bare": "bare MJX, open-loop torques",
                 "replay": "bare MJX replaying the closed loop's torques",
                 "mujoco_c": f"MuJoCo C, {env['host_cpus']} CPU threads"}[kind]
        ax.plot([r["batch"] for r in rs], [r["steps_per_s"] for r in rs], style,
                label=label + (" [Warp]" if backend == "warp" else ""),
                markerfacecolor="none" if backend == "warp" else None)
  ax.set_xscale("log", base=2)
  ax.set_yscale("log")
  ax.set_xlabel("batch size (simulations)")
  ax.set_ylabel("throughput (env-steps / s)")
  ax.set_title(f"{env['device']} ({env['backend']}), dt = {env['timestep_s'] * 1e3:g} ms", fontsize=9)
  ax.grid(True, which="both", alpha=0.3)
  ax.legend(fontsize=8)
  fig.tight_layout()
  stem.parent.mkdir(parents=True, exist_ok=True)
  for ext in ("png", "pdf"):
    fig.savefig(stem.with_suffix(f".{ext}"), dpi=120)
  plt.close(fig)
  return stem.with_suffix(".png")
