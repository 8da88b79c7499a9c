"""The success criterion (jaxik.metrics.success): declared constraints, the criterion on them,
metrics as pytrees, verifiable tolerances, and solver claims re-checked by numpy FK.

The expected constraints are written out by hand here (``expected``), and the re-checks use
the plain-numpy forward kinematics of ``tests/reference.py``, so no jaxik code judges jaxik.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxik
import jaxik.metrics as M
from jaxik.metrics import success as S
from jaxik.solvers import SolverConfig
from jaxik.solvers.residual import constrained_parts, pose_criterion

import reference as ref

KEYS = M.names()


# ---------------------------------------------------------------------- hand-written truth
def expected(key: str):
    """(coords, axes) a base key pins down, written from the metric definitions (thesis 5)."""
    if key == "DiCaCo":
        return "xyz", ""
    if key.startswith("DiCaCo("):
        return key[7:-1], ""
    if key.startswith("EuDi"):
        return "xyz", ""            # zero distance <=> equal positions
    if key.startswith("AxInPr("):
        axes = key[7:-1]
        return "", (axes if len(axes) == 1 else "ijk")   # two axes fix the third
    return "", "ijk"                # every other orientation metric: the full rotation


def entry_parts(key: str):
    """Per residual entry of a base key: (coords, axes) it belongs to, or None when the
    entries only constrain together (a zero weight then keeps the whole part)."""
    if key == "DiCaCo" or key.startswith("DiCaCo("):
        return [(c, "") for c in expected(key)[0]]
    if key.startswith("AxInPr("):
        return [("", a) for a in key[7:-1]]
    return None


def expected_weighted(keys, w):
    """Hand rule for Weighted(diagonal w) of the '+'-join of ``keys``."""
    coords, axes, off = set(), set(), 0
    for k in keys:
        m = M.get(k)
        ws = w[off:off + m.size]
        per = entry_parts(k)
        if per is None:
            if np.any(ws != 0):
                c, a = expected(k)
                coords |= set(c)
                axes |= set(a)
        else:
            for (c, a), wi in zip(per, ws):
                if wi != 0:
                    coords |= set(c)
                    axes |= set(a)
        off += m.size
    if len(axes) >= 2:
        axes = set("ijk")
    if not coords and not axes:
        return "xyz", "ijk"         # declares nothing: judged on the full pose
    return "".join(c for c in "xyz" if c in coords), "".join(a for a in "ijk" if a in axes)


def masks(coords, axes):
    return (np.array([c in coords for c in "xyz"]), np.array([a in axes for a in "ijk"]))


def np_judge(kind, Ta, Tt, pos_tol, rot_tol, coords, axes):
    """Plain numpy criterion on the parts (coords, axes), exact float64, inclusive."""
    cm, am = masks(coords, axes)
    d = Ta[:3, 3] - Tt[:3, 3]
    cosang = np.clip(np.sum(Ta[:3, :3] * Tt[:3, :3], 0), -1, 1)
    cr = np.linalg.norm(np.cross(Ta[:3, :3].T, Tt[:3, :3].T), axis=-1)
    ang = np.arctan2(cr, cosang)
    if kind == "thesis":
        return bool(np.all(np.abs(d[cm]) <= pos_tol) and np.all(ang[am] <= rot_tol))
    pos = np.linalg.norm(d[cm]) if cm.any() else 0.0
    if am.all():
        Rr = Ta[:3, :3] @ Tt[:3, :3].T
        v = np.array([Rr[2, 1] - Rr[1, 2], Rr[0, 2] - Rr[2, 0], Rr[1, 0] - Rr[0, 1]]) / 2
        r = np.arctan2(np.linalg.norm(v), (np.trace(Rr) - 1) / 2)
    else:
        r = ang[am].max() if am.any() else 0.0
    return bool(pos <= pos_tol and r <= rot_tol)


def axis_rot(angle, axis):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def perturbed(rng, n, pos_scale, ang_deg):
    Tt = np.stack([ref.pose(rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3))
                   for _ in range(n)])
    Ta = Tt.copy()
    Ta[:, :3, 3] += rng.normal(scale=pos_scale, size=(n, 3))
    for i in range(n):
        Ta[i, :3, :3] = axis_rot(np.radians(rng.uniform(0, ang_deg)), rng.normal(size=3)) \
            @ Ta[i, :3, :3]
    return Ta, Tt


# ---------------------------------------------------------------------- declarations
def test_every_key_declares_its_hand_written_constraints():
    assert len(KEYS) > 40
    for k in KEYS:
        m = M.get(k)
        c, a = expected(k)
        assert m.constraints == M.Constraints(c, a), k
        cm, am = (np.asarray(x) for x in M.constraint_mask(m))
        np.testing.assert_array_equal(cm, masks(c, a)[0], err_msg=k)
        np.testing.assert_array_equal(am, masks(c, a)[1], err_msg=k)
        assert m.partial == (c != "xyz" or a != "ijk"), k
        assert not m.constraints.empty, k          # nothing declares nothing


def test_combined_weighted_and_multiframe_declarations():
    C = M.Constraints
    assert M.get("DiCaCo(xy)+AxInPr(k)").constraints == C("xy", "k")
    assert M.get("DiCaCo(x)+DiCaCo(z)").constraints == C("xz", "")
    assert M.get("AxInPr(i)+AxInPr(k)").constraints == C("", "ijk")   # two axes: full
    assert M.get("EuDi+ReRoAn").constraints == M.FULL_POSE and not M.get("EuDi+ReRoAn").partial
    # the metric: full pose (every weight nonzero)
    w = M.pose_metric("DiCaCo", "ReOrVe(IDTY)", W=[1, 1, 1, .1, .1, .1])
    assert w.constraints == M.FULL_POSE
    # zero weights drop coordinate / axis groups, but not a single entry of ReRoMa
    assert M.Weighted(M.get("DiCaCo+AxInPr(ijk)"), [1, 0, 1, 0, 0, 2]).constraints == \
        C("xz", "k")
    assert M.Weighted(M.get("DiCaCo+ReRoMa"), [0, 0, 0] + [0] * 8 + [1]).constraints == \
        C("", "ijk")
    assert M.Weighted(M.get("DiCaCo+ReRoMa"), [1, 1, 1] + [0] * 9).constraints == C("xyz", "")
    # a matrix W: a group is dropped only when all of its columns are zero
    Wm = np.zeros((2, 6))
    Wm[0, 1] = 1.0
    Wm[1, 5] = 3.0
    assert M.Weighted(M.get("DiCaCo+AxInPr(ijk)"), Wm).constraints == C("y", "k")
    # all weights zero: declares nothing, judged on the full pose
    z = M.Weighted(M.get("DiCaCo(xy)"), [0.0, 0.0])
    assert z.constraints.empty
    cm, am = M.constraint_mask(z)
    assert np.asarray(cm).all() and np.asarray(am).all()
    # multi-frame: per frame
    mf = M.MultiFrame((M.get("DiCaCo+AxInPr(ijk)"), M.get("DiCaCo(z)"), M.get("AxInPr(j)")))
    assert mf.constraints == (M.FULL_POSE, C("z", ""), C("", "j"))
    cm, am = M.constraint_mask(mf)
    np.testing.assert_array_equal(np.asarray(cm), [[1, 1, 1], [0, 0, 1], [0, 0, 0]])
    np.testing.assert_array_equal(np.asarray(am), [[1, 1, 1], [0, 0, 0], [0, 1, 0]])
    wmf = M.Weighted(mf, np.r_[np.zeros(6), 1.0, 1.0])
    assert wmf.constraints == (M.NOTHING, C("z", ""), C("", "j"))
    # solver-facing wrapper: same masks; a user metric without a declaration: full pose
    cm, am = constrained_parts("DiCaCo(xy)+AxInPr(k)")
    np.testing.assert_array_equal(np.asarray(cm), [1, 1, 0])
    np.testing.assert_array_equal(np.asarray(am), [0, 0, 1])

    class Custom:
        size = 3

        def __call__(self, a, b):
            return a[..., :3, 3] - b[..., :3, 3]

    cm, am = constrained_parts(Custom())
    assert np.asarray(cm).all() and np.asarray(am).all()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(KEYS), min_size=1, max_size=3),
       st.lists(st.sampled_from([0.0, 0.0, 1.0, 0.3]), min_size=40, max_size=40))
def test_weighted_declarations_hypothesis(keys, wpool):
    m = M.get("+".join(keys))
    w = np.asarray(wpool[:m.size] + [1.0] * max(0, m.size - len(wpool)))
    cm, am = (np.asarray(x) for x in M.constraint_mask(M.Weighted(m, w)))
    c, a = expected_weighted(keys, w)
    np.testing.assert_array_equal(cm, masks(c, a)[0])
    np.testing.assert_array_equal(am, masks(c, a)[1])


# ---------------------------------------------------------------------- the criterion
CASES = [("xyz", "ijk"), ("xy", ""), ("z", "k"), ("", "i"), ("", "ijk"), ("xyz", ""),
         ("x", "ijk")]


@pytest.mark.parametrize("kind", ["thesis", "geodesic"])
def test_criterion_on_declared_parts_against_numpy(kind):
    rng = np.random.default_rng(7)
    Ta, Tt = perturbed(rng, 300, 0.008, 2.0)
    for coords, axes in CASES:
        cm, am = masks(coords, axes)
        got = np.asarray(S.evaluate(kind, Ta, Tt, 0.01, math.radians(1.0),
                                    S.PoseMask(jnp.asarray(cm), jnp.asarray(am))).success)
        want = np.array([np_judge(kind, a, b, 0.01, math.radians(1.0), coords, axes)
                         for a, b in zip(Ta, Tt)])
        np.testing.assert_array_equal(got, want, err_msg=f"{coords}/{axes}")
        assert 0 < want.sum() < len(want) or (coords, axes) == ("", "i")
    # the metric API uses the same: a position-only metric ignores the orientation
    T = Tt[:4].copy()
    U = T.copy()
    U[:, :3, :3] = np.swapaxes(U[:, :3, :3], -1, -2) @ np.diag([1, -1, -1])
    assert not M.thesis_success(U, T).any()
    assert np.asarray(M.thesis_success(U, T, metric="DiCaCo")).all()
    assert np.asarray(M.geodesic_success(U, T, metric="EuDi")).all()
    # the old tuple form of the solver wrapper; (False, False) means the full pose
    assert np.asarray(pose_criterion(kind, U, T, 0.01, 0.01, (True, False))).all()
    assert not np.asarray(pose_criterion(kind, U, T, 0.01, 0.01, (False, False))).any()


def test_multiframe_criterion_checks_each_frame():
    chain = jaxik.load_robot("puma")
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.1, 0.0]
    chain = chain.with_end_effectors([("tip", chain.n_rows - 1, None), ("elbow", 2, tool)])
    mf = M.MultiFrame((M.get("DiCaCo+AxInPr(ijk)"), M.get("DiCaCo(z)")))
    rng = np.random.default_rng(3)
    q = chain.random_q(200, seed=4)
    dq = rng.normal(scale=0.004, size=q.shape)
    Tt = np.asarray(jaxik.ee_poses(chain, q))               # (200, 2, 4, 4)
    Ta = np.asarray(jaxik.ee_poses(chain, q + dq))
    got = np.asarray(M.thesis_success(Ta, Tt, metric=mf))
    want = np.array([np_judge("thesis", a[0], b[0], .01, math.radians(1), "xyz", "ijk")
                     and np_judge("thesis", a[1], b[1], .01, math.radians(1), "z", "")
                     for a, b in zip(Ta, Tt)])
    np.testing.assert_array_equal(got, want)
    assert 0 < want.sum() < len(want)
    ok = S.recheck(chain, q + dq, Tt, "thesis", 0.01, math.radians(1.0), metric=mf,
                   ee=(0, 1))
    np.testing.assert_array_equal(ok, want)
    with pytest.raises(ValueError, match=r"\(\.\.\., 2, 4, 4\)"):
        M.thesis_success(Ta[:, 0], Tt[:, 0], metric=mf)


def test_rotation_angles_are_accurate_near_zero_and_pi():
    for phi in (1e-9, 1e-7, 1e-5, np.pi - 1e-7, np.pi - 1e-4):
        R = axis_rot(phi, [0.3, -0.5, 0.8])
        T = np.eye(4)
        T[:3, :3] = R
        _, ang = S.pose_errors(T, np.eye(4))
        assert abs(float(ang) - phi) <= 1e-15 + 1e-12 * phi, phi
    # axis angles about z: k does not move
    T = np.eye(4)
    T[:3, :3] = axis_rot(1e-8, [0, 0, 1])
    np.testing.assert_allclose(np.asarray(S.axis_angles(T[:3, :3], np.eye(3))),
                               [1e-8, 1e-8, 0.0], rtol=1e-9, atol=1e-20)


# ---------------------------------------------------------------------- pytrees
def test_metrics_are_pytrees_with_static_structure_and_weight_leaves():
    for k in KEYS + ["DiCaCo+AxInPr(ijk)"]:
        m = M.get(k)
        leaves, tdef = jax.tree_util.tree_flatten(m)
        assert leaves == [] and jax.tree_util.tree_unflatten(tdef, leaves) == m
    w1 = M.pose_metric("DiCaCo", "ReOrVe(IDTY)", W=[1, 1, 1, .1, .1, .1])
    w2 = M.Weighted(M.CartesianDifference() + M.RelativeOrientationVector("IDTY"),
                    np.array([5., 4, 3, 2, 1, 0]))
    t1, t2 = jax.tree_util.tree_structure(w1), jax.tree_util.tree_structure(w2)
    assert t1 == t2 and hash(t1) == hash(t2)     # equal structure, built separately
    assert t1 != jax.tree_util.tree_structure(M.pose_metric("DiCaCo", "ReOrVe(CGR)",
                                                            W=np.ones(6)))
    leaves, tdef = jax.tree_util.tree_flatten(w1)
    assert len(leaves) == 1 and leaves[0].shape == (6,)
    back = jax.tree_util.tree_unflatten(tdef, leaves)
    assert back.metric == w1.metric and np.array_equal(np.asarray(back.W), np.asarray(w1.W))
    f32 = jax.tree_util.tree_map(lambda x: x.astype(jnp.float32), w1)
    assert f32.W.dtype == jnp.float32 and f32.key == w1.key
    mf = M.MultiFrame((M.get("DiCaCo"), M.get("AxInPr(k)")))
    assert jax.tree_util.tree_leaves(M.Weighted(mf, np.ones(4)))[0].shape == (4,)
    for obj in (w1, mf, M.get("ReEuAn(ZYX)")):
        assert not any(isinstance(x, str) for x in jax.tree_util.tree_leaves(obj))


def test_new_weights_do_not_retrace_and_mask_follows_traced_weights():
    traces = []

    @jax.jit
    def judge(metric, Ta, Tt):
        traces.append(1)
        cm, am = M.constraint_mask(metric)
        return metric(Ta, Tt), cm, am

    rng = np.random.default_rng(1)
    Ta, Tt = perturbed(rng, 3, 0.1, 10.0)
    base = M.get("DiCaCo+AxInPr(ijk)")
    e1, cm1, am1 = judge(M.Weighted(base, np.ones(6)), Ta, Tt)
    e2, cm2, am2 = judge(M.Weighted(base, np.array([1., 0, 1, 0, 0, 1])), Ta, Tt)
    e3, cm3, am3 = judge(M.Weighted(base, np.zeros(6)), Ta, Tt)
    assert len(traces) == 1
    np.testing.assert_allclose(np.asarray(e2), np.asarray(base(Ta, Tt)) * [1, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(np.asarray(cm2), [1, 0, 1])
    np.testing.assert_array_equal(np.asarray(am2), [0, 0, 1])
    assert np.asarray(cm1).all() and np.asarray(am1).all()
    assert np.asarray(cm3).all() and np.asarray(am3).all()   # nothing declared: full pose


# ---------------------------------------------------------------------- dtype floors
BUNDLED = ["exo", "iiwa14", "pa10", "panda", "pr2_right_arm", "pr2_right_arm_free_base",
           "puma", "ur5", "ur5e"]


def test_float32_error_discrepancy_is_below_the_margin():
    """Re-measures DISCREPANCY: float32 vs float64 pose errors near the target."""
    eps = float(jnp.finfo(jnp.float32).eps)
    worst = [0.0, 0.0]
    for name in BUNDLED:
        ch = jaxik.load_robot(name)
        q = np.asarray(ch.random_q((300,), seed=11), np.float64)
        rng = np.random.default_rng(12)
        qa = q + rng.normal(size=q.shape) * 10 ** rng.uniform(-7, -3, size=(len(q), 1))
        Tt = np.asarray(jaxik.fk(ch, q))
        T64 = jaxik.fk(ch, qa)
        T32 = jaxik.fk(ch, jnp.asarray(qa, jnp.float32))
        Tt32 = jnp.asarray(Tt, jnp.float32)
        p64, r64 = (np.asarray(x) for x in S.pose_errors(T64, Tt))
        p32, r32 = (np.asarray(x, np.float64) for x in S.pose_errors(T32, Tt32))
        scale = np.maximum(1.0, np.linalg.norm(Tt[:, :3, 3], axis=-1))
        worst[0] = max(worst[0], float(np.max(np.abs(p32 - p64) / scale)) / eps)
        worst[1] = max(worst[1], float(np.max(np.abs(r32 - r64))) / eps)
    assert worst[0] <= S.DISCREPANCY[0] and worst[1] <= S.DISCREPANCY[1], worst
    assert worst[0] > S.DISCREPANCY[0] / 8 and worst[1] > S.DISCREPANCY[1] / 8, worst


def test_float32_claims_hold_in_float64():
    """Near the tolerance, every float32 claim of the criterion is true in exact float64."""
    rng = np.random.default_rng(5)
    tol_p, tol_r = S.tolerance_floor(jnp.float32)
    Tt = np.stack([ref.pose(rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3))
                   for _ in range(4000)])
    Ta = Tt.copy()
    u = rng.normal(size=(4000, 3))
    Ta[:, :3, 3] += u / np.linalg.norm(u, axis=1, keepdims=True) * \
        rng.uniform(0.5, 1.5, (4000, 1)) * tol_p
    for i in range(4000):
        Ta[i, :3, :3] = axis_rot(rng.uniform(0.5, 1.5) * tol_r, rng.normal(size=3)) @ Ta[i, :3, :3]
    for kind in ("thesis", "geodesic"):
        c32 = np.asarray(S.evaluate(kind, jnp.asarray(Ta, jnp.float32),
                                    jnp.asarray(Tt, jnp.float32), tol_p, tol_r).success)
        exact = np.array([np_judge(kind, a, b, tol_p, tol_r, "xyz", "ijk")
                          for a, b in zip(Ta, Tt)])
        assert not np.any(c32 & ~exact), kind
        assert c32.sum() > 0.2 * exact.sum(), kind     # the margin does not refuse everything


def test_check_tolerances():
    fp, fr = S.tolerance_floor(jnp.float32)
    assert 1e-6 < fp < 1e-5 and 1e-6 < fr < 1e-5
    S.check_tolerances(jnp.float32, 0.01, math.radians(1.0))
    S.check_tolerances(jnp.float32, fp, fr)
    S.check_tolerances(jnp.float64, 1e-6, 1e-6)
    S.check_tolerances(np.float64, 1e-12, 1e-12)
    S.check_tolerances(jnp.float32, 0.01, math.inf)
    with pytest.raises(ValueError, match=r"pos_tol=1e-06 m is below .*float32.*"
                                         r"jax_enable_x64"):
        S.check_tolerances(jnp.float32, 1e-6, 0.01)
    with pytest.raises(ValueError, match=r"config\.rot_tol=1e-06 rad is below"):
        S.check_tolerances("float32", 0.01, 1e-6, name="config.")
    with pytest.raises(ValueError, match="rot_tol must be non-negative"):
        S.check_tolerances(jnp.float64, 0.01, -1.0)
    with pytest.raises(ValueError, match="pos_tol must be non-negative"):
        S.check_tolerances(jnp.float64, np.nan, 0.01)
    with pytest.raises(ValueError, match="pos_tol=1e-16 m is below"):
        S.check_tolerances(jnp.float64, 1e-16, 0.01)
    with pytest.raises(ValueError, match="below"):   # a 15 m reach needs a larger floor
        S.check_tolerances(jnp.float32, 2 * fp, 0.01, scale=15.0)
    with pytest.raises(ValueError, match="dtype must be a floating dtype"):
        S.check_tolerances(jnp.int32, 0.01, 0.01)
    jax.jit(lambda a, b: S.check_tolerances(jnp.float32, a, b) or a)(1e-9, 1e-9)  # traced


def test_success_module_gathers_the_concern_modules():
    """``jaxik.metrics.success`` is the one namespace of the criterion: each of its names is
    the object defined in the module of its concern, and a metric's frame count is checked
    against the poses' when the mask is built."""
    from jaxik.metrics import criteria, masks, rechecks, tolerances

    homes = {}
    for mod in (masks, criteria, rechecks, tolerances):
        for name in mod.__all__:
            assert name not in homes, (name, mod.__name__)
            homes[name] = mod
    for name in S.__all__:
        obj = getattr(S, name)
        assert obj is getattr(homes[name], name), name
        if callable(obj):                       # defined there, not imported from elsewhere
            assert obj.__module__ == homes[name].__name__, name
    mf = M.MultiFrame((M.get("DiCaCo"), M.get("AxInPr(k)")))
    assert masks.metric_frames(mf) == 2 and masks.metric_frames(None) == 1
    np.testing.assert_array_equal(np.asarray(masks.mask_for(mf, 2).axes),
                                  [[False] * 3, [False, False, True]])
    with pytest.raises(ValueError, match="has 2 frames, the poses have 1"):
        masks.mask_for(mf, 1)


# ---------------------------------------------------------------------- solver claims
PUMA = jaxik.load_robot("puma")
PA10 = jaxik.load_robot("pa10")
FK = {"puma": PUMA, "pa10": PA10}


def np_recheck(robot, q, Tt, kind, pos_tol, rot_tol, coords, axes):
    return np.array([np_judge(kind, ref.dh_fk(robot, qi), T, pos_tol, rot_tol, coords, axes)
                     for qi, T in zip(np.asarray(q, np.float64), Tt)])


def test_weighted_metric_regression():
    """The weighted pose metric of eq. 5.4 used to declare nothing: success=True after 0
    iterations with position errors of 0.27-1.5 m on PA10."""
    T = np.asarray(jaxik.fk(PA10, PA10.random_q((8,), seed=3)))
    m = M.pose_metric("DiCaCo", "ReOrVe(IDTY)", W=[1, 1, 1, .1, .1, .1])
    r = jaxik.solve(PA10, T, config="DLS(ADF)-VJM(TM)-MNI60", metric=m)
    ok = np.asarray(r.success)
    assert np.all(np.asarray(r.iterations)[ok] >= 1)
    re = np_recheck("pa10", r.q, T, "thesis", 0.01, math.radians(1.0), "xyz", "ijk")
    assert not np.any(ok & ~re)
    assert ok.sum() >= 6
    # a start far from every target is never a success
    r0 = jaxik.solve(PA10, T, config="DLS(ADF)-VJM(TM)-MNI60", metric=m, max_iters=0)
    Tq = np.stack([ref.dh_fk("pa10", qi) for qi in np.asarray(r0.q)])
    far = np.abs(Tq[:, :3, 3] - T[:, :3, 3]).max(-1) > 0.01
    assert far.all() and not np.asarray(r0.success).any()


SQUARE_METRICS = ["DiCaCo+AxInPr(ijk)", "DiCaCo+ReOrVe(CGR)", "DiCaCo+DiEuAn(ZYX)",
                  "EuDi+DiCaCo(xy)+AxInPr(ijk)"]
METHODS = ["jt", "jpi", "dls", "sdls", "halley", "newton", "lbfgs", "adam"]


@st.composite
def task(draw):
    method = draw(st.sampled_from(METHODS + ["ji"]))
    if method == "ji":
        key, robot = draw(st.sampled_from(SQUARE_METRICS)), "puma"
    else:
        pos = draw(st.sampled_from([None, "DiCaCo", "DiCaCo(xy)", "DiCaCo(z)", "EuDi(norm)"]))
        ori = draw(st.sampled_from([None] + M.orientation_names()))
        if pos is None and ori is None:
            ori = "AxInPr(ijk)"
        key = "+".join(k for k in (pos, ori) if k)
        robot = draw(st.sampled_from(["puma", "pa10"]))
    m = M.get(key)
    keys = key.split("+")
    weights = None
    if method != "ji" and draw(st.booleans()):
        weights = np.asarray(draw(st.lists(st.sampled_from([0.0, 1.0, 0.5]), min_size=m.size,
                                           max_size=m.size)))
    kind = draw(st.sampled_from(["thesis", "geodesic"]))
    return method, robot, keys, weights, kind


@settings(max_examples=2, deadline=None, suppress_health_check=list(HealthCheck))
@given(task(), st.integers(0, 2 ** 16))
def test_claimed_success_passes_numpy_recheck(t, seed):
    method, robot, keys, weights, kind = t
    chain = FK[robot]
    metric = M.get("+".join(keys))
    if weights is not None:
        metric = M.Weighted(metric, weights)
        coords, axes = expected_weighted(keys, weights)
    else:
        coords, axes = expected_weighted(keys, np.ones(metric.size))
    q = np.asarray(chain.random_q((4,), seed=seed))
    T = np.asarray(jaxik.fk(chain, q))
    q0 = q + np.random.default_rng(seed).normal(scale=0.15, size=q.shape)
    cfg = SolverConfig(method=method, max_iters=25, criterion=kind, pos_tol=0.01,
                       rot_tol=math.radians(1.0), joint_limits="none", metric=metric)
    r = jaxik.solve(chain, T, q0, config=cfg)
    ok = np.asarray(r.success)
    re = np_recheck(robot, r.q, T, kind, 0.01, math.radians(1.0), coords, axes)
    assert not np.any(ok & ~re), (method, robot, keys, weights, kind, ok, re)
    if (coords, axes) == ("xyz", "ijk"):  # full-pose task: the true pose error is in tolerance
        Tq = np.stack([ref.dh_fk(robot, qi) for qi in np.asarray(r.q)])
        dp = np.linalg.norm(Tq[:, :3, 3] - T[:, :3, 3], axis=-1)
        Rr = np.einsum("nij,nkj->nik", Tq[:, :3, :3], T[:, :3, :3])
        ang = np.arccos(np.clip((np.trace(Rr, axis1=1, axis2=2) - 1) / 2, -1, 1))
        # thesis: 10 mm per coordinate and 1 degree per axis bound the distance by sqrt(3) cm
        # and the rotation angle by 1.23 degrees (the worst axis is at 1/sqrt(3) of the
        # rotation axis: cos a = (2 cos phi + 1) / 3)
        f_p, f_r = (math.sqrt(3), 1.23) if kind == "thesis" else (1.0, 1.0)
        assert np.all(dp[ok] <= 0.01 * f_p) and np.all(ang[ok] <= math.radians(1.0) * f_r)
