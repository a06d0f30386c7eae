"""The MJCF hindlimb model: loading, name -> index maps, belts, contacts, toe positions."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

# Without the optional Warp backend, importing mujoco.mjx prints "Failed to import warp: No
# module named 'warp'" (and the same for mujoco_warp) on stdout. Those two lines are dropped;
# anything else it prints goes to stderr (stdout stays clean for `mjx-mouse run --json`).
_WARP_ABSENT = re.compile(r"Failed to import (warp|mujoco_warp): No module named '?warp'?$")
# (The redirect is entered and left by hand so that the imports stay at the top of the file.)
_printed = io.StringIO()
_quiet = contextlib.redirect_stdout(_printed)
_quiet.__enter__()
from mujoco import mjx  # noqa: E402
from mujoco.mjx import warp as mjx_warp  # noqa: E402 (MJX's Warp bridge; reports WARP_INSTALLED)
_quiet.__exit__(None, None, None)
for _line in _printed.getvalue().splitlines():
  if not _WARP_ABSENT.match(_line):
    print(_line, file=sys.stderr)

from mjx_mouse.paths import MODELS_DIR  # noqa: E402,F401
LEGS = ("l", "r")
LEG_NAMES = ("left", "right")
JOINT_NAMES = ("hip", "knee", "ankle")


@dataclasses.dataclass(frozen=True)
class Hindlimb:
  """A compiled hindlimb model with the index maps the controller needs (static metadata)."""
  mj_model: mujoco.MjModel
  mjx_model: mjx.Model
  joint_qpos: np.ndarray   # (2, 3) qpos address of hip/knee/ankle, left then right
  joint_dof: np.ndarray    # (2, 3) dof address
  joint_range: np.ndarray  # (2, 3, 2) rad
  belt_qpos: np.ndarray    # (2,) belt slide joints
  belt_dof: np.ndarray     # (2,)
  toe_site: np.ndarray     # (2,) site ids
  contact_index: np.ndarray  # (2,) index of each toe<->belt pair contact in data.contact
  init_qpos: np.ndarray    # (nq,) initial pose (keyframe "init" if present, else qpos0)
  toe_geom: np.ndarray     # (2,) toe sphere geom ids
  belt_geom: np.ndarray    # (2,) belt box geom ids
  toe_gap: np.ndarray      # (2,) m, belt half height + toe radius: distance = z_toe - z_belt - gap
  backend: str = "jax"     # MJX implementation: "jax" or "warp" (static: changing it recompiles)
  worlds: int = 1          # warp only: worlds one vmapped call may hold (sizes its contact buffer)

  def __hash__(self):
    return id(self)

  def __eq__(self, other):
    return self is other

  @property
  def timestep(self) -> float:
    return float(self.mj_model.opt.timestep)


BACKENDS = ("jax", "warp")
# Warp's per-world overflow bits (mujoco_warp OverflowType) that mean constraints were dropped:
# NEFC, NJMAX_NNZ, BROADPHASE, NARROWPHASE, CCD, NVMAX. ITERATIONS / LS_ITERATIONS (the solver
# used its capped iterations, as MJX's JAX solver does silently) are not errors.
_WARP_DROPPED = (1 << 0) | (1 << 1) | (1 << 2) | (1 << 3) | (1 << 4) | (1 << 7)


def warp_installed() -> bool:
  """Whether MJX's Warp backend can be used here (warp-lang importable, as MJX saw it)."""
  return bool(getattr(mjx_warp, "WARP_INSTALLED", False)) and mjx_warp.mujoco_warp is not None


def check_backend(backend, name: str = "backend") -> str:
  """Returns ``backend`` if it names a usable MJX implementation, else raises a one-line
  ValueError naming ``name``, the value and what is allowed (nothing is compiled)."""
  if not (isinstance(backend, str) and backend in BACKENDS):
    raise ValueError(f"{name} = {backend!r}: must be one of {', '.join(map(repr, BACKENDS))}")
  if backend == "warp" and not warp_installed():
    raise ValueError(f"{name} = 'warp': needs warp-lang, which is not installed here; "
                     "pip install 'mjx-mouse[warp]' (or use 'jax')")
  return backend


def _put_warp(m: mujoco.MjModel):
  """``mjx.put_model(m, impl="warp")`` without Warp's messages on stdout (``mjx-mouse run
  --json`` prints one JSON object there): its start-up banner and module-load timings (log
  level, set before Warp initialises) and its kernels' overflow warnings (``warn_overflow``;
  overflows that drop contacts are still detected, per world, by :func:`physics_ok`)."""
  import warp
  warp.config.log_level = warp.LOG_WARNING
  mx = mjx.put_model(m, impl="warp")
  o = mx.opt
  return mx.replace(opt=o.replace(_impl=o._impl.replace(warn_overflow=0)))


def load(path: str | Path | None = None, timestep: float | None = None,
         backend: str = "jax", iterations: int | None = None,
         ls_iterations: int | None = None, x64: bool = False, worlds: int = 1) -> Hindlimb:
  """Loads ``models/hindlimb.xml`` (or ``path``); ``timestep`` (s) and the constraint solver's
  ``iterations`` / ``ls_iterations`` override the file's (None = the file's). With ``x64`` the
  MJX model arrays are float64 (call inside ``jax.enable_x64(True)``; JAX backend only).

  ``backend`` is MJX's implementation, ``"jax"`` (default) or ``"warp"`` (needs the optional
  ``warp`` extra; float32). Warp keeps the contacts of all worlds of a vmapped call in one
  buffer, sized here for ``worlds`` worlds (see :func:`with_worlds`); a world whose contacts
  did not fit is flagged non-finite by the rollout, never silently simulated without them.
  """
  check_backend(backend)
  if not (isinstance(worlds, int) and worlds >= 1):
    raise ValueError(f"worlds = {worlds!r}: must be an integer >= 1")
  if x64 and backend != "jax":
    raise ValueError(f"x64 = True: float64 runs on the JAX backend only (backend = {backend!r})")
  path = Path(path) if path is not None else MODELS_DIR / "hindlimb.xml"
  if not path.exists():
    raise FileNotFoundError(f"model file {path} does not exist")
  m = mujoco.MjModel.from_xml_path(str(path))
  if timestep is not None:
    if not (timestep > 0 and np.isfinite(timestep)):
      raise ValueError(f"timestep = {timestep!r}: must be a positive finite number of seconds")
    m.opt.timestep = timestep
  for name, value in (("iterations", iterations), ("ls_iterations", ls_iterations)):
    if value is not None:
      if not (isinstance(value, int) and value >= 1):
        raise ValueError(f"{name} = {value!r}: must be an integer >= 1")
      setattr(m.opt, name, value)
  jq = np.array([[m.joint(f"{j}_{leg}").qposadr[0] for j in JOINT_NAMES] for leg in LEGS])
  jd = np.array([[m.joint(f"{j}_{leg}").dofadr[0] for j in JOINT_NAMES] for leg in LEGS])
  jr = np.array([[m.joint(f"{j}_{leg}").range for j in JOINT_NAMES] for leg in LEGS])
  bq = np.array([m.joint(f"belt_{leg}").qposadr[0] for leg in LEGS])
  bd = np.array([m.joint(f"belt_{leg}").dofadr[0] for leg in LEGS])
  toe = np.array([m.site(f"toe_{leg}").id for leg in LEGS])
  # Explicit pairs are the only contacts; MJX lays them out in pair order.
  pair_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_PAIR, i) for i in range(m.npair)]
  ci = np.array([pair_names.index(f"toe_belt_{leg}") for leg in LEGS])
  key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "init")
  qpos0 = np.array(m.key_qpos[key]) if key >= 0 else np.array(m.qpos0)
  tg = np.array([m.geom(f"toe_{leg}").id for leg in LEGS])
  bg = np.array([m.geom(f"belt_{leg}").id for leg in LEGS])
  gap = m.geom_size[bg, 2] + m.geom_size[tg, 0]  # box half height + sphere radius
  mx = _put_warp(m) if backend == "warp" else mjx.put_model(m, impl=backend)
  if x64:
    mx = cast(mx, jnp.float64)
  return Hindlimb(m, mx, jq, jd, jr, bq, bd, toe, ci, qpos0, tg, bg, gap, backend, worlds)


def with_worlds(hl: Hindlimb, worlds: int) -> Hindlimb:
  """The same model for vmapped calls of up to ``worlds`` worlds (Warp's shared contact
  buffer; the JAX backend's contacts are per world, so this changes nothing there)."""
  if not (isinstance(worlds, int) and worlds >= 1):
    raise ValueError(f"worlds = {worlds!r}: must be an integer >= 1")
  return hl if worlds == hl.worlds else dataclasses.replace(hl, worlds=worlds)


def cast(tree, dtype):
  """Casts every floating jax.Array leaf of ``tree`` (a model, params, a state) to ``dtype``."""
  return jax.tree.map(lambda a: a.astype(dtype) if isinstance(a, jax.Array)
                      and jnp.issubdtype(a.dtype, jnp.floating) else a, tree)


@functools.lru_cache(maxsize=8)
def clearance_offset(hl: Hindlimb) -> np.ndarray:
  """(2,) m: belt top height plus toe sphere radius, so clearance = toe site z - offset.

  Unlike MJX's contact distance (reported only inside the contact margin), the clearance is
  continuous over the whole swing.
  """
  m = hl.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = hl.init_qpos
  mujoco.mj_forward(m, d)
  out = []
  for leg in LEGS:
    belt, toe = m.geom(f"belt_{leg}").id, m.geom(f"toe_{leg}").id
    out.append(d.geom_xpos[belt][2] + m.geom_size[belt][2] + m.geom_size[toe][0])
  return np.array(out)


def joint_angles(hl: Hindlimb, qpos: jax.Array) -> jax.Array:
  """Hip, knee, ankle angles (2, 3) in rad."""
  return qpos[hl.joint_qpos]


def toe_distance(hl: Hindlimb, d: mjx.Data) -> jax.Array:
  """(2,) m: each toe<->belt pair's contact distance as MJX reports it, for both data layouts:
  the signed sphere-box distance while the toe penetrates its belt (negative), else 1.0 (no
  contact: MJX's JAX sphere-box collision reports every separated pair so, whatever the
  margin, and the pairs' margin is 0, within which Warp reports its contacts).

  JAX: the pair contacts (``d._impl.contact``, one per pair, in pair order). Warp keeps the
  contacts of every world of a vmapped call in one shared buffer, in no fixed order, so a world
  cannot pick out its own; there it is the same sphere-box distance from the geom positions
  (the belts only slide along x and the toes stay above their belt's top face), equal to both
  backends' own contact distances (``tests/test_backend.py``).
  """
  if hl.backend == "warp":
    gap = d.geom_xpos[hl.toe_geom, 2] - d.geom_xpos[hl.belt_geom, 2] - hl.toe_gap
    return jnp.where(gap < 0.0, gap, 1.0)
  return d._impl.contact.dist[hl.contact_index]


def toe_contact(hl: Hindlimb, d: mjx.Data, threshold: float) -> jax.Array:
  """(2,) bool: toe within ``threshold`` (m) of its belt surface (negative = penetrating)."""
  return toe_distance(hl, d) < threshold


def physics_ok(hl: Hindlimb, d: mjx.Data) -> jax.Array:
  """() bool: no constraint was dropped in the last step. Always true on JAX (fixed-size
  per-world contacts); on Warp false when this world's contacts or constraints overflowed
  their buffers (``worlds`` too small for the vmapped batch)."""
  if hl.backend == "warp":
    return (d._impl.overflow & _WARP_DROPPED) == 0
  return jnp.asarray(True)


def select_data(ok: jax.Array, new: mjx.Data, old: mjx.Data) -> mjx.Data:
  """``new`` where ``ok`` else ``old``, per world, for both data layouts (Warp's shared
  contact buffer is not per world: it is taken from ``new``)."""
  return new.where(~ok, old)


def toe_position(hl: Hindlimb, d: mjx.Data) -> jax.Array:
  """(2, 3) world positions of the toe sites (m)."""
  return d.site_xpos[hl.toe_site]


def drive_belts(hl: Hindlimb, d: mjx.Data, speed: jax.Array) -> mjx.Data:
  """Re-centres both belts and sets their surface speed (2,) m/s, moving backwards (-x)."""
  qpos = d.qpos.at[hl.belt_qpos].set(0.0)
  qvel = d.qvel.at[hl.belt_dof].set(-speed)
  return d.replace(qpos=qpos, qvel=qvel)


def initial_data(hl: Hindlimb) -> mjx.Data:
  """mjx.Data at the initial pose with positions computed."""
  if hl.backend == "warp":  # Warp's make_data takes the MjModel; contacts of all worlds
    d = mjx.make_data(hl.mj_model, impl="warp", naconmax=hl.mj_model.npair * hl.worlds)
  else:
    d = mjx.make_data(hl.mjx_model)
  d = d.replace(qpos=jnp.asarray(hl.init_qpos, d.qpos.dtype))
  return mjx.forward(hl.mjx_model, d)
