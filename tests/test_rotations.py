"""Tests for jaxik.rotations against independent numpy / scipy references."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation as SciRot

from jaxik import rotations as rot

PARAMS = rot.PARAMETRIZATIONS


# ---------------------------------------------------------------------- numpy references
def np_skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def np_rodrigues(phi, u):
    """Eq. 5.10 in plain numpy."""
    K = np_skew(u)
    return np.eye(3) + np.sin(phi) * K + (1 - np.cos(phi)) * K @ K


def np_gen(param, phi):
    return {"IDTY": phi, "LIN": np.sin(phi), "RER": 2 * np.sin(phi / 2),
            "CGR": 2 * np.tan(phi / 2), "WM": 4 * np.tan(phi / 4),
            "BaTr": np.cbrt(6 * (phi - np.sin(phi))), "EXP": np.expm1(phi)}[param]


def np_eq_5_13(param, phi, u):
    """Eq. 5.13 with nu = 2 sin(phi/2)/p(phi), epsilon = 2 tan(phi/2)/p(phi)."""
    p = np_gen(param, phi)
    nu = 2 * np.sin(phi / 2) / p
    eps = 2 * np.tan(phi / 2) / p
    P = np_skew(p * u)
    return np.eye(3) + nu ** 2 / eps * P + nu ** 2 / 2 * P @ P


def random_rotations(n, seed):
    return SciRot.random(n, random_state=seed)


def scipy_quat(r):
    q = r.as_quat()[..., [3, 0, 1, 2]]
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def half_turns(n, seed, delta=0.0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return SciRot.from_rotvec((np.pi - delta) * u)


# ---------------------------------------------------------------------- quaternions
def test_quat_from_matrix_matches_scipy_and_round_trips():
    r = random_rotations(300, 1)
    R = r.as_matrix()
    q = np.asarray(rot.quat_from_matrix(R))
    np.testing.assert_allclose(q, scipy_quat(r), atol=1e-14)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.asarray(rot.matrix_from_quat(q)), R, atol=1e-14)
    # each Shepperd branch is exercised: half turns about x, y, z and generic ones
    for axis in np.eye(3):
        Rh = np_rodrigues(np.pi, axis)
        qh = np.asarray(rot.quat_from_matrix(Rh))
        np.testing.assert_allclose(qh, np.r_[0.0, axis], atol=1e-15)


def test_quat_non_canonical_and_sign_canonical_half_turn():
    R = np.diag([-1.0, 1.0, -1.0])  # exact half turn about +-y: eta == 0
    q = np.asarray(rot.quat_from_matrix(R, canonical=True))
    np.testing.assert_allclose(q, [0, 0, 1, 0], atol=1e-15)  # first non-zero entry positive
    qn = np.asarray(rot.quat_from_matrix(R, canonical=False))
    np.testing.assert_allclose(np.abs(qn), [0, 0, 1, 0], atol=1e-15)


def test_quat_multiply_composes_matrices():
    a, b = random_rotations(20, 2), random_rotations(20, 3)
    qa, qb = scipy_quat(a), scipy_quat(b)
    Rab = np.asarray(rot.matrix_from_quat(rot.quat_multiply(qa, qb)))
    np.testing.assert_allclose(Rab, a.as_matrix() @ b.as_matrix(), atol=1e-14)
    qi = np.asarray(rot.quat_multiply(qa, rot.quat_conjugate(qa)))
    np.testing.assert_allclose(qi, np.tile([1.0, 0, 0, 0], (20, 1)), atol=1e-15)


# ---------------------------------------------------------------------- log / exp / angle
def test_log_exp_angle_against_scipy():
    r = random_rotations(300, 4)
    R = r.as_matrix()
    np.testing.assert_allclose(np.asarray(rot.log(R)), r.as_rotvec(), atol=1e-13)
    np.testing.assert_allclose(np.asarray(rot.exp(r.as_rotvec())), R, atol=1e-14)
    np.testing.assert_allclose(np.asarray(rot.rotation_angle(R)), r.magnitude(), atol=1e-14)
    phi, u = rot.angle_axis_from_matrix(R)
    np.testing.assert_allclose(np.asarray(phi)[:, None] * np.asarray(u), r.as_rotvec(),
                               atol=1e-13)
    np.testing.assert_allclose(np.asarray(rot.matrix_from_angle_axis(phi, 3.0 * u)), R,
                               atol=1e-14)
    b = random_rotations(300, 5)
    np.testing.assert_allclose(np.asarray(rot.angle_between(R, b.as_matrix())),
                               (r * b.inv()).magnitude(), atol=1e-13)


@pytest.mark.parametrize("phi", [0.0, 1e-12, 1e-7, 1e-4, np.pi - 1e-9, np.pi])
def test_angle_is_accurate_at_zero_and_pi(phi):
    u = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    R = np_rodrigues(phi, u)
    got = float(rot.rotation_angle(R))
    assert abs(got - phi) < 1e-13 + 1e-12 * phi
    w = np.asarray(rot.log(R))
    assert abs(np.linalg.norm(w) - phi) < 1e-13


def test_skew_vee_sin_vector():
    v = np.array([0.1, -2.0, 0.7])
    np.testing.assert_allclose(np.asarray(rot.skew(v)), np_skew(v))
    np.testing.assert_allclose(np.asarray(rot.vee(np_skew(v))), v)
    R = np_rodrigues(0.4, np.array([0, 0.6, 0.8]))
    np.testing.assert_allclose(np.asarray(rot.sin_vector(R)), np.sin(0.4) * np.array([0, .6, .8]),
                               atol=1e-15)


# ---------------------------------------------------------------------- vectorial (5.2.3)
@pytest.mark.parametrize("param", PARAMS)
def test_vector_matches_generating_function_and_eq_5_13(param):
    r = random_rotations(200, 6)
    phi, u = r.magnitude(), r.as_rotvec() / r.magnitude()[:, None]
    if param == "LIN":  # sin is injective on [0, pi/2] only
        keep = phi < np.pi / 2 - 1e-3
        phi, u, r = phi[keep], u[keep], r[keep]
    v = np.asarray(rot.vector_from_matrix(r.as_matrix(), param))
    np.testing.assert_allclose(v, np_gen(param, phi)[:, None] * u, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rot.generating_function(param, phi)),
                               np_gen(param, phi), rtol=1e-12, atol=1e-14)
    # eq. 5.13 rebuild: jaxik vs the literal numpy formula vs the true rotation
    Rb = np.asarray(rot.matrix_from_vector(v, param))
    ref = np.stack([np_eq_5_13(param, a, b) for a, b in zip(phi, u)])
    np.testing.assert_allclose(Rb, ref, atol=1e-12)
    np.testing.assert_allclose(Rb, r.as_matrix(), atol=1e-12)
    # round trip through the inverse generating function
    np.testing.assert_allclose(np.asarray(rot.inverse_generating_function(param,
                                                                          np_gen(param, phi))),
                               phi, atol=1e-11)


@pytest.mark.parametrize("param", PARAMS)
def test_small_vector_taylor_branch_is_continuous(param):
    """Across the small-|p| threshold the eq. 5.13 rebuild agrees with exp of the exact
    angle (the Taylor coefficients of phi/|p| are right)."""
    u = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    for n in (1e-9, 3e-8, 1e-6, 1e-3):
        phi = float(rot.inverse_generating_function(param, n)) if param != "BaTr" else None
        if param == "BaTr":
            phi = float(rot.inverse_generating_function(param, jnp.float64(n)))
        R = np.asarray(rot.matrix_from_vector(n * u, param))
        np.testing.assert_allclose(R, np_rodrigues(phi, u), atol=1e-15)


def test_batr_inverse_and_exp_definition():
    p = np.linspace(0.0, (6 * np.pi) ** (1 / 3), 101)
    phi = np.asarray(rot.inverse_generating_function("BaTr", p))
    np.testing.assert_allclose(np.cbrt(6 * (phi - np.sin(phi))), p, atol=1e-14)
    g = jax.vmap(jax.grad(lambda x: rot.inverse_generating_function("BaTr", x)))(p[1:])
    dp = 2 * (1 - np.cos(phi[1:])) / p[1:] ** 2  # d/dphi (6(phi - sin))^(1/3)
    np.testing.assert_allclose(np.asarray(g), 1 / dp, rtol=1e-10)
    # EXP differs from IDTY by scaling |p| = e^phi - 1, same direction
    R = np_rodrigues(2.0, np.array([1.0, 0, 0]))
    np.testing.assert_allclose(np.asarray(rot.vector_from_matrix(R, "EXP")),
                               [np.expm1(2.0), 0, 0], rtol=1e-14)


def test_parametrization_names():
    assert rot.parametrization_name("cayley-gibbs-rodrigues") == "CGR"
    assert rot.parametrization_name("batr") == "BaTr"
    with pytest.raises(ValueError, match="unknown vectorial parametrization"):
        rot.parametrization_name("quux")


# ---------------------------------------------------------------------- gradients and dtypes
def _bundle_fn(R):
    """Every R -> value function of the module, one jitted graph (compiled once per dtype)."""
    out = {"quat": rot.quat_from_matrix(R), "log": rot.log(R),
           "angle": rot.rotation_angle(R), "euler": rot.euler_from_matrix(R, "ZYX")}
    for p in PARAMS:
        out[f"vec_{p}"] = rot.vector_from_matrix(R, p)
    return out


def _vec_bundle_fn(v):
    out = {"exp": rot.exp(v)}
    for p in PARAMS:
        out[p] = rot.matrix_from_vector(v, p)
    return out


_bundle = jax.jit(_bundle_fn)
_bundle_jac = jax.jit(jax.vmap(jax.jacfwd(_bundle_fn)))
_vec_bundle = jax.jit(_vec_bundle_fn)
_vec_bundle_jac = jax.jit(jax.vmap(jax.jacfwd(_vec_bundle_fn)))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_finite_values_and_gradients_at_zero_and_near_pi(dtype):
    eps = np.finfo(dtype).eps
    u = np.array([0.48, -0.6, 0.64])
    angles = [0.0, 10 * eps, np.pi - 1e-3, np.pi - 10 * np.sqrt(eps), np.pi]
    Rs = jnp.asarray(np.stack([np_rodrigues(a, u) for a in angles]).astype(dtype))
    vals, jacs = _bundle(Rs), _bundle_jac(Rs)
    # CGR is infinite at a half turn: clamped to a large, finite value (index 4: phi = pi)
    assert np.linalg.norm(np.asarray(vals["vec_CGR"])[4]) > 1e3
    for name in vals:
        assert vals[name].dtype == dtype, name
        assert np.all(np.isfinite(np.asarray(vals[name]))), name
        assert np.all(np.isfinite(np.asarray(jacs[name]))), name
    vs = jnp.asarray(np.stack([a * u for a in [0.0, 10 * eps, 1.0]]).astype(dtype))
    jac = _vec_bundle_jac(vs)
    for name, J in jac.items():
        J = np.asarray(J)
        assert J.dtype == dtype and np.all(np.isfinite(J)), name
        # at p = 0 every parametrization has dR = (dp x) (kappa = 1)
        np.testing.assert_allclose(J[0, :, :, 0], np_skew([1.0, 0, 0]), atol=10 * eps)


def test_autodiff_matches_central_differences():
    """Jacobians of R(w) -> p(R) and p -> R (eq. 5.13) vs central differences."""
    h = 1e-6
    R0 = random_rotations(5, 7).as_matrix()  # batch of 5: shares the compiled Jacobian
    J = _bundle_jac(jnp.asarray(R0))
    dirs = np.stack([np_skew(e) for e in np.eye(3)])  # perturbation exp(t e_d) R0
    pts = np.stack([np.stack([np_rodrigues(sgn * h, e) @ R0 for e in np.eye(3)])
                    for sgn in (1.0, -1.0)])  # (2, 3 dirs, 5 samples, 3, 3)
    vals_all = _bundle(jnp.asarray(pts.reshape(-1, 3, 3)))
    for p in PARAMS:
        vals = np.asarray(vals_all[f"vec_{p}"]).reshape(2, 3, 5, 3)
        fd = (vals[0] - vals[1]) / (2 * h)  # dir, sample, comp
        Jp = np.asarray(J[f"vec_{p}"])  # sample, comp, 3, 3
        ad = np.einsum("scij,dik,skj->dsc", Jp, dirs, R0)
        np.testing.assert_allclose(ad, fd, atol=1e-7, rtol=1e-6, err_msg=p)
    v = 0.3 * np.array([[0.2, -0.4, 0.9]])
    Jv = _vec_bundle_jac(jnp.asarray(v))
    pv = np.concatenate([v + h * np.eye(3), v - h * np.eye(3)], 0)
    vals = _vec_bundle(jnp.asarray(pv))
    for name in vals:
        fd = (np.asarray(vals[name])[:3] - np.asarray(vals[name])[3:]) / (2 * h)
        np.testing.assert_allclose(np.asarray(Jv[name])[0], np.moveaxis(fd, 0, -1), atol=1e-8,
                                   err_msg=name)


def test_batch_shapes_jit_and_bad_input():
    r = random_rotations(6, 8).as_matrix()
    small = jax.jit(lambda R: {"quat": rot.quat_from_matrix(R), "angle": rot.rotation_angle(R),
                               "vec_BaTr": rot.vector_from_matrix(R, "BaTr"),
                               "euler": rot.euler_from_matrix(R, "ZYX")})
    flat = small(jnp.asarray(r))
    for shape in [(), (1,), (3, 2)]:
        n = int(np.prod(shape))
        out = small(jnp.asarray(r[:n].reshape(shape + (3, 3))))
        for name, val in out.items():
            tail = () if name == "angle" else (4,) if name == "quat" else (3,)
            assert val.shape == shape + tail, name
            np.testing.assert_allclose(np.asarray(val).reshape((n,) + tail),
                                       np.asarray(flat[name])[:n], atol=1e-15, err_msg=name)
    # eager (unjitted) and jitted agree
    np.testing.assert_allclose(np.asarray(rot.vector_from_matrix(r, "BaTr")),
                               np.asarray(flat["vec_BaTr"]), atol=1e-15)
    with pytest.raises(ValueError, match=r"R must have shape \(\.\.\., 3, 3\)"):
        rot.log(np.eye(4))
    with pytest.raises(ValueError, match="seq must be one of"):
        rot.euler_from_matrix(np.eye(3), "XXY")
    with pytest.raises(ValueError, match="seq must be one of"):
        rot.euler_from_matrix(np.eye(3), "Zyx")


# ---------------------------------------------------------------------- Euler angles (5.2.4)
@pytest.mark.parametrize("seq", list(rot.EULER_SEQUENCES) + [s.lower() for s in
                                                              rot.EULER_SEQUENCES])
def test_euler_against_scipy_and_round_trip(seq):
    r = random_rotations(100, 9)
    R = r.as_matrix()
    e = np.asarray(rot.euler_from_matrix(R, seq))
    ref = r.as_euler(seq)
    np.testing.assert_allclose(np.angle(np.exp(1j * (e - ref))), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rot.matrix_from_euler(e, seq)), R, atol=1e-13)
    np.testing.assert_allclose(np.asarray(rot.matrix_from_euler(ref, seq)),
                               SciRot.from_euler(seq, ref).as_matrix(), atol=1e-13)


@pytest.mark.parametrize("seq", ["ZYX", "XYZ", "ZYZ", "xzx"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_euler_gimbal_lock_is_flagged_finite_and_reconstructs(seq, dtype):
    proper = seq[0].lower() == seq[2].lower()
    eps = np.finfo(dtype).eps
    mids = ([0.0, 0.5 * np.sqrt(eps), np.pi] if proper
            else [np.pi / 2, np.pi / 2 - 0.5 * np.sqrt(eps), -np.pi / 2])
    ang = np.array([[0.7, b, -0.4] for b in mids])
    R = SciRot.from_euler(seq, ang).as_matrix().astype(dtype)
    e = rot.euler_from_matrix(R, seq)
    assert np.all(np.isfinite(np.asarray(e)))
    assert np.all(np.asarray(rot.euler_singular(R, seq)))
    np.testing.assert_allclose(np.asarray(rot.matrix_from_euler(e, seq)), R,
                               atol=50 * np.sqrt(eps))
    jac = jax.vmap(jax.jacfwd(lambda M: rot.euler_from_matrix(M, seq)))(jnp.asarray(R))
    assert np.all(np.isfinite(np.asarray(jac)))
    far = SciRot.from_euler(seq, [[0.7, 0.9, -0.4]]).as_matrix().astype(dtype)
    assert not np.any(np.asarray(rot.euler_singular(far, seq)))


# ---------------------------------------------------------------------- hypothesis
unit = st.floats(-1.0, 1.0, allow_nan=False, width=64)


@settings(max_examples=40, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda t: sum(x * x for x in t) > 1e-3),
       st.sampled_from(PARAMS))
def test_hypothesis_vector_round_trip(qt, param):
    q = np.array(qt) / np.linalg.norm(qt)
    R = SciRot.from_quat(q[[1, 2, 3, 0]]).as_matrix()
    phi = SciRot.from_matrix(R).magnitude()
    if param == "LIN" and phi > np.pi / 2 - 1e-3:
        return
    if param == "CGR" and phi > np.pi - 1e-3:
        return
    v = _vec_jit(R, param)
    Rb = np.asarray(_mat_jit(v, param))
    # within 1e-3 rad of a half turn, generating functions whose slope vanishes at pi (RER:
    # 2 sin(phi/2)) lose about eps / (pi - phi) of precision in the inverse
    tol = 1e-10 if phi < np.pi - 1e-3 else 1e-7
    np.testing.assert_allclose(Rb, R, atol=tol)


_vec_jit = jax.jit(rot.vector_from_matrix, static_argnums=1)
_mat_jit = jax.jit(rot.matrix_from_vector, static_argnums=1)


@pytest.mark.parametrize("sa,sb,axis", [((6, 1, 7), (1, 6, 7), -1), ((6, 7, 1), (6, 1, 7), 0),
                                        ((6, 7), (6, 1), 0), ((5, 3, 3, 1), (5, 1, 3, 3), -2),
                                        ((4,), (4,), -1), ((2, 0), (2, 0), -1)])
def test_fsum_prod_is_the_sum_of_the_products(sa, sb, axis):
    """fsum_prod(a, b) is the sum of the products along ``axis`` in order: within a few
    rounding errors of the exactly rounded sum (math.fsum of the float64 products; XLA may
    fuse a product into its addition, an FMA, so the last bit need not equal fsum(a * b));
    under jit and vmap alike, and a scaled row scales exactly."""
    from jaxik.rotations import fsum, fsum_prod
    rng = np.random.default_rng(len(sa) * 10 + len(sb))
    a, b = rng.standard_normal(sa), rng.standard_normal(sb)
    got = np.asarray(jax.jit(lambda a, b: fsum_prod(a, b, axis=axis))(a, b))
    ref = np.asarray(jax.jit(lambda a, b: fsum(a * b, axis=axis))(a, b))
    prod = np.moveaxis(np.broadcast_arrays(a, b)[0] * np.broadcast_arrays(a, b)[1], axis, -1)
    rows = prod.reshape(int(np.prod(prod.shape[:-1])), prod.shape[-1])
    exact = np.array([math.fsum(r) for r in rows], np.float64).reshape(prod.shape[:-1])
    n = max(prod.shape[-1], 1)
    bound = 2 * n * np.finfo(np.float64).eps * np.sum(np.abs(prod), axis=-1) + 1e-300
    assert got.shape == ref.shape == exact.shape
    assert np.all(np.abs(got - exact) <= bound)
    assert np.all(np.abs(ref - exact) <= bound)
    A = np.stack([a, 2.0 * a, -a])
    vm = np.asarray(jax.vmap(lambda x: fsum_prod(x, b, axis=axis))(A))
    np.testing.assert_array_equal(vm[1], 2.0 * vm[0])
    np.testing.assert_array_equal(vm[2], -vm[0])
    assert np.all(np.abs(vm[0] - exact) <= bound)


def test_fsum_prod_refuses_shapes_that_do_not_broadcast():
    from jaxik.rotations import fsum_prod
    with pytest.raises(ValueError, match="do not broadcast"):
        fsum_prod(np.ones((3, 4)), np.ones((3, 5)), axis=-1)
