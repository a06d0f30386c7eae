"""Learning rules of the cerebellar module (core/cerebellum.py, config/learning.py): hand values
per rule, the linear limit, the two-rate model's step response against the reference file's
computed one (shared/reference/cpg_cerebellum_gait.md §8), signs, and config errors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_mouse.config import batch as BA
from mjx_mouse.config import learning as L
from mjx_mouse.config import spec as SP
from mjx_mouse.config.errors import ConfigError
from mjx_mouse.core import cerebellum as cb
from mjx_mouse.core import params as P
from mjx_mouse.paths import CONFIGS_DIR
from mjx_mouse.core import recorder

SLOW, FAST = jnp.int32(0), jnp.int32(1)


def _params(**kw):
  base = dict(alpha=jnp.float32(0.5), enabled=jnp.asarray(True), y_max=jnp.float32(1.0),
              signed=jnp.asarray(True))
  base.update({k: jnp.asarray(v) for k, v in kw.items()})
  return cb.CerebellumParams(**base)


def test_one_state_update_equals_the_papers_rule():
  """Neutral rule keys: update_states is cerebellum.update (the paper's rule) exactly."""
  p = _params(alpha=0.7)
  x = jnp.zeros((2, 2)).at[0].set(jnp.array([-0.1, 0.1]))
  for e in (0.003, -0.02, 0.4):
    x_new, y = cb.update_states(p, x, jnp.float32(e), SLOW, FAST)
    ref = cb.update(x[0], jnp.float32(e), p.alpha, SLOW, FAST, p.y_max)
    np.testing.assert_array_equal(y, ref)
    np.testing.assert_array_equal(x_new[1], [0.0, 0.0])  # the second process stays at 0
    x = x_new


def test_retention_hand_values_and_signs():
  """y <- a y -/+ alpha e: a = 0.9, alpha = 2, e = 0.01 from y = (-0.2, 0.2)."""
  p = _params(alpha=2.0, retention=0.9)
  x = jnp.zeros((2, 2)).at[0].set(jnp.array([-0.2, 0.2]))
  _, y = cb.update_states(p, x, jnp.float32(0.01), SLOW, FAST)
  np.testing.assert_allclose(y, [0.9 * -0.2 - 0.02, 0.9 * 0.2 + 0.02], rtol=1e-6)
  # no error: y decays geometrically toward y0 (here y0 = (0.1, -0.1))
  p = _params(alpha=2.0, retention=0.5, y0=jnp.array([0.1, -0.1]))
  x = jnp.zeros((2, 2)).at[0].set(jnp.array([0.4, 0.4]))
  _, y = cb.update_states(p, x, jnp.float32(0.0), SLOW, FAST)
  np.testing.assert_allclose(y, [0.1 + 0.2, -0.1 + 0.2], rtol=1e-6)


def test_two_rate_hand_values():
  p = _params(alpha=1.0, retention=0.8, alpha_slow=0.1, retention_slow=0.99)
  x = jnp.array([[-0.1, 0.1], [-0.3, 0.3]])
  x_new, y = cb.update_states(p, x, jnp.float32(0.05), SLOW, FAST)
  np.testing.assert_allclose(x_new, [[-0.08 - 0.05, 0.08 + 0.05], [-0.297 - 0.005, 0.297 + 0.005]],
                             rtol=1e-6)
  np.testing.assert_allclose(y, x_new.sum(0), rtol=1e-6)
  # bound: y and each process stay within +/- y_max
  x_new, y = cb.update_states(p._replace(y_max=jnp.float32(0.4)), jnp.array([[-0.3, 0.3], [-0.3, 0.3]]),
                              jnp.float32(1.0), SLOW, FAST)
  assert np.all(np.abs(np.asarray(y)) <= 0.4 + 1e-7) and np.all(np.abs(np.asarray(x_new)) <= 0.4 + 1e-7)


def test_normalised_error_hand_values():
  """e_t t_ref / T with T the mean of the known stride periods; 1 before any is known."""
  p = _params(normalise=True, t_ref=0.3)
  np.testing.assert_allclose(cb.signal(p, jnp.float32(0.02), jnp.array([0.25, 0.35])),
                             0.02 * 0.3 / 0.3, rtol=1e-6)
  np.testing.assert_allclose(cb.signal(p, jnp.float32(0.02), jnp.array([0.4, 0.0])),
                             0.02 * 0.3 / 0.4, rtol=1e-6)
  np.testing.assert_allclose(cb.signal(p, jnp.float32(0.02), jnp.zeros(2)), 0.02, rtol=1e-7)
  # off: e_t unchanged; bounded after normalising
  assert float(cb.signal(_params(t_ref=0.3), jnp.float32(0.02), jnp.array([0.5, 0.5]))) == \
      pytest.approx(0.02, rel=1e-7)
  q = _params(normalise=True, t_ref=0.3, e_max=0.01)
  np.testing.assert_allclose(cb.signal(q, jnp.float32(0.02), jnp.array([0.6, 0.6])),
                             0.01 * np.tanh(1.0), rtol=1e-6)


def test_bounded_rule_tends_to_the_linear_one():
  """e_max tanh(e / e_max) -> e as e_max -> inf (relative gap about (e / e_max)^2 / 3)."""
  e = jnp.float32(0.004)
  for e_max, tol in ((0.04, 4e-3), (0.4, 4e-5)):
    got = float(cb.teaching_signal(e, jnp.float32(e_max)))
    assert abs(got / 0.004 - 1) < tol
  assert float(cb.teaching_signal(e, jnp.float32(jnp.inf))) == float(e)


def test_pattern_shift_proportions():
  y = jnp.array([-0.2, 0.3])
  f, e1 = cb.pattern_shift(_params(), y)
  np.testing.assert_array_equal(f, y) and np.testing.assert_array_equal(e1, y)
  f, e1 = cb.pattern_shift(_params(split_flexion=1.5, split_e1=0.0), y)
  np.testing.assert_allclose(f, 1.5 * y) and np.testing.assert_array_equal(e1, [0.0, 0.0])


def _strides(n):
  """n alternating strides with double support: slow DS 30 steps, fast DS 12 steps."""
  seg = [(20, 1, 0), (30, 1, 1), (40, 0, 1), (12, 1, 1)]
  return np.concatenate([np.tile([s, f], (k, 1)) for _ in range(n) for k, s, f in seg]).astype(bool)


def _run(p, contacts, dt=1e-3):
  def body(carry, inp):
    rec, s = carry
    i, c = inp
    rec, td, lo = recorder.step(rec, c, i * dt, jnp.zeros(2), 1)
    s, _ = cb.step(p, s, lo, td, rec.last_td, rec.last_lo, SLOW, FAST)
    return (rec, s), s.n_updates
  c = jnp.asarray(contacts)
  (_, s), n = jax.lax.scan(body, (recorder.init(64), cb.init(p)),
                           (jnp.arange(len(c), dtype=jnp.float32), c))
  return s, np.asarray(n)


@pytest.mark.slow
def test_once_per_stride_halves_the_updates_and_periods_are_measured():
  c = _strides(6)
  s2, _ = _run(_params(alpha=0.1), c)
  s1, _ = _run(_params(alpha=0.1, once_per_stride=True), c)
  assert int(s2.n_updates) == 2 * int(s1.n_updates) - 1 or int(s2.n_updates) == 2 * int(s1.n_updates)
  np.testing.assert_allclose(s1.period, [0.102, 0.102], atol=1e-6)  # 20 + 30 + 40 + 12 steps
  # e_t = 30 - 12 ms > 0: the fast leg's y grows, the slow leg's falls, mirror-symmetric
  assert float(s1.y[1]) > 0 and float(s1.y[0]) == pytest.approx(-float(s1.y[1]))


def _reference_protocol(p, g=0.5, n=(200, 400, 400)):
  """The rule on a linear plant e = P - g (y_f - y_s), one update per stride (§8 protocol)."""
  target = np.concatenate([np.zeros(n[0]), np.ones(n[1]), np.zeros(n[2])])
  x = jnp.zeros((2, 2))
  es, ys = [], []
  for pt in target:
    y = x.sum(0)
    e = pt - g * float(y[1] - y[0])
    es.append(e)
    x, y = cb.update_states(p, x, jnp.float32(e), SLOW, FAST)
    ys.append(float(x[:, 1].sum()))
  return np.array(es), np.array(ys)


@pytest.mark.slow
def test_two_rate_step_response_matches_the_reference_computation():
  """Roemmich et al. 2016 parameters (reference file §8): with g = 0.5 the fast leg's processes
  are the reference's x_f and x_s, and the computed step response is reproduced: 50 / 63 / 90 /
  95 % of the end-of-split state (0.876) after 7 / 11 / 126 / 200 split strides, residual error
  0.46 / 0.29 / 0.12 after 10 / 50 / 400, first washout error -0.88, 37 % after 11, 10 % after
  136 washout strides."""
  p = _params(alpha=0.0918, retention=0.9335, alpha_slow=0.0143, retention_slow=0.9978,
              y_max=10.0)
  e, x = _reference_protocol(p)
  split, wash = x[200:600], e[600:]
  end = split[-1]
  assert end == pytest.approx(0.876, abs=5e-4)
  first = [int(np.argmax(split >= f * end)) + 1 for f in (0.5, 0.63, 0.9)]
  assert first == [7, 11, 126]
  # "95 % after 200": 94.99 % after 200 strides (the reference rounds), 95 % after 201
  assert split[199] / end == pytest.approx(0.95, abs=1e-3) and split[200] / end >= 0.95
  np.testing.assert_allclose([e[200 + 10], e[200 + 50], e[599]], [0.46, 0.29, 0.12], atol=6e-3)
  assert wash[0] == pytest.approx(-0.88, abs=5e-3)
  rel = wash / wash[0]
  assert int(np.argmax(rel <= 0.37)) == 11 and int(np.argmax(rel <= 0.10)) == 136
  # one state (alpha_slow = 0) cannot: its washout decays at its split rate
  q = _params(alpha=0.0918, retention=0.9335, y_max=10.0)
  e1, _ = _reference_protocol(q)
  assert abs(e1[599]) > 0.3  # large residual error with forgetting and no slow process


@pytest.mark.slow
def test_retention_steady_state_and_time_constant():
  """Linear plant: e* = e0 (1 - a) / (1 - a + 2 alpha g), per-update factor a - 2 alpha g."""
  a, alpha, g = 0.98, 0.2, 0.05
  p = _params(alpha=alpha, retention=a, y_max=10.0)
  e, _ = _reference_protocol(p, g=g, n=(0, 600, 0))
  assert e[-1] == pytest.approx((1 - a) / (1 - a + 2 * alpha * g), rel=1e-3)
  lam = a - 2 * alpha * g
  d = e - e[-1]
  assert d[20] / d[10] == pytest.approx(lam ** 10, rel=1e-3)


def test_rules_file_and_resolve():
  names = set(L.rules())
  assert {"linear", "bounded", "normalised", "per_stride", "retention", "two_rate", "off"} <= names
  lin = SP.resolve(SP.RunSpec(learning=SP.LearningSpec(rule="linear"))).params.cerebellum
  bnd = SP.resolve(SP.RunSpec()).params.cerebellum
  assert math.isinf(float(lin.e_max)) and float(bnd.e_max) == pytest.approx(0.01)
  assert float(lin.alpha) == float(bnd.alpha)  # the controller file's alpha
  tr = SP.resolve(SP.RunSpec(learning=SP.LearningSpec(rule="two_rate", retention=0.95)))
  c = tr.params.cerebellum
  assert bool(c.once_per_stride) and float(c.retention) == pytest.approx(0.95)  # field after rule
  assert float(c.alpha_slow) == pytest.approx(L.rules()["two_rate"]["alpha_slow"])
  # the same rule through [fixed] of a spec, and every shape key neutral where a rule omits it
  fx = SP.resolve(SP.RunSpec(fixed=(("cerebellum.rule", "retention"),))).params.cerebellum
  assert float(fx.retention) == pytest.approx(L.rules()["retention"]["retention"])
  assert math.isinf(float(fx.e_max)) and not bool(fx.normalise)
  # the controller file without rule keys gives the neutral values
  base, _ = P.default_params()
  for k, v in P.RULE_NEUTRAL.items():
    assert float(getattr(base.cerebellum, k)) == float(v)


@pytest.mark.parametrize("make, message", [
    (lambda: SP.LearningSpec(rule="hebbian"), "learning.rule = 'hebbian': must be one of ["),
    (lambda: SP.LearningSpec(retention=1.5), "learning.retention = 1.5: must be > 0 and <= 1"),
    (lambda: SP.LearningSpec(retention=0.0), "learning.retention = 0.0: must be > 0 and <= 1"),
    (lambda: SP.LearningSpec(retention_slow=-1.0), "learning.retention_slow = -1.0: must be > 0"),
    (lambda: SP.LearningSpec(alpha_slow=-0.1), "learning.alpha_slow = -0.1: must be >= 0"),
    (lambda: SP.LearningSpec(t_ref=0.0), "learning.t_ref = 0.0: must be > 0 and <= 10 s"),
    (lambda: SP.LearningSpec(split_e1=3.0), "learning.split_e1 = 3.0: must be >= -2 and <= 2"),
    (lambda: SP.LearningSpec(normalise=1), "learning.normalise = 1: must be true or false"),
    (lambda: SP.LearningSpec(once_per_stride="yes"), "learning.once_per_stride = 'yes': must be true"),
    (lambda: SP.RunSpec(fixed=(("cerebellum.rule", "nope"),)) and SP.resolve(
        SP.RunSpec(fixed=(("cerebellum.rule", "nope"),))), "fixed.cerebellum.rule = 'nope': must be one of"),
])
def test_bad_learning_values_are_one_line(make, message):
  with pytest.raises(ConfigError) as e:
    make()
  assert message in str(e.value) and "\n" not in str(e.value)


def test_sweep_and_experiment_configs_check_rules(tmp_path):
  from mjx_mouse import experiment as X, sweep as S
  text = (CONFIGS_DIR / "learning_rules_short.toml").read_text()
  paper = (CONFIGS_DIR / "paper.toml").read_text()
  q = tmp_path / "x.toml"
  for load, base, old, new, message in [
      (S.load_config, text, '"linear"', '"lineal"', "cerebellum.rule = 'lineal': must be one of"),
      (S.load_config, text, "[fixed]", '[fixed]\n"cerebellum.retention" = 1.2',
       "cerebellum.retention = 1.2: must be > 0 and <= 1"),
      (X.load_config, paper, "[learning]\n", '[learning]\nrule = "two_rates"\n',
       "learning.rule = 'two_rates': must be one of"),
      (X.load_config, paper, "[learning]\n", "[learning]\nsplit_flexion = 9.0\n",
       "learning.split_flexion = 9.0: must be >= -2")]:
    q.write_text(base.replace(old, new, 1))
    with pytest.raises(ConfigError, match=message) as e:
      load(q)
    assert "\n" not in str(e.value)
  # a valid rule reaches the experiment's sweep as its [learning] (the rule applied before the
  # explicit keys, spec.resolve)
  q.write_text(paper.replace("[learning]\n", '[learning]\nrule = "retention"\nretention = 0.9\n', 1))
  scfg = X.sweep_config(X.load_config(q), tmp_path / "exp")
  lr = scfg.spec.learning
  assert lr.rule == "retention" and lr.retention == 0.9
  assert lr.e_max == 0.01  # paper.toml sets e_max explicitly


def _short_sweep(tmp_path, name, fixed, axes):
  """tests/test_sweep.py's config with a 1.5 s protocol, one chunk, ``fixed`` and ``axes``."""
  from conftest import sweep_config as _config
  return _config(tmp_path, name, **{
      "chunk_memory_mb = 0.3": "chunk_memory_mb = 1.0",
      "t_split_s = 2.0": "t_split_s = 0.5", "t_post_s = 3.5": "t_post_s = 1.5",
      "duration_s = 5.0": "duration_s = 1.5",
      '"cerebellum.enabled" = true': '"cerebellum.enabled" = true\n' + fixed,
      '"protocol.ratio" = { list = [1.5, 2.0] }\n"cerebellum.alpha" = { log = [0.1, 1.0, 2] }':
      axes})


@pytest.mark.slow
def test_a_rule_axis_runs_in_one_batch_and_labels_the_dataset(tmp_path):
  """Rules are parameters of one graph: a sweep over rules runs them in one compiled batch; the
  dataset's rule coordinate holds the names; each cell's params are its resolved spec's."""
  from mjx_mouse import sweep as S
  from mjx_mouse.core import params as P
  p = _short_sweep(tmp_path, "rules", '"cerebellum.alpha" = 0.3',
                   '"cerebellum.rule" = { list = ["per_stride", "two_rate"] }\n'
                   '"protocol.ratio" = { list = [1.5] }')
  cfg = S.load_config(p)
  assert S.plan(cfg)["n_chunks"] == 1
  batch = BA.resolve_batch(cfg.batch).params
  for i in range(cfg.batch.n_cells):
    got = jax.tree.map(lambda x: x[i], batch)
    want = SP.resolve(cfg.batch.cell(i)).params
    for name in P.leaf_names(got):
      np.testing.assert_array_equal(np.asarray(P.get(got, name)), np.asarray(P.get(want, name)))
  # the rule's alpha overrides [fixed] (the axis comes after it)
  assert float(batch.cerebellum.alpha[0]) == pytest.approx(1.2)
  path = S.run(cfg, progress=False)
  ds = S.load(path)
  assert list(ds["cerebellum.rule"].values) == ["per_stride", "two_rate"]
  assert ds["status"].shape == (2, 1) and np.all(ds["status"].values == 0)
  # the Zarr store holds the names per cell (Zarr's string type), read back by xarray
  assert list(S.open_store(path)["cerebellum.rule"].values) == ["per_stride", "two_rate"]


def test_resolve_batch_with_rule_and_list_axes_equals_the_stacked_resolved_cells(tmp_path):
  """The engine's array-built params (``batch.resolve_batch``) with a rule axis between two
  other axes and a list-valued axis equal the resolved cells' leaf by leaf; the coordinates label the
  rule by name and the list-valued axis by index (its values in the attributes)."""
  import json
  from mjx_mouse import sweep as S
  p = _short_sweep(tmp_path, "c", "", '"cerebellum.alpha" = { list = [0.3, 0.9] }\n'
                   '"cerebellum.rule" = { list = ["off", "per_stride", "two_rate", "bounded"] }\n'
                   '"cerebellum.y0" = { list = [[-0.05, 0.05], 0.0] }\n'
                   '"cerebellum.retention" = { list = [1.0, 0.95] }')
  cfg = S.load_config(p)
  grid = cfg.batch.cells()
  cells = [SP.resolve(cfg.batch.cell(i)).params for i in range(3, 29)]
  want = P.stack(cells + [cells[-1]] * 2)
  got = BA.resolve_batch(cfg.batch, 3, 29, size=28).params
  for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(want), jax.tree.leaves(got)):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, path
    np.testing.assert_array_equal(a, b, err_msg=str(path))
  # a rule that sets alpha (per_stride, two_rate) overrides the alpha axis before it
  ax = cfg.axes
  want_alpha = [L.rules()[ax["cerebellum.rule"][i[1]]].get("alpha", ax["cerebellum.alpha"][i[0]])
                for i in grid[3:29]]
  np.testing.assert_array_equal(np.asarray(got.cerebellum.alpha)[:26], np.float32(want_alpha))
  assert len(set(want_alpha)) == 4
  coords = cfg.batch.coords()
  assert coords["cerebellum.rule"][:8].tolist() == ["off"] * 4 + ["per_stride"] * 4
  assert coords["cerebellum.y0"][:4].tolist() == [0.0, 0.0, 1.0, 1.0]
  c, attrs = BA.axis_coord("cerebellum.y0", cfg.axes["cerebellum.y0"])
  assert c.tolist() == [0.0, 1.0] and json.loads(attrs["values"]) == [[-0.05, 0.05], 0.0]
