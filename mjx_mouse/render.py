"""Offscreen video of the hindlimbs on the split belt (``mjx-mouse render``).

The closed loop is re-simulated with :func:`rollout.rollout`, recording a trace at the video's
frame interval; each frame sets the joint angles on a C ``MjData``, moves the belts by their
integrated displacement (the simulation re-centres them every step, so their position carries
no motion) and renders with ``mujoco.Renderer`` from the model's ``side`` camera. Belts carry a
checker texture tinted in the slow / fast limb colours of :data:`plots.COLORS`; an optional
overlay shows time, belt speeds, e_t and y_fast. Output: MP4 (imageio-ffmpeg) and GIF (Pillow).

Backends: ``MUJOCO_GL=egl`` (NVIDIA's EGL on a GPU; Mesa's EGL renders on the CPU too) or
``MUJOCO_GL=osmesa`` (Debian's ``libosmesa6``); unset, :func:`configure_gl` takes the first that
renders a frame here, also when ``mujoco`` was imported before.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import functools
import importlib
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import mujoco
import numpy as np
from mujoco.rendering.classic import gl_context  # imported by mujoco itself: no side effect here
from PIL import Image, ImageDraw, ImageFont

from mjx_mouse import sweep as S
from mjx_mouse.analysis import plots
from mjx_mouse.analysis.cells import STATUS
from mjx_mouse.config import spec as SP
from mjx_mouse.config.batch import BatchSpec
from mjx_mouse.config.sweep_file import axes_of
from mjx_mouse.core import model, protocol, rollout as R

BACKENDS = ("egl", "osmesa", "glfw")
CAMERA = "render_side"  # added by render_model: side view of both legs and both belt tops
MIN_PERIOD = 0.01      # m, shortest checker period along the belt
MAX_FRAMES = 20000
GIF_MAX_FPS = 25.0     # GIF frame delays are whole centiseconds; fewer frames keep it small
GIF_MAX_WIDTH = 480    # px


# Renders one frame of a tiny model offscreen with the backend in $MUJOCO_GL (run in a fresh
# interpreter: PyOpenGL fixes its platform at first import, so a failed try would stick).
_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 1"/>'
                                   '<geom type="sphere" size="0.1"/></worldbody></mujoco>')
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 16, 16)
r.update_scene(d)
assert r.render().std() > 0, "blank frame"
r.close()
"""
_SELECTED: str | None = None  # the backend this process uses, once chosen


def probe_backend(backend: str, timeout: float = 60.0) -> str | None:
  """None if ``backend`` renders a frame here (in a subprocess), else why not (one line)."""
  if backend == "osmesa" and ctypes.util.find_library("OSMesa") is None:
    return "libOSMesa not found"
  env = {**os.environ, "MUJOCO_GL": backend}
  env.pop("PYOPENGL_PLATFORM", None)
  if backend in ("egl", "osmesa"):
    env["PYOPENGL_PLATFORM"] = backend
  try:
    r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                       timeout=timeout)
  except subprocess.TimeoutExpired:
    return f"no frame within {timeout:g} s"
  if r.returncode == 0:
    return None
  lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
  return lines[-1].strip() if lines else f"exit status {r.returncode}"


def find_backend() -> tuple[str | None, dict[str, str]]:
  """The first offscreen backend that renders here (``egl`` first when JAX sees a GPU, else
  ``osmesa`` first), or None; and why each failed one failed."""
  order = ("osmesa", "egl") if jax.default_backend() == "cpu" else ("egl", "osmesa")
  failed = {}
  for b in order:
    why = probe_backend(b)
    if why is None:
      return b, failed
    failed[b] = why
  return None, failed


NO_BACKEND_FIX = ("install Debian's libosmesa6 (apt-get install -y libosmesa6) for the CPU, or on "
                  "a GPU machine the NVIDIA EGL library (libEGL_nvidia)")


def configure_gl(backend: str | None = None, check: bool = False) -> str:
  """Selects the offscreen OpenGL backend for this process and returns its name.

  ``backend``, else ``$MUJOCO_GL``, else the first of :func:`find_backend` (egl / osmesa) that
  renders a frame here. MuJoCo reads ``MUJOCO_GL`` when it is first imported; if it was
  imported with another backend, the renderer's context class is switched to the chosen one.
  ``check``: also render one frame of a tiny model in this process. ValueError for an unknown
  name, RuntimeError (one line, with the fix) when no backend works or the context fails.
  """
  global _SELECTED
  want = (backend or os.environ.get("MUJOCO_GL") or _SELECTED or "").lower().strip()
  if not want:
    found, failed = find_backend()
    if found is None:
      why = "; ".join(f"{b}: {w}" for b, w in failed.items())
      raise RuntimeError(f"MUJOCO_GL (unset): no offscreen OpenGL backend renders here ({why}); "
                         + NO_BACKEND_FIX)
    want = found
  if want not in BACKENDS:
    raise ValueError(f"MUJOCO_GL = {want!r}: allowed {', '.join(BACKENDS)} (egl on a GPU, "
                     "osmesa on the CPU)")
  if "mujoco" not in sys.modules:
    os.environ["MUJOCO_GL"] = want
  if want in ("egl", "osmesa") and "OpenGL" not in sys.modules:
    os.environ.setdefault("PYOPENGL_PLATFORM", want)
  current = getattr(gl_context, "GLContext", None)
  if current is None or current.__module__ != f"mujoco.{want}":
    try:
      gl_context.GLContext = importlib.import_module(f"mujoco.{want}").GLContext
    except Exception as e:  # noqa: BLE001 - report with the fix
      raise RuntimeError(_gl_hint(want, e)) from e
  if check:
    try:
      with warnings.catch_warnings():  # glfw warns (no display) before it fails
        warnings.simplefilter("ignore")
        exec(_PROBE, {})  # noqa: S102 - our own constant: one frame of a tiny model
    except Exception as e:  # noqa: BLE001 - report with the fix
      raise RuntimeError(_gl_hint(want, e)) from e
  _SELECTED = want
  return want


def _gl_hint(backend: str, err: Exception) -> str:
  fix = {"osmesa": "on the CPU install Debian's libosmesa6 (apt-get install -y libosmesa6)",
         "egl": "on a GPU machine the NVIDIA EGL library (libEGL_nvidia) must be present; on the "
                "CPU use MUJOCO_GL=osmesa",
         "glfw": "glfw needs a display; use MUJOCO_GL=osmesa (CPU) or egl (GPU)"}.get(
             backend, "use MUJOCO_GL=osmesa (CPU) or egl (GPU); " + NO_BACKEND_FIX)
  msg = " ".join(f"{type(err).__name__}: {err}".split())
  return f"MUJOCO_GL = {backend!r}: offscreen rendering failed ({msg}); {fix}"


# --- Belt motion -----------------------------------------------------------------------------

def belt_displacement(prot, t) -> np.ndarray:
  """Distance (m) each belt surface has moved backwards since t = 0, shape ``t.shape + (2,)``.

  Exact for the piecewise-constant protocol of :func:`protocol.belt_speed` (left, right).
  """
  t = np.asarray(t, float)[..., None]
  base = float(prot.base_speed)
  slow, fast = (float(v) for v in protocol.speeds_in_split(prot))
  t_split, t_post = float(prot.t_split), float(prot.t_post)
  in_split = np.clip(t, t_split, max(t_split, t_post)) - t_split
  is_fast = np.arange(2) == int(prot.fast_side)
  return base * t + (np.where(is_fast, fast, slow) - base) * in_split


def checker_period(max_speed: float, frame_dt: float) -> float:
  """Checker period (m): at least ``MIN_PERIOD`` and 3 frames of travel of the fastest belt,
  so that the pattern visibly moves backwards (no wagon-wheel aliasing)."""
  return max(MIN_PERIOD, 3.0 * max_speed * frame_dt)


# --- Re-simulation ---------------------------------------------------------------------------

class Replay(NamedTuple):
  """The simulation sampled at the video frames (NumPy; leading axis = frame)."""
  time: np.ndarray        # (n,) s
  angles: np.ndarray      # (n, 2, 3) rad, hip/knee/ankle of left, right
  belt_speed: np.ndarray  # (n, 2) m/s
  belt_shift: np.ndarray  # (n, 2) m travelled backwards since t = 0
  e_t: np.ndarray         # (n,) s, latest DS_slow - DS_fast
  y: np.ndarray           # (n, 2) rad, cerebellar output per leg
  contact: np.ndarray     # (n, 2) bool
  fast_side: int          # 0 left, 1 right
  finite: bool            # False if the simulation diverged (then frozen)


def simulate(spec, t_start: float, t_end: float, frame_dt: float) -> Replay:
  """Runs the closed loop of run specification ``spec`` from 0 to ``t_end`` (s); samples frames
  from ``t_start`` every ``frame_dt`` (s, rounded to whole physics steps)."""
  hl, sim, params, _ = SP.resolve(spec)
  every = max(1, int(round(frame_dt / hl.timestep)))
  cfg = dataclasses.replace(sim, duration=t_end, record_every=every)
  state, trace = jax.jit(functools.partial(R.rollout, hl, cfg))(params)
  tr = jax.tree.map(np.asarray, trace)
  keep = tr.time >= t_start - 0.5 * hl.timestep
  t = tr.time[keep].astype(float)
  return Replay(time=t, angles=tr.angles[keep], belt_speed=tr.belt_speed[keep],
                belt_shift=belt_displacement(params.protocol, t), e_t=tr.e_t[keep],
                y=tr.y[keep], contact=tr.contact[keep],
                fast_side=int(params.protocol.fast_side), finite=bool(state.finite))


# --- Rendering -------------------------------------------------------------------------------

def _rgb(color) -> np.ndarray:
  from matplotlib.colors import to_rgb
  return np.array(to_rgb(color))


def render_model(width: int, height: int, fast_side: int, period: float, path=None):
  """The C model for rendering: ``models/hindlimb.xml`` with a framebuffer of at least
  ``width`` x ``height``, a sky, and checker belts of ``period`` (m) in the limb colours."""
  spec = mujoco.MjSpec.from_file(str(path or model.MODELS_DIR / "hindlimb.xml"))
  g = spec.visual.global_
  g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
  spec.add_texture(name="render_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                   builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.92, 0.93, 0.96],
                   rgb2=[0.55, 0.6, 0.7], width=64, height=64)
  spec.add_texture(name="render_belt", type=mujoco.mjtTexture.mjTEXTURE_2D,
                   builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.35, 0.35, 0.35],
                   rgb2=[0.95, 0.95, 0.95], width=64, height=64)
  cam = spec.worldbody.add_camera(name=CAMERA, pos=[0.0, -0.12, 0.042], fovy=26.0)
  cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
  cam.alt.xyaxes = [1.0, 0.0, 0.0, 0.0, 0.25, 1.0]  # looking +y, tilted down to the belt tops
  for leg, name in enumerate(model.LEGS):
    limb = "fast" if leg == fast_side else "slow"
    tint = 0.7 * _rgb(plots.COLORS[limb]) + 0.3
    mat = spec.add_material(name=f"render_belt_{name}", texuniform=True,
                            texrepeat=[1.0 / period, 1.0 / 0.009])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "render_belt"
    geom = spec.geom(f"belt_{name}")
    geom.material = f"render_belt_{name}"
    geom.rgba = [*tint, 1.0]  # a non-default geom rgba tints its material's texture
  return spec.compile()


def _font(size: int):
  try:
    return ImageFont.load_default(size=size)
  except TypeError:  # Pillow without FreeType: fixed bitmap font
    return ImageFont.load_default()


def overlay_lines(t: float, speed, e_t: float, y_fast: float, fast_side: int,
                  period: str) -> list[tuple[str, str]]:
  """(text, colour) lines of the overlay; speeds in m/s, e_t in s, y in rad."""
  lines = [(f"t = {t:6.2f} s   {period}", "white")]
  for leg, side in enumerate(("left", "right")):
    limb = "fast" if leg == fast_side else "slow"
    lines.append((f"{side} belt ({limb}) {60 * float(speed[leg]):5.2f} m/min", plots.COLORS[limb]))
  lines.append((f"e_t = DS_s - DS_f = {1000 * e_t:+6.1f} ms   y_fast = {y_fast:+.3f} rad", "white"))
  return lines


def draw_overlay(img: np.ndarray, lines: list[tuple[str, str]]) -> np.ndarray:
  """Text lines on a dark translucent box in the top-left corner of ``img`` (H, W, 3) uint8."""
  h = img.shape[0]
  size = max(9, h // 30)
  font = _font(size)
  base = Image.fromarray(img).convert("RGBA")
  layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
  draw = ImageDraw.Draw(layer)
  pad, step = size // 2, int(1.25 * size)
  width = max(draw.textlength(s, font=font) for s, _ in lines)
  draw.rectangle([0, 0, width + 2 * pad, pad + step * len(lines)], fill=(0, 0, 0, 140))
  for i, (text, color) in enumerate(lines):
    rgb = tuple(int(255 * c) for c in _rgb(color))
    if color != "white":  # lighten the limb colours for contrast on the dark box
      rgb = tuple(int(0.5 * c + 127) for c in rgb)
    draw.text((pad, pad // 2 + i * step), text, fill=rgb + (255,), font=font)
  return np.asarray(Image.alpha_composite(base, layer).convert("RGB"))


class GaitRenderer:
  """Renders hindlimb frames offscreen; use as a context manager (closes the GL context)."""

  def __init__(self, width: int, height: int, fast_side: int, period: float,
               model_file: str | None = None):
    self.backend = configure_gl()
    self.period = period
    self.model = render_model(width, height, fast_side, period, model_file)
    self.data = mujoco.MjData(self.model)
    m = self.model
    self._joints = np.array([[m.joint(f"{j}_{leg}").qposadr[0] for j in model.JOINT_NAMES]
                             for leg in model.LEGS])
    self._belts = np.array([m.joint(f"belt_{leg}").qposadr[0] for leg in model.LEGS])
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "init")
    self.data.qpos[:] = m.key_qpos[key] if key >= 0 else m.qpos0
    try:
      self._renderer = mujoco.Renderer(m, height, width)
    except Exception as e:  # noqa: BLE001 - report with the fix
      raise RuntimeError(_gl_hint(self.backend, e)) from e

  def frame(self, angles, belt_shift) -> np.ndarray:
    """(H, W, 3) uint8 image: joint angles (2, 3) rad, belt displacement (2,) m backwards."""
    d = self.data
    d.qpos[self._joints.reshape(-1)] = np.asarray(angles, float).reshape(-1)
    d.qpos[self._belts] = -np.mod(np.asarray(belt_shift, float), self.period)
    mujoco.mj_forward(self.model, d)
    self._renderer.update_scene(d, camera=CAMERA)
    return self._renderer.render().copy()

  def geom_mask(self, names) -> np.ndarray:
    """(H, W) bool: pixels showing one of the geoms ``names`` in the last rendered pose."""
    ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    self._renderer.update_scene(self.data, camera=CAMERA)
    self._renderer.enable_segmentation_rendering()
    try:
      seg = self._renderer.render()
    finally:
      self._renderer.disable_segmentation_rendering()
    return np.isin(seg[..., 0], ids) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))

  def close(self):
    self._renderer.close()

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()


def frames(replay: Replay, width: int, height: int, frame_dt: float, overlay: bool = True,
           t_split: float | None = None, t_post: float | None = None,
           model_file: str | None = None):
  """Yields the (H, W, 3) uint8 frames of ``replay`` (model: the spec's MJCF, None = default)."""
  period = checker_period(float(np.max(replay.belt_speed, initial=0.0)), frame_dt)
  with GaitRenderer(width, height, replay.fast_side, period, model_file) as r:
    for i in range(len(replay.time)):
      img = r.frame(replay.angles[i], replay.belt_shift[i])
      if overlay:
        t = float(replay.time[i])
        name = "tied belts"
        if t_split is not None and t_post is not None and t_post > t_split:
          name = "split belts" if t_split <= t < t_post else ("post" if t >= t_post else "baseline")
        img = draw_overlay(img, overlay_lines(t, replay.belt_speed[i], float(replay.e_t[i]),
                                              float(replay.y[i, replay.fast_side]),
                                              replay.fast_side, name))
      yield img


def write_video(images, stem: str | Path, fps: float, formats=("mp4", "gif")) -> list[Path]:
  """Encodes an iterable of frames to ``stem``.mp4 (H.264) and / or ``stem``.gif; returns paths.

  The GIF keeps at most ``GIF_MAX_FPS`` frames per second (same playback speed) and is scaled
  down to at most ``GIF_MAX_WIDTH`` pixels wide.
  """
  stem = Path(stem)
  stem.parent.mkdir(parents=True, exist_ok=True)
  mp4 = stem.parent / f"{stem.name}.mp4"
  gif = stem.parent / f"{stem.name}.gif"
  writer = None
  gif_every = max(1, math.ceil(fps / GIF_MAX_FPS))
  gif_frames = []
  with warnings.catch_warnings():  # ffmpeg is fork-exec'ed at once: JAX's fork warning is moot
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    if "mp4" in formats:
      import imageio.v2 as imageio
      writer = imageio.get_writer(mp4, fps=fps, codec="libx264", quality=7, macro_block_size=2,
                                  ffmpeg_log_level="error")
    _encode(images, writer, gif_frames, gif_every, formats)
  out = [mp4] if writer is not None else []
  if gif_frames:
    gif_frames[0].save(gif, save_all=True, append_images=gif_frames[1:], loop=0,
                       duration=round(1000 * gif_every / fps))
    out.append(gif)
  return out


def _encode(images, writer, gif_frames: list, gif_every: int, formats) -> None:
  try:
    for i, img in enumerate(images):
      if writer is not None:
        writer.append_data(img)
      if "gif" in formats and i % gif_every == 0:
        im = Image.fromarray(img)
        if im.width > GIF_MAX_WIDTH:
          im = im.resize((GIF_MAX_WIDTH, round(im.height * GIF_MAX_WIDTH / im.width)),
                         Image.LANCZOS)
        gif_frames.append(im.quantize(colors=128))
  finally:
    if writer is not None:
      writer.close()


def render_video(spec, stem: str | Path, t_start: float, t_end: float, fps: float = 30.0,
                 playback: float = 0.25, width: int = 640, height: int = 480,
                 overlay: bool = True, formats=("mp4", "gif")) -> dict:
  """Re-simulates run specification ``spec`` to ``t_end`` (s) and writes the video of
  [t_start, t_end].

  ``playback``: simulated seconds per video second (0.25 = 4x slow motion). Returns the paths,
  the frame count and the replay.
  """
  frame_dt = playback / fps
  replay = simulate(spec, t_start, t_end, frame_dt)
  pr = spec.protocol
  split = (pr.t_split_s, pr.t_post_s) if pr.ratio != 1.0 else (None, None)
  paths = write_video(frames(replay, width, height, frame_dt, overlay, *split, spec.model.file),
                      stem, fps, formats)
  return {"paths": paths, "n_frames": len(replay.time), "replay": replay}


# --- Parameters: a protocol, or one cell of a sweep result --------------------------------------

def protocol_spec(kind: str, speed_m_per_min: float, ratio: float, t_split: float,
                  t_post: float, cerebellum: bool, alpha: float | None, fast_side: int = 1,
                  duration: float | None = None):
  """The run specification of a tied or split-belt protocol (speeds m/min, times s, alpha
  rad/s; None = the controller file's)."""
  duration = duration or max(t_post, 1.0)
  prot = (SP.ProtocolSpec.tied(speed_m_per_min, duration) if kind == "tied" else
          SP.ProtocolSpec(base_speed_m_per_min=speed_m_per_min, duration_s=duration,
                          ratio=ratio, t_split_s=t_split, t_post_s=t_post,
                          fast_side=SP.FAST_SIDES[fast_side]))
  return SP.RunSpec(protocol=prot, learning=SP.LearningSpec(enabled=bool(cerebellum),
                                                             alpha=alpha))


def parse_cell(text: str) -> dict[str, float]:
  """``"ratio=1.5,alpha=0.3,seed=0"`` -> {name: value}; ValueError naming the bad part."""
  out = {}
  for part in [p.strip() for p in text.split(",") if p.strip()]:
    name, sep, value = part.partition("=")
    try:
      if not sep or not name.strip():
        raise ValueError
      out[name.strip()] = float(value)
    except ValueError:
      raise ValueError(f"{part!r} is not NAME=NUMBER") from None
  if not out:
    raise ValueError("no NAME=NUMBER pairs")
  return out


def _axis_name(name: str, axes: list[str]) -> str:
  if name in axes:
    return name
  hits = [a for a in axes if a.split(".")[-1] == name]
  if len(hits) != 1:
    raise ValueError(f"{name!r} is {'ambiguous' if hits else 'not an axis'}; axes: "
                     f"{', '.join(axes)}")
  return hits[0]


def select_cell(coords: dict[str, np.ndarray], wanted: dict[str, float]) -> dict[str, int]:
  """Axis name -> index of the coordinate equal to the wanted value (relative 1e-3 or the same
  3 significant digits). Names may be the last dotted part (``alpha``); axes of one value may
  be left out. ValueError names the axis, the value and the allowed values."""
  axes = list(coords)
  idx = {}
  for name, v in wanted.items():
    a = _axis_name(name, axes)
    c = np.asarray(coords[a], float)
    ok = np.flatnonzero(np.isclose(c, v, rtol=1e-3, atol=0.0) |
                        np.array([f"{x:.3g}" == f"{v:.3g}" for x in c]))
    if len(ok) == 0:
      raise ValueError(f"{a} = {v!r} is not in the sweep; allowed: "
                       + ", ".join(f"{x:.4g}" for x in c))
    idx[a] = int(ok[0])
  for a in axes:
    if a not in idx:
      if len(coords[a]) != 1:
        raise ValueError(f"axis {a} missing; give one of " + ", ".join(f"{x:.4g}" for x in coords[a]))
      idx[a] = 0
  return idx


def sweep_cell(results: str | Path, cell: str) -> dict:
  """Rebuilds the params of one cell of a sweep result (its directory, ``results.zarr`` or a
  ``dataset.nc``).

  Returns {"params", "duration" (s), "index" (axis -> index), "values" (axis -> value),
  "status" (analysis.cells.STATUS name)}. ValueError for a bad cell description.
  """
  ds = S.load(results, strides=False)
  axes = list(ds["status"].dims)
  batch = BatchSpec(S.stored_spec(ds), axes_of(ds.attrs["config"], axes))
  coords = {a: np.asarray(ds[a].values, float) for a in axes}
  idx = select_cell(coords, parse_cell(cell))
  spec = batch.cell(int(np.ravel_multi_index([idx[a] for a in axes], batch.shape)))
  status = int(ds["status"].isel({a: i for a, i in idx.items()}).values)
  return {"spec": spec, "duration": spec.protocol.duration_s,
          "index": idx, "values": {a: float(coords[a][i]) for a, i in idx.items()},
          "status": STATUS[status] if status >= 0 else "not computed"}
