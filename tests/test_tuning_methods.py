"""The tuning methods as (init, step) pairs on cheap analytic losses (no rollout): each lowers a
quadratic from two starts, and the non-finite safeguard keeps a start's point, then freezes it."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mjx_mouse.tuning import driver as D, gradients as G, methods as M

A = jnp.array([1.0, -2.0, 0.5])


def _quad(z):
  """A bowl with its minimum at A; terms: the first coordinate."""
  return jnp.sum((z["x"] - A) ** 2), {"x0": z["x"][0]}


Z0 = {"x": jnp.array([[3.0, 0.0, 0.0], [-1.0, 1.0, 2.0]])}


def _run(method, steps, key=jax.random.key(0)):
  state = method.init(Z0, key)
  losses = [state.evaluation.loss]
  for _ in range(steps):
    state = method.step(state)
    losses.append(state.evaluation.loss)
  return state, np.array(losses)


@pytest.mark.parametrize("name", ["gradient", "smoothed", pytest.param("cma_es", marks=pytest.mark.slow)])
def test_each_method_lowers_a_quadratic_from_both_starts(name):
  opt = optax.chain(optax.clip_by_global_norm(10.0), optax.sgd(0.2))
  method = {"gradient": lambda: M.gradient_descent(G.plain_value_and_grad(_quad, "reverse"), opt),
            "smoothed": lambda: M.gradient_descent(G.smoothed_value_and_grad(_quad, 4, 0.1), opt,
                                                   cost=4),
            "cma_es": lambda: M.cma_es(_quad, 8, 0.5)}[name]()
  state, losses = _run(method, 15)
  assert losses.shape == (16, 2) and np.all(np.isfinite(losses))
  start = np.array([float(_quad({"x": Z0["x"][i]})[0]) for i in range(2)])
  if name != "smoothed":  # init evaluates the starts (smoothed: its best sample around each)
    np.testing.assert_allclose(losses[0], start, rtol=1e-6)
  assert np.all(losses.min(axis=0) < 0.05 * start)
  e = state.evaluation
  assert e.cost == {"gradient": 1, "smoothed": 4, "cma_es": 8}[name] == method.cost
  assert e.point["x"].shape == (2, 3) and np.asarray(e.terms["x0"]).shape == (2,)
  # the reported loss is that of the reported point
  np.testing.assert_allclose(e.loss, [float(_quad({"x": e.point["x"][i]})[0]) for i in range(2)],
                             rtol=1e-5)
  result = method.result(state)["x"]
  if name == "cma_es":  # each start's best of the generations
    np.testing.assert_allclose([float(_quad({"x": result[i]})[0]) for i in range(2)],
                               np.nanmin(losses[1:], axis=0), rtol=1e-5)
  else:
    np.testing.assert_array_equal(result, state.z["x"])


def test_gradient_descent_is_pure():
  """The same state stepped twice gives the same next state (no hidden mutation)."""
  method = M.gradient_descent(G.plain_value_and_grad(_quad, "reverse"), optax.adam(0.1))
  s0 = method.init(Z0, jax.random.key(1))
  a, b = method.step(s0), method.step(s0)
  np.testing.assert_array_equal(a.z["x"], b.z["x"])
  np.testing.assert_array_equal(s0.z["x"], Z0["x"])


def _nan_after(call: int, start: int):
  """A plain-gradient estimator of the bowl whose loss (and gradient) is NaN for ``start`` from
  its ``call``-th call (from 0) on."""
  calls = []
  real = G.plain_value_and_grad(_quad, "reverse")

  def vg(z, key):
    (v, terms), g, point = real(z, key)
    if len(calls) >= call:
      v = v.at[start].set(jnp.nan)
      g = {"x": g["x"].at[start].set(jnp.nan)}
    calls.append(1)
    return (v, terms), g, point
  return vg


def test_nonfinite_start_keeps_its_point_then_is_frozen_after_max_nonfinite():
  inner = M.gradient_descent(_nan_after(3, 1), optax.sgd(0.1), backtrack=True)
  method = M.apply_if_finite(inner, max_nonfinite=3)
  state = method.init(Z0, jax.random.key(0))
  seen = []
  for _ in range(8):
    state = method.step(state)
    e = state.evaluation
    seen.append((e.nonfinite.tolist(), e.frozen.tolist(), e.active.tolist(),
                 np.asarray(state.inner.z["x"][1]).copy()))
  nonfinite, frozen, active, z1 = zip(*seen)
  # evaluations 3, 4, 5 of start 1 are NaN (steps 3..5 here, init was evaluation 0)
  assert [n[1] for n in nonfinite[:5]] == [False, False, True, True, True]
  assert [f[1] for f in frozen] == [False, False, False, False, True, False, False, False]
  assert [a[1] for a in active] == [True] * 4 + [False] * 4
  # after the first NaN the start moves from its best point (evaluated at step 2), not from the
  # NaN one: steps 4 and 5 both start there, the second half as long (backtracking)
  best = np.asarray(state.inner.own_z["x"][1])
  assert np.all(np.isfinite(best)) and not np.array_equal(best, z1[2])
  np.testing.assert_allclose(z1[4] - best, 0.5 * (z1[3] - best), rtol=1e-6)
  # frozen at its best so far: back there, and no more updates
  np.testing.assert_array_equal(z1[5], best)
  np.testing.assert_array_equal(z1[-1], best)
  # the other start is untouched by start 1's failure
  assert not any(n[0] for n in nonfinite) and all(a[0] for a in active)
  assert state.evaluation.loss[0] < 0.5 * float(_quad({"x": Z0["x"][0]})[0])


def test_without_backtracking_a_nonfinite_start_is_frozen_at_once():
  method = M.apply_if_finite(M.gradient_descent(_nan_after(2, 0), optax.adam(0.1)), 1)
  state = method.init(Z0, jax.random.key(0))
  state = method.step(state)
  state = method.step(state)  # evaluation 2: start 0 NaN
  e = state.evaluation
  assert e.nonfinite.tolist() == [True, False] and e.frozen.tolist() == [True, False]
  assert e.active.tolist() == [False, True] and e.counts.tolist() == [True, True]
  z0 = np.asarray(state.inner.z["x"][0])
  state = method.step(state)
  np.testing.assert_array_equal(state.inner.z["x"][0], z0)
  assert not state.evaluation.counts[0]  # a frozen start's evaluations no longer count


@pytest.mark.slow
def test_driver_records_every_phase_and_the_best_so_far():
  """Two phases (CMA-ES, then gradient descent from each start's best), as hybrid runs them."""
  bests = []
  rec = D.Record(2, lambda z: z, lambda best: bests.append(best["loss"]), lambda *a: None)
  opt = optax.sgd(0.1)
  phases = (M.Phase(M.cma_es(_quad, 6, 0.5), jax.random.key(2), 3, "generation"),
            M.Phase(M.apply_if_finite(M.gradient_descent(
                G.plain_value_and_grad(_quad, "reverse"), opt), 1), jax.random.key(1), 4, "step"))
  D.drive(phases, Z0, rec)
  assert rec.phase == ["generation"] * 4 + ["step"] * 5
  assert rec.rollouts[-1] == rec.spent == 1 + 3 * 6 + 5
  assert bests == sorted(bests, reverse=True) and bests[-1] == rec.best["loss"]
  hist = np.array(rec.hist)
  assert rec.best["loss"] == pytest.approx(np.nanmin(hist))
  # the gradient phase starts at each start's best of the generations
  np.testing.assert_allclose(hist[4], np.nanmin(hist[1:4], axis=0), rtol=1e-6)


def _evaluation(loss, x, counts=None):
  """One iteration's evaluation of one start per entry of ``loss`` at the points ``x`` (S, D)."""
  n = len(loss)
  return M.Evaluation(np.asarray(loss, float), {"v": np.asarray(loss, float)},
                      {"x": np.asarray(x, float)}, 1,
                      np.ones(n, bool) if counts is None else np.asarray(counts),
                      np.ones(n, bool), np.zeros(n, bool), np.zeros(n, bool))


# start 0's evaluations, one per iteration: (loss, point); its points a, b come back
A_, B_, C_, D_, E_ = ([v, 0.0] for v in (1.0, 2.0, 3.0, 4.0, 5.0))
SEQUENCE = [(5.0, A_), (3.0, B_), (5.0, A_), (4.0, C_), (1.0, D_), (2.5, B_), (np.nan, E_),
            (6.0, E_), (0.5, E_)]


@pytest.mark.parametrize("keep", [1, 3])
def test_record_keeps_each_starts_lowest_loss_distinct_points(keep):
  """Per start the ``keep`` lowest losses, each point once (evaluated again: its lower loss and
  that iteration), a non-finite or non-counting evaluation never; the first is its best."""
  rec = D.Record(2, lambda z: z, lambda best: None, lambda *a: None, keep=keep)
  for k, (v, x) in enumerate(SEQUENCE):
    # start 1: a constant point, counting only from iteration 4
    rec.add(_evaluation([v, 10.0 - k], [x, [9.0, 9.0]], counts=[True, k >= 4]), "step", k)
  got = [(c["loss"], c["step"], c["x"]["x"].tolist(), c["terms"]["v"]) for c in rec.candidates[0]]
  want = [(0.5, 8, E_, 0.5), (1.0, 4, D_, 1.0), (2.5, 5, B_, 2.5)][:keep]
  assert got == want
  assert rec.own_best[0] == 0.5 and rec.own_step[0] == 8 and rec.own_x[0]["x"].tolist() == E_
  # start 1 evaluates one point again and again, its loss falling: one candidate, the last
  assert [(c["loss"], c["step"]) for c in rec.candidates[1]] == [(2.0, 8)]
  assert rec.best == {"loss": 0.5, "step": 8, "start": 0, "x": rec.own_x[0],
                      "terms": {"v": 0.5}}
