"""Tests for jaxik.metrics against independent numpy / scipy re-derivations.

To keep compile time low every metric is evaluated through one ``Combined`` metric of all
base keys (one jitted graph per input shape and dtype); results are split by the parts' sizes.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation as SciRot

import jaxik
import jaxik.metrics as M
from jaxik import rotations as rot

KEYS = M.names()
ALL = M.Combined(tuple(M.get(k) for k in KEYS))
PARAMS = rot.PARAMETRIZATIONS

# keys whose zero set is larger than "equal" by design (partial tasks)
PARTIAL = {k for k in KEYS if M.get(k).partial and not isinstance(M.get(k),
                                                                   M.PositionMetric)}
POSITION = set(M.position_names())
ORIENTATION = set(M.orientation_names())


# a representative pose metric (one of each family) for the tests that run FK Jacobians;
# every metric's Jacobian is checked through ALL in the pose-level tests
REP = M.get("DiCaCo+AxInPr(ij)+ReRoAn+DiNoQu+ReUnQu+DiOrVe(BaTr)+ReOrVe(CGR)+ReOrVe(EXP)"
            "+DiEuAn(ZYX)+ReEuAn(ZXZ)+InPrUnQu+DiRoMa(norm)")
_rep_jit = jax.jit(lambda a, b: REP(a, b))
CHAIN_M = M.get("DiCaCo+AxInPr(ij)+ReOrVe(CGR)+DiNoQu")
# float32 gradient checks: every key except that the 12 Euler sequences (identical code up to
# the axis indices) are represented by both Tait-Bryan parities and both proper ones
KEYS32 = [k for k in KEYS if not k.startswith(("DiEuAn", "ReEuAn"))
          or k[7:10] in ("ZYX", "XYZ", "ZYZ", "ZXZ")]
ALL32 = M.Combined(tuple(M.get(k) for k in KEYS32))


def split(e, keys=None):
    """(..., ALL.size) -> {key: (..., m)}."""
    keys = KEYS if keys is None else keys
    offs = np.concatenate([[0], np.cumsum([M.get(k).size for k in keys])])
    e = np.asarray(e)
    assert e.shape[-1] == offs[-1]
    return {k: e[..., offs[i]:offs[i + 1]] for i, k in enumerate(keys)}


_all_jit_core = jax.jit(lambda a, b: ALL(a, b))
_CHUNK = 16


def _all_jit(Ta, Tt):
    """ALL on (..., 4, 4) pairs, evaluated in padded chunks of 16 so that a single compiled
    graph per dtype serves every test."""
    Ta, Tt = np.broadcast_arrays(np.asarray(Ta), np.asarray(Tt))
    lead = Ta.shape[:-2]
    a, b = Ta.reshape(-1, 4, 4), Tt.reshape(-1, 4, 4)
    n = a.shape[0]
    pad = (-n) % _CHUNK
    if pad:
        a = np.concatenate([a, np.tile(np.eye(4, dtype=a.dtype), (pad, 1, 1))])
        b = np.concatenate([b, np.tile(np.eye(4, dtype=b.dtype), (pad, 1, 1))])
    out = [np.asarray(_all_jit_core(jnp.asarray(a[i:i + _CHUNK]), jnp.asarray(b[i:i + _CHUNK])))
           for i in range(0, a.shape[0], _CHUNK)]
    return np.concatenate(out)[:n].reshape(lead + (ALL.size,))


def evaluate(Ta, Tt):
    return split(_all_jit(Ta, Tt))


# ---------------------------------------------------------------------- numpy references
def np_quat(R):
    q = SciRot.from_matrix(R).as_quat()[[3, 0, 1, 2]]
    return q if q[0] >= 0 else -q


def np_gen(param, phi):
    return {"IDTY": phi, "LIN": np.sin(phi), "RER": 2 * np.sin(phi / 2),
            "CGR": 2 * np.tan(phi / 2), "WM": 4 * np.tan(phi / 4),
            "BaTr": np.cbrt(6 * (phi - np.sin(phi))), "EXP": np.expm1(phi)}[param]


def np_vec(R, param):
    w = SciRot.from_matrix(R).as_rotvec()
    phi = np.linalg.norm(w)
    return np.zeros(3) if phi == 0 else np_gen(param, phi) * w / phi


def np_wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def reference(key, Ta, Tt):
    """Independent re-derivation of every base metric for one pose pair."""
    Ra, Rt, pa, pt = Ta[:3, :3], Tt[:3, :3], Ta[:3, 3], Tt[:3, 3]
    Re = Ra @ Rt.T
    name, _, arg = key.partition("(")
    arg = arg.rstrip(")")
    if name == "DiCaCo":
        idx = ["xyz".index(c) for c in (arg or "xyz")]
        return (pa - pt)[idx]
    if name == "EuDi":
        d = np.linalg.norm(pa - pt)
        return np.array([d if arg == "norm" else d * d])
    if name == "AxInPr":
        return np.array([Ra[:, "ijk".index(c)] @ Rt[:, "ijk".index(c)] - 1 for c in arg])
    if name == "ReRoMa":
        E = Re - np.eye(3)
        return np.array([np.linalg.norm(E)]) if arg == "norm" else E.ravel()
    if name == "ReRoMaTr":
        return np.array([np.trace(Re) - 3])
    if name == "ReRoAn":
        return np.array([SciRot.from_matrix(Re).magnitude()])
    if name == "DiRoMa":
        D = Ra - Rt
        return np.array([np.linalg.norm(D)]) if arg == "norm" else D.ravel()
    qa, qd = np_quat(Ra), np_quat(Rt)
    if name == "DiNoQu":
        return qd[0] * qa[1:] - qa[0] * qd[1:]
    if name == "ReUnQu":
        return np_quat(Re) - np.array([1.0, 0, 0, 0])
    if name == "DiUnQu":
        if arg == "norm":
            return np.array([min(np.linalg.norm(qa - qd), np.linalg.norm(qa + qd))])
        return qa - np.sign(qa @ qd) * qd
    if name == "InPrUnQu":
        return np.array([1 - abs(qa @ qd)])
    if name == "AnUnQu":
        return np.array([np.arccos(min(1.0, abs(qa @ qd)))])
    if name == "DiOrVe":
        return np_vec(Ra, arg) - np_vec(Rt, arg)
    if name == "ReOrVe":
        return np_vec(Re, arg)
    if name == "DiEuAn":
        return np_wrap(SciRot.from_matrix(Ra).as_euler(arg) - SciRot.from_matrix(Rt).as_euler(arg))
    if name == "ReEuAn":
        return SciRot.from_matrix(Re).as_euler(arg)
    raise AssertionError(key)


def random_poses(n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = SciRot.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = scale * rng.normal(size=(n, 3))
    return T


def rot4(R):
    T = np.eye(4)
    T[:3, :3] = R
    return T


def axis_rot(phi, u):
    return SciRot.from_rotvec(phi * np.asarray(u, float) / np.linalg.norm(u)).as_matrix()


def random_chain(dof, seed):
    rng = np.random.default_rng(seed)
    rows = [dict(theta=float(rng.uniform(-90, 90)), alpha=float(rng.choice([-90, 0, 90, 30])),
                 a=float(rng.uniform(0, 0.4)), d=float(rng.uniform(0, 0.3)),
                 lower=-170.0, upper=170.0) for _ in range(dof)]
    tool = np.eye(4)
    tool[:3, 3] = [0.05, 0.0, 0.1]
    return jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg",
                               length_unit="m", tool=tool)


# ---------------------------------------------------------------------- registry
def test_names_cover_the_thesis_keys_and_get_round_trips():
    required = ["DiCaCo", "DiCaCo(xyz)", "EuDi", "AxInPr(ijk)", "AxInPr(ij)", "AxInPr(jk)",
                "AxInPr(ik)", "ReRoMa", "ReRoMa(norm)", "ReRoMaTr", "ReRoAn", "DiRoMa",
                "DiRoMa(norm)", "DiNoQu", "ReUnQu", "DiUnQu", "DiUnQu(norm)", "InPrUnQu",
                "AnUnQu", "DiEuAn(ZYX)", "ReEuAn(XYZ)"]
    required += [f"{f}({p})" for f in ("DiOrVe", "ReOrVe") for p in PARAMS]
    assert set(required) <= set(KEYS)
    assert len(KEYS) == len(set(KEYS))
    for k in KEYS:
        m = M.get(k)
        assert isinstance(m, M.Metric) and m.size >= 1
        assert M.get(m.key) == m and hash(M.get(m.key)) == hash(m)
        assert M.get(m) is m
    assert M.get("ReOrVe(CGR)") == M.RelativeOrientationVector("cayley-gibbs-rodrigues")
    assert M.get(" dicaco + axinpr(IJK) ") == M.get("DiCaCo+AxInPr(ijk)")
    c = M.get("DiCaCo+AxInPr(ijk)")
    assert isinstance(c, M.Combined) and c.size == 6 and c.key == "DiCaCo+AxInPr(ijk)"
    assert c == M.CartesianDifference() + M.AxisInnerProduct("ijk")
    assert not c.partial and M.get("DiCaCo").partial and M.get("AxInPr(ij)").partial
    combos = M.names(include_combined=True)
    assert "DiCaCo+ReOrVe(BaTr)" in combos and len(combos) > len(KEYS)


def test_unknown_keys_and_bad_construction_raise_value_error():
    with pytest.raises(ValueError, match="unknown metric key 'ReOrVe\\(CGX\\)'.*ReOrVe\\(CGR\\)"):
        M.get("ReOrVe(CGX)")
    with pytest.raises(ValueError, match="Known keys"):
        M.get("Nope")
    with pytest.raises(ValueError, match="intrinsic and upper case"):
        M.get("DiEuAn(zyx)")
    with pytest.raises(ValueError, match="empty part"):
        M.get("DiCaCo++ReRoAn")
    with pytest.raises(ValueError, match="key must be"):
        M.get(3)
    with pytest.raises(ValueError, match="coords must be one of"):
        M.CartesianDifference("xx")
    with pytest.raises(ValueError, match="power must be 3 positive integers"):
        M.CartesianDifference("xyz", (1, 0, 1))
    with pytest.raises(ValueError, match="axes must be one of"):
        M.AxisInnerProduct("ji")
    with pytest.raises(ValueError, match="unknown vectorial parametrization"):
        M.OrientationVectorDifference("FOO")
    with pytest.raises(ValueError, match="seq must be an intrinsic"):
        M.EulerAngleDifference("zyx")


def test_bad_pose_shapes_raise_value_error_naming_the_argument():
    m = M.get("DiCaCo+AxInPr(ijk)")
    with pytest.raises(ValueError, match=r"T_actual must have shape \(\.\.\., 4, 4\)"):
        m(np.eye(3), np.eye(4))
    with pytest.raises(ValueError, match="T_target must have shape"):
        m(np.eye(4), np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match="do not broadcast"):
        m(np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(ValueError, match="R_target must have shape"):
        M.get("ReRoAn").on_rotations(np.eye(3), np.eye(4))
    with pytest.raises(ValueError, match="p_actual must have shape"):
        M.get("DiCaCo").on_points(np.zeros(2), np.zeros(3))


# ---------------------------------------------------------------------- values vs references
def test_every_metric_matches_its_numpy_reference():
    Ta, Tt = random_poses(12, 1), random_poses(12, 2)
    Tt[:4] = Ta[:4] @ rot4(axis_rot(0.3, [1, 2, 3]))  # some near pairs
    got = evaluate(Ta, Tt)
    for k in KEYS:
        ref = np.stack([reference(k, a, b) for a, b in zip(Ta, Tt)])
        np.testing.assert_allclose(got[k], ref, atol=1e-12, rtol=1e-10, err_msg=k)
    # the typed entry points agree with the pose form
    m = M.get("ReOrVe(BaTr)")
    np.testing.assert_allclose(np.asarray(m.on_rotations(Ta[:, :3, :3], Tt[:, :3, :3])),
                               got["ReOrVe(BaTr)"], atol=1e-15)
    np.testing.assert_allclose(np.asarray(M.get("DiCaCo").on_points(Ta[:, :3, 3], Tt[:, :3, 3])),
                               got["DiCaCo"], atol=1e-15)


def test_position_power_and_euclidean_forms():
    Ta, Tt = random_poses(5, 3), random_poses(5, 4)
    d = Ta[:, :3, 3] - Tt[:, :3, 3]
    m = M.CartesianDifference("xz", (3, 2))
    np.testing.assert_allclose(np.asarray(m(Ta, Tt)), np.stack([d[:, 0] ** 3, d[:, 2] ** 2], -1),
                               rtol=1e-13)
    assert m.key == "DiCaCo(xz)^(3,2)" and m.size == 2
    got = evaluate(Ta, Tt)
    np.testing.assert_allclose(got["EuDi"][:, 0], np.sum(d * d, -1), rtol=1e-13)  # eq. 5.5
    np.testing.assert_allclose(got["EuDi(norm)"][:, 0], np.linalg.norm(d, axis=-1), rtol=1e-13)


# ---------------------------------------------------------------------- zero iff equal
def _zero_iff_check(T, T_rot, T_pos):
    """T vs itself: every metric ~0; T vs an orientation change: every full orientation
    metric non-zero, position ones zero; T vs a position change: the converse."""
    same = evaluate(T, T)
    scale = evaluate(T, np.eye(4))  # |p(R)| sets the rounding scale of DiOrVe near pi
    for k in KEYS:
        tol = 1e-12 * (1 + np.max(np.abs(scale[k])))
        assert np.max(np.abs(same[k])) < tol, (k, same[k])
    ro = evaluate(T, T_rot)
    po = evaluate(T, T_pos)
    for k in KEYS:
        if k in POSITION:
            assert np.all(np.abs(ro[k]) < 1e-12), k
            if M.get(k).partial is False or k in ("EuDi", "EuDi(norm)"):
                assert np.all(np.linalg.norm(po[k], axis=-1) > 1e-13), k
        else:
            assert np.all(np.abs(po[k]) < 1e-12 * (1 + np.max(np.abs(scale[k])))), k
            if k not in PARTIAL:
                assert np.all(np.linalg.norm(ro[k], axis=-1) > 1e-13), (k, ro[k])


unit = st.floats(-1.0, 1.0, allow_nan=False, width=64)


@settings(max_examples=20, deadline=None)
@given(q=st.tuples(unit, unit, unit, unit).filter(lambda t: sum(x * x for x in t) > 1e-2),
       axis=st.tuples(unit, unit, unit).filter(lambda t: sum(x * x for x in t) > 1e-2),
       angle=st.floats(1e-3, math.pi - 1e-3), shift=st.floats(1e-4, 1.0),
       p=st.tuples(unit, unit, unit))
def test_zero_iff_poses_equal_hypothesis(q, axis, angle, shift, p):
    T = np.eye(4)
    T[:3, :3] = SciRot.from_quat(np.array(q)[[1, 2, 3, 0]]).as_matrix()
    T[:3, 3] = p
    T_rot = T @ rot4(axis_rot(angle, axis))
    T_pos = T.copy()
    # every coordinate moves (by at least 0.3 shift)
    T_pos[:3, 3] += shift * (np.array(axis) / np.linalg.norm(axis) + [1.5, 1.4, 1.3])
    _zero_iff_check(T, T_rot, T_pos)


def test_zero_iff_equal_batch_including_near_half_turns():
    T = random_poses(16, 5)
    # orientations near a half turn from the world frame
    T[:4, :3, :3] = SciRot.from_rotvec((np.pi - 1e-6) * np.eye(4, 3)[[0, 1, 2, 0]]).as_matrix()
    T_rot = T @ rot4(axis_rot(0.01, [0.3, -1, 0.2]))
    T_pos = T.copy()
    T_pos[:, :3, 3] += [1e-3, 2e-3, -1e-3]
    _zero_iff_check(T, T_rot, T_pos)


def test_partial_metrics_zero_sets():
    T = random_poses(1, 6)[0]
    turn_i = T @ rot4(axis_rot(0.7, [1, 0, 0]))  # rotation about the frame's own i axis
    got = evaluate(T, turn_i)
    assert np.abs(got["AxInPr(i)"]).max() < 1e-14
    assert np.abs(got["AxInPr(j)"]).max() > 1e-3 and np.abs(got["AxInPr(ij)"]).max() > 1e-3
    z_only = T.copy()
    z_only[2, 3] += 0.5
    got = evaluate(T, z_only)
    assert np.abs(got["DiCaCo(xy)"]).max() == 0 and np.abs(got["DiCaCo(z)"]).max() > 0.4


# ---------------------------------------------------------------------- invariances
RIGHT_INV = [k for k in KEYS if k.startswith(("Re", "InPrUnQu", "AnUnQu", "DiUnQu(norm)",
                                              "DiRoMa(norm)"))]
BI_INV_SCALARS = ["ReRoMa(norm)", "ReRoMaTr", "ReRoAn", "DiRoMa(norm)", "DiUnQu(norm)",
                  "InPrUnQu", "AnUnQu"]
SYMMETRIC = BI_INV_SCALARS + ["EuDi", "EuDi(norm)"]
ANTISYMMETRIC = ([k for k in KEYS if k.startswith(("DiCaCo", "DiRoMa(", "DiOrVe", "DiNoQu"))
                  and k != "DiRoMa(norm)"] + ["DiRoMa"]
                 + [f"ReOrVe({p})" for p in PARAMS])


def test_invariances_and_symmetries():
    Ta, Tt = random_poses(10, 7), random_poses(10, 8)
    Tt[:5] = Ta[:5] @ rot4(axis_rot(0.5, [1, -1, 2]))
    G = random_poses(10, 9)
    base = evaluate(Ta, Tt)
    right = evaluate(Ta @ rot4(G[0, :3, :3]), Tt @ rot4(G[0, :3, :3]))
    left = evaluate(np.einsum("nij,njk->nik", G, Ta), np.einsum("nij,njk->nik", G, Tt))
    swap = evaluate(Tt, Ta)
    for k in RIGHT_INV:  # functions of R_a R_d^T only
        np.testing.assert_allclose(right[k], base[k], atol=1e-11, err_msg=k)
    for k in BI_INV_SCALARS + ["EuDi", "EuDi(norm)"] + [f"AxInPr({a})" for a in
                                                       ("ijk", "ij", "k")]:
        np.testing.assert_allclose(left[k], base[k], atol=1e-11, err_msg=k)
    Rg = G[:, :3, :3]
    for p in PARAMS:  # relative vectors rotate with a common left rotation: p -> G p
        np.testing.assert_allclose(left[f"ReOrVe({p})"],
                                   np.einsum("nij,nj->ni", Rg, base[f"ReOrVe({p})"]),
                                   atol=1e-10, err_msg=p)
    np.testing.assert_allclose(left["DiCaCo"], np.einsum("nij,nj->ni", Rg, base["DiCaCo"]),
                               atol=1e-12)
    for k in SYMMETRIC:
        np.testing.assert_allclose(swap[k], base[k], atol=1e-11, err_msg=k)
    for k in ANTISYMMETRIC:
        np.testing.assert_allclose(swap[k], -base[k], atol=1e-11, err_msg=k)
    # a common translation leaves every metric unchanged
    shift = np.eye(4)
    shift[:3, 3] = [0.3, -2.0, 1.0]
    moved = evaluate(shift @ Ta, shift @ Tt)
    for k in KEYS:
        np.testing.assert_allclose(moved[k], base[k], atol=1e-11, err_msg=k)


# ---------------------------------------------------------------------- singular points
def test_spurious_zeros_and_singularities_are_flagged_not_nan():
    T = random_poses(1, 10)[0]
    half = T @ rot4(axis_rot(np.pi, [0.2, 0.5, -1.0]))  # relative half turn
    lin = M.get("ReOrVe(LIN)")
    assert float(np.abs(lin(half, T)).max()) < 1e-12  # the sin-vector vanishes ...
    assert bool(lin.singular(half, T))                # ... and says so
    assert not bool(M.thesis_success(half, T))         # success uses the true error
    assert not bool(lin.singular(T @ rot4(axis_rot(2.0, [1, 0, 0])), T))
    # DiNoQu: any two half turns from the world frame give e = 0
    A, B = rot4(axis_rot(np.pi, [1, 0, 0])), rot4(axis_rot(np.pi, [0, 1, 0]))
    dnq = M.get("DiNoQu")
    assert float(np.abs(dnq(A, B)).max()) < 1e-15 and bool(dnq.singular(A, B))
    assert not bool(dnq.singular(A, rot4(axis_rot(1.0, [0, 1, 0]))))
    # CGR near a half turn: large, finite, flagged; Euler gimbal lock: finite, flagged
    for dtype in (np.float32, np.float64):
        tol = np.sqrt(np.finfo(dtype).eps)
        for d in (0.0, 0.5 * tol):
            Tn = (T @ rot4(axis_rot(np.pi - d, [1, 1, 0]))).astype(dtype)
            Td = T.astype(dtype)
            for k in ("ReOrVe(CGR)", "DiOrVe(CGR)"):
                m = M.get(k)
                Tx = Tn if k.startswith("Re") else rot4(axis_rot(np.pi - d, [1, 1, 0]))
                Tx = Tx.astype(dtype)
                v = np.asarray(m(Tx, Td))
                assert np.all(np.isfinite(v)) and np.linalg.norm(v) > 0.1 / tol, (k, dtype)
                assert bool(m.singular(Tx, Td)), (k, dtype, d)
        far = (T @ rot4(axis_rot(np.pi - 1e3 * tol, [1, 1, 0]))).astype(dtype)
        assert not bool(M.get("ReOrVe(CGR)").singular(far, T.astype(dtype)))
        lock = rot4(SciRot.from_euler("ZYX", [0.3, np.pi / 2, 0.2]).as_matrix()).astype(dtype)
        for k in ("DiEuAn(ZYX)", "ReEuAn(ZYX)"):
            m = M.get(k)
            v = np.asarray(m(lock, np.eye(4, dtype=dtype)))
            assert np.all(np.isfinite(v)) and bool(m.singular(lock, np.eye(4, dtype=dtype)))
        assert not bool(M.get("DiEuAn(ZYX)").singular(T.astype(dtype), T.astype(dtype) * 1))
    # proper Euler relative angles are singular at their own target (identity is a lock)
    assert bool(M.get("ReEuAn(ZYZ)").singular(T, T))
    # metrics without singular points never flag
    Ta, Tt = random_poses(6, 11), random_poses(6, 12)
    for k in ("AxInPr(ijk)", "ReRoAn", "ReOrVe(IDTY)", "DiCaCo", "DiUnQu"):
        assert not np.any(np.asarray(M.get(k).singular(Ta, Tt))), k


# ---------------------------------------------------------------------- gradients
_pose_jac_actual = lambda a, b: M.pose_jacobian(ALL, a, b, of="actual")  # noqa: E731


def _critical_pairs(dtype):
    eps = np.finfo(dtype).eps
    T = random_poses(1, 13)[0]
    Tt = np.stack([T, T,
                   T @ rot4(axis_rot(np.pi, [0.3, 1, -0.5])),
                   T @ rot4(axis_rot(np.pi - 10 * np.sqrt(eps), [1, 0, 0])),
                   T @ rot4(axis_rot(np.pi - 1e-3, [0, 0, 1])),
                   rot4(axis_rot(np.pi, [0, 1, 0])),
                   rot4(SciRot.from_euler("ZYX", [0.3, np.pi / 2, 0.2]).as_matrix()),
                   T @ rot4(axis_rot(10 * eps, [1, 2, 3]))])
    Ta = np.stack([T, rot4(np.eye(3)), T, T, T, rot4(axis_rot(np.pi, [1, 0, 0])),
                   rot4(SciRot.from_euler("ZYX", [0.3, np.pi / 2, 0.2]).as_matrix()), T])
    return Ta.astype(dtype), Tt.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_finite_values_and_gradients_at_zero_and_near_pi(dtype):
    """Pairs at zero error, half turns (relative and from the world frame), just short of
    a half turn, gimbal lock and a tiny error: every metric's value and Jacobian (w.r.t. the
    actual pose, a twist) is finite, in the caller's dtype."""
    Ta, Tt = _critical_pairs(dtype)
    metric, keys = (ALL, KEYS) if dtype == np.float64 else (ALL32, KEYS32)
    e = metric(Ta, Tt)
    J = M.pose_jacobian(metric, jnp.asarray(Ta), jnp.asarray(Tt), of="actual")
    assert e.dtype == dtype and J.dtype == dtype
    for k, v in split(e, keys).items():
        assert np.all(np.isfinite(v)), k
    for k, v in split(np.swapaxes(np.asarray(J), -1, -2), keys).items():
        assert np.all(np.isfinite(v)), k


def test_pose_jacobians_against_finite_differences_and_analytic_values():
    Ta, Tt = random_poses(8, 14), random_poses(8, 15)
    h = 1e-6
    Ja = np.asarray(_pose_jac_actual(jnp.asarray(Ta), jnp.asarray(Tt)))
    Jt = np.asarray(M.task_jacobian(REP, Ta, Tt))
    assert Ja.shape == (8, ALL.size, 6) and Jt.shape == (8, REP.size, 6)

    def moved(T, k, s):
        d = np.zeros(6)
        d[k] = s * h
        out = T.copy()
        out[..., :3, :3] = SciRot.from_rotvec(d[3:]).as_matrix() @ T[..., :3, :3]
        out[..., :3, 3] += d[:3]
        return out

    Ap = np.concatenate([moved(Ta, k, s) for s in (1, -1) for k in range(6)])
    Tp = np.concatenate([moved(Tt, k, s) for s in (1, -1) for k in range(6)])
    Ta12, Tt12 = np.tile(Ta, (12, 1, 1)), np.tile(Tt, (12, 1, 1))
    ea = _all_jit(Ap, Tt12).reshape(2, 6, 8, -1)
    et = np.asarray(_rep_jit(jnp.asarray(Ta12), jnp.asarray(Tp))).reshape(2, 6, 8, -1)
    fd_a = np.moveaxis((ea[0] - ea[1]) / (2 * h), 0, -1)
    fd_t = np.moveaxis((et[0] - et[1]) / (2 * h), 0, -1)
    for k, a in split(np.swapaxes(Ja, -1, -2)).items():
        np.testing.assert_allclose(a, split(np.swapaxes(fd_a, -1, -2))[k], atol=2e-6,
                                   rtol=1e-5, err_msg=k)
    np.testing.assert_allclose(Jt, fd_t, atol=2e-6, rtol=1e-5)
    # analytic: DiCaCo is [I 0] w.r.t. the actual and [-I 0] w.r.t. the target pose; the
    # relative rotation vector has d/d(w_actual) = I at the target
    I3 = np.eye(3)
    np.testing.assert_allclose(Ja[:, :3, :], np.tile(np.c_[I3, 0 * I3], (8, 1, 1)), atol=1e-15)
    np.testing.assert_allclose(Jt[:, :3, :], np.tile(np.c_[-I3, 0 * I3], (8, 1, 1)), atol=1e-15)
    J0 = np.asarray(M.pose_jacobian("ReOrVe(IDTY)", Ta, Ta, of="actual"))
    np.testing.assert_allclose(J0, np.tile(np.c_[0 * I3, I3], (8, 1, 1)), atol=1e-12)
    Jm = np.asarray(M.task_jacobian("DiRoMa", Ta[0], Tt[0], wrt="matrix"))
    expect = -np.eye(12)[[0, 1, 2, 4, 5, 6, 8, 9, 10]]  # 3x4 block row-major, R entries
    np.testing.assert_allclose(Jm, expect, atol=1e-15)
    with pytest.raises(ValueError, match="of must be"):
        M.pose_jacobian("DiCaCo", Ta, Tt, of="both")
    with pytest.raises(ValueError, match="wrt must be"):
        M.task_jacobian("DiCaCo", Ta, Tt, wrt="euler")


def test_error_jacobian_on_a_random_chain_vs_finite_differences_and_chain_rule():
    # the FK plumbing is metric independent; every metric's own Jacobian is checked against
    # finite differences at pose level through ALL (test_pose_jacobians_...)
    chain = random_chain(3, 16)
    q = chain.random_q(8, seed=17)
    Tt = np.asarray(jaxik.fk(chain, chain.random_q(8, seed=18)))
    e, J = M.error_and_jacobian(CHAIN_M, chain, q, Tt)
    assert J.shape == (8, CHAIN_M.size, 3) and e.shape == (8, CHAIN_M.size)
    np.testing.assert_allclose(np.asarray(e), np.asarray(CHAIN_M(jaxik.fk(chain, q), Tt)),
                               atol=1e-13)
    h = 1e-6
    qp = np.concatenate([q + s * h * np.eye(3)[j] for s in (1, -1) for j in range(3)])
    ep = np.asarray(M.residual(CHAIN_M, chain, qp, np.tile(Tt, (6, 1, 1)))).reshape(2, 3, 8, -1)
    fd = np.moveaxis((ep[0] - ep[1]) / (2 * h), 0, -1)  # (8, m, dof)
    np.testing.assert_allclose(np.asarray(J), fd, atol=2e-6, rtol=1e-5)
    # chain rule (eq. 3.61): J_e = (de / d twist_actual) @ geometric Jacobian
    Jx = np.asarray(M.pose_jacobian(CHAIN_M, jaxik.fk(chain, q), Tt, of="actual"))
    G = np.asarray(jaxik.jacobian(chain, q))
    np.testing.assert_allclose(Jx @ G, np.asarray(J), atol=1e-9, rtol=1e-9)


def test_error_jacobian_batch_shapes_broadcasting_no_recompile_and_float32():
    chain = random_chain(2, 19)
    m = M.get("DiCaCo+ReOrVe(IDTY)")
    q = chain.random_q((3, 2), seed=20)
    Tt = np.asarray(jaxik.fk(chain, chain.random_q((3, 2), seed=21)))
    e, J = M.error_and_jacobian(m, chain, q, Tt)
    assert e.shape == (3, 2, 6) and J.shape == (3, 2, 6, 2)
    e1, J1 = M.error_and_jacobian(m, chain, q[1, 0], Tt[1, 0])
    assert e1.shape == (6,) and J1.shape == (6, 2)
    np.testing.assert_allclose(np.asarray(J1), np.asarray(J)[1, 0], atol=1e-14)
    # one target broadcast against many configurations
    Jb = M.error_jacobian(m, chain, q, Tt[0, 0])
    assert Jb.shape == (3, 2, 6, 2)
    np.testing.assert_allclose(np.asarray(Jb)[0, 0], np.asarray(J)[0, 0], atol=1e-14)
    # no recompile for new values of the same shapes
    core = M.jacobians._core
    before = core._cache_size()
    M.error_and_jacobian(m, chain, q + 0.1, Tt)
    assert core._cache_size() == before
    # float32 in, float32 out, finite
    e32, J32 = M.error_and_jacobian(m, chain, q.astype(np.float32), Tt.astype(np.float32))
    assert J32.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(J32)))
    np.testing.assert_allclose(np.asarray(J32), np.asarray(J), atol=1e-4)
    with pytest.raises(ValueError, match=r"T_target must have shape \(\.\.\., 4, 4\)"):
        M.error_jacobian(m, chain, q, np.eye(3))
    with pytest.raises(ValueError, match="do not broadcast"):
        M.error_jacobian(m, chain, q, np.tile(np.eye(4), (4, 4, 1, 1)))
    with pytest.raises(ValueError, match="q must have shape"):
        M.error_jacobian(m, chain, np.zeros(3), Tt[0, 0])


# ---------------------------------------------------------------------- composition
def test_weighted_metric_eq_5_4_traced_weights_no_recompile():
    Ta, Tt = random_poses(4, 22), random_poses(4, 23)
    base = M.get("DiCaCo+ReOrVe(CGR)")
    f = np.asarray(base(Ta, Tt))
    W = np.random.default_rng(0).normal(size=(4, 6))
    w = M.Weighted(base, W)
    assert w.size == 4 and w.partial  # rank 4 < 6: not an error vector
    np.testing.assert_allclose(np.asarray(w(Ta, Tt)), f @ W.T, rtol=1e-12)
    d = M.pose_metric("DiCaCo", "ReOrVe(CGR)", W=[1, 1, 1, 0.1, 0.1, 0.1])
    assert isinstance(d, M.Weighted) and d.size == 6 and not d.partial
    assert d.constraints == M.FULL_POSE and w.constraints == M.FULL_POSE
    # zero weights drop what they silence (judged on the rest; all zero: the full pose)
    assert M.pose_metric("DiCaCo", "ReOrVe(CGR)", W=[1, 1, 1, 0, 0, 0]).constraints == \
        M.POSITION
    np.testing.assert_allclose(np.asarray(d(Ta, Tt)), f * [1, 1, 1, .1, .1, .1], rtol=1e-13)
    run = jax.jit(lambda m, a, b: m(a, b))
    run(d, Ta, Tt)
    n = run._cache_size()
    out = run(M.pose_metric("DiCaCo", "ReOrVe(CGR)", W=[2, 2, 2, 1, 1, 1]), Ta, Tt)
    assert run._cache_size() == n  # W is a traced leaf
    np.testing.assert_allclose(np.asarray(out), f * [2, 2, 2, 1, 1, 1], rtol=1e-13)
    with pytest.raises(ValueError, match=r"W must have shape \(m, 6\)"):
        M.Weighted(base, np.eye(5))
    with pytest.raises(ValueError, match="W \\(diagonal\\) must have length 6"):
        M.Weighted(base, np.ones(5))
    with pytest.raises(ValueError, match="orientation must be a orientation metric"):
        M.pose_metric("DiCaCo", "DiCaCo")


def test_metric_as_static_jit_argument_and_batch_shapes():
    m = M.get("DiCaCo+AxInPr(ij)")
    f = jax.jit(lambda mm, a, b: mm(a, b), static_argnums=0)
    T = random_poses(6, 24)
    U = random_poses(6, 25)
    ref = np.asarray(m(T, U))
    for shape in [(), (1,), (3, 2)]:
        n = int(np.prod(shape))
        out = f(M.get("DiCaCo+AxInPr(ij)"), T[:n].reshape(shape + (4, 4)),
                U[:n].reshape(shape + (4, 4)))
        assert out.shape == shape + (m.size,)
        np.testing.assert_allclose(np.asarray(out).reshape(n, -1), ref[:n], atol=1e-15)
    # broadcasting of leading axes
    out = m(T[:3, None], U[None, :2])
    assert out.shape == (3, 2, 5)
    np.testing.assert_allclose(np.asarray(out)[2, 1], ref[0] * 0 + np.asarray(m(T[2], U[1])),
                               atol=1e-15)
    # vmap and grad through a metric
    g = jax.vmap(jax.grad(lambda a, b: jnp.sum(m(a, b) ** 2)))(jnp.asarray(T), jnp.asarray(U))
    assert g.shape == (6, 4, 4) and np.all(np.isfinite(np.asarray(g)))


def test_multi_frame_residual_and_jacobian():
    chain = random_chain(3, 26)
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.1, 0.0]
    chain = chain.with_end_effectors([("tip", chain.n_rows - 1, None),
                                      ("elbow", 1, tool)])
    mf = M.MultiFrame((M.get("DiCaCo+AxInPr(ijk)"), M.get("DiCaCo")))
    assert mf.size == 9 and mf.n_frames == 2 and mf.partial
    assert mf.constraints == (M.FULL_POSE, M.POSITION)
    q = chain.random_q(3, seed=27)
    Tt = np.asarray(jaxik.ee_poses(chain, chain.random_q(3, seed=28)))  # (3, 2, 4, 4)
    Ta = np.asarray(jaxik.ee_poses(chain, q))
    e = np.asarray(mf(Ta, Tt))
    np.testing.assert_allclose(e[:, :6], np.asarray(M.get("DiCaCo+AxInPr(ijk)")(Ta[:, 0],
                                                                                 Tt[:, 0])))
    np.testing.assert_allclose(e[:, 6:], Ta[:, 1, :3, 3] - Tt[:, 1, :3, 3], atol=1e-15)
    e2, J = M.error_and_jacobian(mf, chain, q, Tt)  # ee defaults to all end-effectors
    np.testing.assert_allclose(np.asarray(e2), e, atol=1e-14)
    h = 1e-6
    qp = np.concatenate([q + s * h * np.eye(3)[j] for s in (1, -1) for j in range(3)])
    ep = np.asarray(mf(jaxik.ee_poses(chain, qp), np.tile(Tt, (6, 1, 1, 1)))).reshape(2, 3, 3, -1)
    fd = np.moveaxis((ep[0] - ep[1]) / (2 * h), 0, -1)
    np.testing.assert_allclose(np.asarray(J), fd, atol=1e-7)
    Jt = M.task_jacobian(mf, Ta, Tt)
    assert Jt.shape == (3, 9, 12)
    np.testing.assert_allclose(np.asarray(Jt)[:, 6:, 6:9], -np.tile(np.eye(3), (3, 1, 1)))
    with pytest.raises(ValueError, match="sequence of 2 end-effectors"):
        M.error_jacobian(mf, chain, q, Tt, ee="tip")
    with pytest.raises(ValueError, match=r"\(\.\.\., 2, 4, 4\)"):
        mf(Ta[:, 0], Tt[:, 0])


# ---------------------------------------------------------------------- success criteria
def np_thesis(Ta, Tt, pos_tol, ang_tol_deg):
    dp = np.abs(Ta[:3, 3] - Tt[:3, 3])
    ang = np.degrees(np.arccos(np.clip(np.sum(Ta[:3, :3] * Tt[:3, :3], 0), -1, 1)))
    return bool(np.all(dp <= pos_tol) and np.all(ang <= ang_tol_deg))


def test_thesis_success_against_numpy_reference_and_boundaries():
    rng = np.random.default_rng(29)
    Tt = random_poses(200, 30)
    Ta = Tt.copy()
    Ta[:, :3, 3] += rng.uniform(-0.015, 0.015, size=(200, 3))
    for i in range(200):
        Ta[i, :3, :3] = axis_rot(np.radians(rng.uniform(0.2, 1.6)), rng.normal(size=3)) @ Ta[i, :3, :3]
    ok = np.asarray(M.thesis_success(Ta, Tt))
    ref = np.array([np_thesis(a, b, 0.01, 1.0) for a, b in zip(Ta, Tt)])
    np.testing.assert_array_equal(ok, ref)
    assert 10 < ref.sum() < 190  # both outcomes occur
    crit = M.thesis_criterion(Ta, Tt)
    np.testing.assert_allclose(np.asarray(crit.position_error), np.abs(Ta - Tt)[:, :3, 3],
                               atol=1e-15)
    # boundaries: 9.9 mm / 10.1 mm in one coordinate; 0.99 / 1.01 degree about z
    T = random_poses(1, 31)[0]
    cases = []
    for off, deg, want in [(0.0099, 0.0, True), (0.0101, 0.0, False), (0.0, 0.99, True),
                           (0.0, 1.01, False)]:
        A = T @ rot4(axis_rot(np.radians(deg), [0, 0, 1])) if deg else T.copy()
        A[1, 3] += off
        cases.append((A, want))
    got = np.asarray(M.thesis_success(np.stack([c[0] for c in cases]), T))
    np.testing.assert_array_equal(got, [c[1] for c in cases])
    # axis angles about z: i and j turn by the angle, k not at all
    ang = np.asarray(M.thesis_criterion(cases[2][0], T).orientation_error)
    np.testing.assert_allclose(np.degrees(ang), [0.99, 0.99, 0.0], atol=1e-9)
    # custom (array) tolerances, jit without recompile
    f = jax.jit(M.thesis_success)
    a = f(Ta, Tt, 0.02, 2.0)
    n = f._cache_size()
    b = f(Ta, Tt, 0.005, 0.5)
    assert f._cache_size() == n
    np.testing.assert_array_equal(np.asarray(a), [np_thesis(x, y, .02, 2.) for x, y in zip(Ta, Tt)])
    np.testing.assert_array_equal(np.asarray(b), [np_thesis(x, y, .005, .5) for x, y in zip(Ta, Tt)])


def test_geodesic_criterion_and_bad_input():
    Tt = random_poses(50, 32)
    Ta = Tt.copy()
    rng = np.random.default_rng(33)
    Ta[:, :3, 3] += rng.normal(scale=0.008, size=(50, 3))
    for i in range(50):
        Ta[i, :3, :3] = axis_rot(np.radians(rng.uniform(0.1, 2.0)), rng.normal(size=3)) @ Ta[i, :3, :3]
    c = M.geodesic_criterion(Ta, Tt)
    dist = np.linalg.norm(Ta[:, :3, 3] - Tt[:, :3, 3], axis=1)
    ang = np.array([SciRot.from_matrix(a[:3, :3] @ b[:3, :3].T).magnitude()
                    for a, b in zip(Ta, Tt)])
    np.testing.assert_allclose(np.asarray(c.position_error), dist, atol=1e-15)
    np.testing.assert_allclose(np.asarray(c.orientation_error), ang, atol=1e-13)
    np.testing.assert_array_equal(np.asarray(c.success),
                                  (dist <= 0.01) & (ang <= np.radians(1.0)))
    np.testing.assert_array_equal(np.asarray(M.geodesic_success(Ta, Tt, 0.02, 3.0)),
                                  (dist <= 0.02) & (ang <= np.radians(3.0)))
    assert np.asarray(c.success).shape == (50,)
    bad = Ta[:2].copy()
    bad[0, 0, 0] = np.nan
    assert not bool(M.thesis_success(bad, Tt[:2])[0])  # NaN actual: unsuccessful
    with pytest.raises(ValueError, match="T_target contains NaN"):
        M.thesis_success(Ta[:2], bad)
    with pytest.raises(ValueError, match="pos_tol must be non-negative"):
        M.geodesic_success(Ta, Tt, pos_tol=-1.0)
    with pytest.raises(ValueError, match="T_actual must have shape"):
        M.thesis_success(np.eye(3), np.eye(4))
    # metric= selects the declared parts: a position-only task ignores the orientation
    pos_only = Ta.copy()
    pos_only[:, :3, :3] = Tt[:, :3, :3] @ axis_rot(2.0, [1.0, 2.0, 3.0])
    assert not np.asarray(M.geodesic_success(pos_only, Tt, 0.02, 3.0)).any()
    np.testing.assert_array_equal(np.asarray(M.geodesic_success(pos_only, Tt, 0.02, 3.0,
                                                                metric="EuDi")), dist <= 0.02)
    np.testing.assert_array_equal(
        np.asarray(M.thesis_success(pos_only, Tt, 0.01, 1.0, metric="DiCaCo(xy)")),
        np.all(np.abs(Ta - Tt)[:, :2, 3] <= 0.01, axis=1))
