"""The gait-range requirements on simulated gaits of the default controller (models/controller.toml) over its stated
range, 3-15 m/min tied: a clean swing, debounce-independent events, entrainment.

Uses the session's tied trials at 6, 9 and 12 m/min (conftest) and one more batch at 3 and
15 m/min tied and 6:9 and 6:12 m/min splits (fast belt right from 1 s).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import GAIT_DURATION, GAIT_SPEEDS, SETTLE
from mjx_mouse.analysis import gait
from mjx_mouse.core import params as P, protocol, recorder, rollout as R

# Every test here reads closed-loop trials over the belt-speed range (7 s runs, 1 ms traces).
pytestmark = pytest.mark.slow

RANGE = (("tied", 3.0), ("tied", 15.0), ("split", 9.0), ("split", 12.0))  # split: 6 m/min slow, 9 or 12 fast


@pytest.fixture(scope="module")
def range_trials(hindlimb, default):
  params, sim = default
  plist = []
  for kind, v in RANGE:
    pr = protocol.tied(v / 60) if kind == "tied" else protocol.split_belt(0.1, v / 6.0, 1.0, 1e3)
    plist.append(params._replace(protocol=pr))
  # GAIT_DURATION (was 5 s): the shapes of gait_trials, so its compilation is reused
  cfg = R.SimConfig.from_table(sim, duration=GAIT_DURATION,
                               record_every=int(round(1e-3 / hindlimb.timestep)))
  state, trace = jax.jit(jax.vmap(functools.partial(R.rollout, hindlimb, cfg)))(P.stack(plist))
  return np.asarray(state.finite), jax.tree.map(np.asarray, trace)


def _all(gait_trials, range_trials):
  """(name, time, contact, toe, phase, n_resets) of every trial."""
  out = []
  for trials, names in ((gait_trials, [f"tied {v:g}" for v in GAIT_SPEEDS]),
                        (range_trials, [f"{k} {v:g}" for k, v in RANGE])):
    fin, tr = trials
    for i, name in enumerate(names):
      assert fin[i], name
      out.append((name, tr.time[i], tr.contact[i], tr.toe[i], tr.phase[i], tr.n_resets[i]))
  return out


def test_no_contact_run_shorter_than_8_ms(gait_trials, range_trials):
  """The contact_flicker.py rule: no stance or swing run < 8 ms after the first 0.5 s."""
  for name, t, c, *_ in _all(gait_trials, range_trials):
    short, stances = gait.flickers(t, c, t_start=0.5, min_run=0.008)
    assert short.tolist() == [0, 0], name
    assert min(stances) >= 8, name


def test_the_swing_clears_the_belt(hindlimb, gait_trials, range_trials):
  """Minimum toe clearance in mid-swing above 1 mm in every trial, both legs."""
  radius = float(hindlimb.mj_model.geom_size[hindlimb.mj_model.geom("toe_l").id, 0])
  for name, t, c, toe, *_ in _all(gait_trials, range_trials):
    clr = gait.swing_clearance(t, c, toe[..., 2], radius, t_start=SETTLE)
    for leg in range(2):
      assert clr[leg].size >= 3 and clr[leg].min() > 1e-3, (name, leg, clr[leg])  # > 1 mm


@pytest.mark.xfail(strict=True, reason=(
    "holds for models/controllers/stance_hold_3_15.toml (its design: F starts 10-11 ms before liftoff), not "
    "for the default (found by tuning problem 6b): its toe leaves the belt BEFORE the F pulse "
    "starts, pulled off by the belt: liftoff to the phase crossing cpg.onset[0] = 0.168 rad "
    "37-38 / 26-27 / 22 / 22 / 20-21 ms, to the hip-reflex reset 28 / 15-16 / 8-9 / 7-8 / 5-6 ms, "
    "at 3 / 6 / 9 / 12 / 15 m/min in mjx-mouse run --duration 8 traces after 2 s; its swing is "
    "still clean (tests above)"))
def test_flexion_starts_before_the_toe_leaves(hindlimb, default, gait_trials, range_trials):
  """The F pulse onset (the phase crossing cpg.onset[0]) precedes each liftoff by 5-50 ms."""
  f_on = float(np.asarray(default[0].cpg.onset)[0])
  for name, t, c, toe, phase, _ in _all(gait_trials, range_trials):
    for leg in range(2):
      at, new = gait.transitions(c[:, leg], 10)
      p = phase[:, leg]
      onsets = np.flatnonzero((p[:-1] < f_on) & (p[1:] >= f_on)) + 1
      los = at[~new][t[at[~new]] >= SETTLE]
      assert los.size >= 3, name
      for lo in los:
        before = onsets[onsets <= lo]
        assert before.size and 5e-3 <= t[lo] - t[before[-1]] <= 0.05, (name, leg, t[lo])


def test_event_dates_do_not_move_with_the_debounce_on_real_traces(gait_trials, range_trials):
  """Offline and online detection, debounce 5 to 20 ms: the same dates (1 ms traces). Events in
  the last 25 ms are left out: a run cut off by the end of the trace may be too short to
  persist for the longer debounces."""
  for name, t, c, *_ in _all(gait_trials, range_trials):
    end = len(t) - 25
    early = lambda a: a[(a >= 0) & (a < end)]
    ref = gait.detect_events(c, 5)
    for leg in range(2):
      assert len(early(ref.touchdown[leg])) >= 10, name
    for n in (8, 10, 15, 20):
      ev = gait.detect_events(c, n)
      for leg in range(2):
        np.testing.assert_array_equal(early(ev.touchdown[leg]), early(ref.touchdown[leg]), err_msg=name)
        np.testing.assert_array_equal(early(ev.liftoff[leg]), early(ref.liftoff[leg]), err_msg=name)
    # the online recorder fed the same 1 ms contacts (a step = a sample)
    for n in (5, 20):
      def body(s, inp):
        i, cc = inp
        return recorder.step(s, cc, i, jnp.zeros(2), n)[0], None
      xs = (jnp.arange(len(t), dtype=jnp.float32), jnp.asarray(c, bool))
      st, _ = jax.lax.scan(body, recorder.init(64), xs)
      for leg in range(2):
        td = early(ref.touchdown[leg])
        got = np.asarray(st.td_t[leg])
        got = got[np.isfinite(got) & (got < end)]
        # the recorder starts from "no contact": a stance at the start is one more touchdown
        np.testing.assert_array_equal(got[-len(td):], td.astype(np.float32), err_msg=name)
        lo = early(ref.liftoff[leg])
        got = np.asarray(st.lo_t[leg])
        got = got[np.isfinite(got) & (got < end)]
        np.testing.assert_array_equal(got[-len(lo):], lo.astype(np.float32), err_msg=name)


def test_entrainment_over_the_range(gait_trials, range_trials):
  """One reset per stride at every tied speed 3-15 m/min; frequency rises, stance shortens."""
  rows = {}
  for name, t, c, toe, _, nr in _all(gait_trials, range_trials):
    if not name.startswith("tied"):
      continue
    ev = gait.detect_events(c, 10)
    rows[float(name.split()[1])] = (t, ev, nr)
  f, stance = {}, {}
  for v, (t, ev, nr) in sorted(rows.items()):
    per_leg_f, per_leg_st = [], []
    for leg in range(2):
      td, lo = ev.touchdown[leg], ev.liftoff[leg]
      keep = t[td] >= SETTLE
      td, lo = td[keep], lo[keep]
      assert len(td) >= 4, v
      resets = nr[td[-1], leg] - nr[td[0], leg]
      assert 0.9 <= resets / (len(td) - 1) <= 1.1, (v, leg, resets, len(td))
      per_leg_f.append(1 / np.mean(np.diff(t[td])))
      per_leg_st.append(np.mean(t[lo[:-1]] - t[td[:-1]]))
    f[v], stance[v] = np.mean(per_leg_f), np.mean(per_leg_st)
  speeds = sorted(f)
  assert speeds == [3.0, 6.0, 9.0, 12.0, 15.0]
  assert all(f[a] < f[b] for a, b in zip(speeds, speeds[1:])), f
  assert all(stance[a] > stance[b] for a, b in zip(speeds, speeds[1:])), stance


def test_split_belts_keep_one_to_one_stepping(range_trials):
  fin, tr = range_trials
  for i, (kind, v) in enumerate(RANGE):
    if kind != "split":
      continue
    t, c = tr.time[i], tr.contact[i]
    ev = gait.detect_events(c, 10)
    n = [int(np.sum(t[ev.touchdown[leg]] >= 2.0)) for leg in range(2)]
    assert abs(n[0] - n[1]) <= 1 and min(n) >= 8, (v, n)
