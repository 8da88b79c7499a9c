"""Update rules and redundancy objectives against plain numpy re-derivations on fixed
inputs, Halley's step against a finite-difference second-order expansion, and a few
small-chain round trips for the remaining methods."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.chain import Chain
from jaxik import solve
from jaxik.solvers import (EllipsoidObstacles, JointMidrange, Manipulability, SecondaryTask,
                           ZghalCost)
from jaxik.solvers import linalg, update_rules as ur
from jaxik.solvers.redundancy import Context, gwpi_weights
from jaxik.solvers.residual import error_jacobian, pose_criterion

RNG = np.random.default_rng(2024)
J = RNG.normal(size=(6, 7))
E = RNG.normal(size=6)
V = RNG.normal(size=7)


def pinv(A):
    return np.linalg.pinv(A)


def dls(A, lam, w=None):
    Wi = np.eye(A.shape[1]) if w is None else np.diag(1.0 / w)
    return Wi @ A.T @ np.linalg.inv(A @ Wi @ A.T + lam ** 2 * np.eye(A.shape[0]))


def test_written_out_cholesky_matches_numpy():
    A = RNG.normal(size=(6, 6))
    M = A @ A.T + 0.1 * np.eye(6)
    b = RNG.normal(size=(6, 3))
    np.testing.assert_allclose(np.asarray(linalg.spd_solve(jnp.asarray(M), jnp.asarray(b))),
                               np.linalg.solve(M, b), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(linalg.gram(jnp.asarray(J))), J @ J.T, rtol=1e-12)


def test_transpose_inverse_pseudo_inverse_dls_steps():
    k = 0.6
    K = np.array([1, 2, 3, 1, 1, 0.5])
    np.testing.assert_allclose(ur.transpose_step(J, E, k, K, False), -k * J.T @ (K * E))
    d = -J.T @ E
    kopt = -(E @ (J @ d)) / ((J @ d) @ (J @ d))
    np.testing.assert_allclose(ur.transpose_step(J, E, k, 1.0, True), kopt * d, rtol=1e-10)
    Js = J[:, :6]
    np.testing.assert_allclose(ur.inverse_step(Js, E, k), -k * np.linalg.solve(Js, E),
                               rtol=1e-10)
    z = jnp.zeros(())
    np.testing.assert_allclose(ur.least_squares_step(J, E, k, z), -k * pinv(J) @ E, rtol=1e-8)
    lam = 0.3
    np.testing.assert_allclose(ur.least_squares_step(J, E, k, lam ** 2),
                               -k * dls(J, lam) @ E, rtol=1e-10)
    # over-determined residual (m > n) uses the n x n form: same DLS inverse
    Jt = RNG.normal(size=(9, 4))
    et = RNG.normal(size=9)
    np.testing.assert_allclose(ur.least_squares_step(Jt, et, 1.0, lam ** 2),
                               -dls(Jt, lam) @ et, rtol=1e-10)


def test_null_space_projections_and_gwpi():
    k, lam = 0.8, 0.25
    z = jnp.zeros(())
    # eq. 3.34: -k J+ e + (I - J+ J) v
    ref = -k * pinv(J) @ E + (np.eye(7) - pinv(J) @ J) @ V
    np.testing.assert_allclose(ur.least_squares_step(J, E, k, z, V), ref, rtol=1e-8)
    # eq. 3.40: DLS primary, pseudo-inverse projector
    ref = -k * dls(J, lam) @ E + (np.eye(7) - pinv(J) @ J) @ V
    np.testing.assert_allclose(ur.least_squares_step(J, E, k, lam ** 2, V, projector="pinv"),
                               ref, rtol=1e-8)
    # eq. 3.41 (Chiaverini): DLS projector
    ref = -k * dls(J, lam) @ E + (np.eye(7) - dls(J, lam) @ J) @ V
    np.testing.assert_allclose(ur.least_squares_step(J, E, k, lam ** 2, V, projector="dls"),
                               ref, rtol=1e-10)
    # 3.3.2.1: weighted DLS primary + unweighted DLS projector
    w = 1.0 + RNG.random(7) * 3
    ref = -k * dls(J, lam, w) @ E + (np.eye(7) - dls(J, lam) @ J) @ V
    got = ur.least_squares_step(J, E, k, lam ** 2, V, winv=1.0 / w, projector="dls")
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    # eq. 3.46 weighted pseudo-inverse == W^-1/2 (J W^-1/2)^+
    Wh = np.diag(w ** -0.5)
    np.testing.assert_allclose(ur.least_squares_step(J, E, 1.0, z, winv=1.0 / w),
                               -Wh @ pinv(J @ Wh) @ E, rtol=1e-8)
    # gradient weights: 1 + |g| where |g| grows, else 1
    g = np.array([1.0, -2.0, 0.5, 0, 3, -1, 2])
    prev = np.array([0.5, 3.0, 0.5, 0, 1, 2, 2.5])
    wg, cur = gwpi_weights(jnp.asarray(g), jnp.asarray(prev))
    np.testing.assert_allclose(wg, [2.0, 1.0, 1.5, 1.0, 4.0, 1.0, 1.0])
    np.testing.assert_allclose(cur, np.abs(g))


def test_sdls_step_matches_reference():
    """Buss & Kim's SDLS computed here with an explicit numpy loop over singular values."""
    k, gmax = 1.0, np.pi / 4
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    rho = np.array([np.linalg.norm(J[:3, j]) + np.linalg.norm(J[3:, j]) for j in range(7)])

    def clamp(w, d):
        m = np.max(np.abs(w))
        return w * d / m if m > d else w
    phi = np.zeros(7)
    for i in range(6):
        u, v = U[:, i], Vt[i]
        alpha = u @ (-k * E)
        N = np.linalg.norm(u[:3]) + np.linalg.norm(u[3:])
        M = np.sum(np.abs(v) * rho) / s[i]
        gamma = gmax * min(1.0, N / M)
        phi += clamp(alpha / s[i] * v, gamma)
    ref = clamp(phi, gmax)
    np.testing.assert_allclose(ur.sdls_step(J, E, k, gmax), ref, rtol=1e-9)


def test_manipulability_damping_eq_3_29():
    mu = np.linalg.det(J @ J.T)
    lam = ur.manipulability_damping(J, 0.5, 2 * mu)
    assert float(lam) == pytest.approx(0.5 * (1 - 0.5), rel=1e-9)
    assert float(ur.manipulability_damping(J, 0.5, 0.5 * mu)) == 0.0


# ---------------------------------------------------------------------- on a chain
def arm():
    rows = [dict(theta=0, alpha=0, a=0, d=300, lower=-170, upper=170),
            dict(theta=0, alpha=-90, a=0, d=0, lower=-120, upper=120),
            dict(theta=0, alpha=0, a=400, d=0, lower=-150, upper=150),
            dict(theta=0, alpha=90, a=0, d=350, lower=-150, upper=150),
            dict(theta=0, alpha=-90, a=0, d=0, lower=-120, upper=120),
            dict(theta=0, alpha=90, a=0, d=100, lower=-170, upper=170)]
    return Chain.from_dh(rows, convention="modified", angle_unit="deg", length_unit="mm",
                         name="arm6")


@pytest.fixture(scope="module")
def ch():
    return arm()


def test_error_jacobian_equals_autodiff_of_composition(ch):
    q = jnp.asarray(ch.random_q(seed=1))
    Tt = jaxik.fk(ch, jnp.asarray(ch.random_q(seed=2)))
    for key in ("DiCaCo+AxInPr(ijk)", "DiCaCo+ReOrVe(CGR)", "DiCaCo+DiNoQu"):
        e, Je, _, _ = error_jacobian(key, ch, q, Tt)
        from jaxik.solvers.residual import resolve_metric
        m = resolve_metric(key)
        ref = jax.jacfwd(lambda x: m(jaxik.fk(ch, x), Tt))(q)
        np.testing.assert_allclose(np.asarray(Je), np.asarray(ref), rtol=1e-9, atol=1e-12)


def test_halley_step_second_order_model(ch):
    """The Halley step solves e + J dq + 1/2 F''[a, dq] = 0 (a = Newton step); F'' from
    central finite differences of the residual; D J[a] from finite differences of J."""
    from jaxik.solvers.residual import resolve_metric
    m = resolve_metric("DiCaCo+AxInPr(ijk)")
    x = jnp.asarray(ch.random_q(seed=4))
    Tt = jaxik.fk(ch, x + 0.2)
    F = lambda y: m(jaxik.fk(ch, y), Tt)  # noqa: E731
    jac = lambda y: error_jacobian(m, ch, y, Tt)[1]  # noqa: E731
    e, Je = F(x), jac(x)
    dq, a, DJa = ur.halley_step(jac, x, Je, e, 1.0, jnp.zeros(()))
    h = 1e-5
    fd = (jac(x + h * a) - jac(x - h * a)) / (2 * h)
    np.testing.assert_allclose(np.asarray(DJa), np.asarray(fd), atol=1e-8)
    np.testing.assert_allclose(np.asarray(a), -np.linalg.solve(np.asarray(Je), np.asarray(e)),
                               rtol=1e-8)
    h = 1e-4
    F2 = (F(x + h * a + h * dq) - F(x + h * a - h * dq) - F(x - h * a + h * dq)
          + F(x - h * a - h * dq)) / (4 * h * h)
    model = e + Je @ dq + 0.5 * F2
    assert float(jnp.max(jnp.abs(model))) < 1e-6 * float(jnp.max(jnp.abs(e)))
    # and it is not the Newton step
    assert float(jnp.max(jnp.abs(dq - a))) > 1e-4


def test_objective_gradients(ch):
    q = jnp.asarray(ch.random_q(seed=9))
    lo, hi = jnp.asarray(ch.lower), jnp.asarray(ch.upper)
    J6, T = jaxik.jacobian(ch, q), jaxik.fk(ch, q)
    ctx = Context(ch, q, jnp.ones(6), T, J6, lo, hi, jnp.ones(6, bool))
    for obj in (JointMidrange(), ZghalCost(),
                EllipsoidObstacles(centers=T[:3, 3] + jnp.array([0.1, 0.05, 0.0]),
                                   shapes=jnp.eye(3) * 25.0, weights=10.0, threshold=50.0),
                Manipulability()):
        g = obj.gradient(ctx)
        ref = jax.grad(lambda y: obj.value(ch, y))(q)
        np.testing.assert_allclose(np.asarray(g), np.asarray(ref), rtol=1e-6, atol=1e-10)
    # eq. 3.36 and 3.37 values
    qn = np.asarray(q)
    l_, h_ = np.asarray(lo), np.asarray(hi)
    assert float(JointMidrange().value(ch, q)) == pytest.approx(
        np.sum(((qn - (l_ + h_) / 2) / (h_ - l_)) ** 2) / 12)
    assert float(ZghalCost().value(ch, q)) == pytest.approx(
        0.25 * np.sum((h_ - l_) ** 2 / ((h_ - qn) * (qn - l_))))
    # Zghal's gradient stays finite and points back into range beyond a limit
    q_out = q.at[0].set(hi[0] + 0.1)
    g = ZghalCost()._grad(q_out, lo, hi, jnp.ones(6, bool))
    assert bool(jnp.all(jnp.isfinite(g))) and float(g[0]) > 0


# ---------------------------------------------------------------------- other methods
@pytest.fixture(scope="module")
def arm_targets(ch):
    q = ch.random_q(64, seed=5)
    return np.asarray(jaxik.fk(ch, q))


@pytest.mark.parametrize("key, rate", [
    # measured on these 64 targets (JPI-NM: 96.9 % in 23.5 iterations on average)
    ("HALLEY-NM-MNI60", 0.95),     # measured 100 % in 8.9 iterations
    ("SDLS-NM-MNI60", 0.88),       # measured 93.8 %
    ("JI-NM-MNI60", 0.9),          # square (6 joints, 6 residual rows), measured 96.9 %
    ("LBFGS-NM-MNI100", 0.9),      # measured 100 % in 35 iterations
    ("NEWTON-NM-MNI60", 0.7),      # measured 81.3 %
])
def test_other_methods_round_trip(ch, arm_targets, key, rate):
    r = solve(ch, arm_targets, config=key)
    assert r.success.mean() >= rate
    assert bool(jnp.all(jnp.isfinite(r.q)))


def test_jacobian_transpose_position_task(ch, arm_targets):
    # thesis footnote 4: JT needs coarse tolerances; position-only task, optimal step size
    r = solve(ch, arm_targets, config="JT-NM-DiCaCo-MNI300", step_rule="optimal")
    assert r.success.mean() >= 0.9     # measured 100 % in 30 iterations


def test_obstacle_and_secondary_task_shape_the_solution(ch, arm_targets):
    """Redundant (position-only) tasks: the self-motion moves the solution away from an
    obstacle / towards a second task, while the main task is still reached."""
    T = arm_targets[:16]
    base = solve(ch, T, config="DLS(ADF)-VJM(TM)-DiCaCo-MNI100")
    # second-priority task: keep the end-effector z axis as in a reference pose (eq. 3.39)
    Tref = jnp.asarray(T[0])
    task = SecondaryTask(target=Tref, gain=0.5, metric="AxInPr(k)")
    r = solve(ch, T, config="DLS(ADF)-VJM(TM)-DiCaCo-MNI100", objectives=(task,),
              projector="dls")
    assert r.success.mean() >= 0.8 * base.success.mean()
    zk = lambda res: np.sum(np.asarray(jaxik.fk(ch, res.q))[:, :3, 2] * np.asarray(Tref)[:3, 2], -1)  # noqa: E731
    ok = np.asarray(r.success & base.success)
    assert np.mean(zk(r)[ok]) > np.mean(zk(base)[ok]) + 0.05


# ---------------------------------------------------------------------- CLI file formats
def test_cli_target_files(tmp_path):
    import argparse

    from jaxik.cli.solve import add_solve_parser
    from jaxik.cli.targets import load_targets, quat_to_matrix

    ch = arm()
    T = np.asarray(jaxik.fk(ch, ch.random_q(5, seed=1)))
    np.savez(tmp_path / "t.npz", T=T)
    np.testing.assert_array_equal(load_targets(str(tmp_path / "t.npz")), T)
    (tmp_path / "t.csv").write_text("\n".join(",".join(f"{v:.17g}" for v in row)
                                              for row in T.reshape(5, 16)))
    np.testing.assert_allclose(load_targets(str(tmp_path / "t.csv")), T, rtol=0, atol=1e-15)
    # position + quaternion rows (scalar first): a half turn about z
    P = quat_to_matrix(np.array([[1.0, 2, 3, 0, 0, 0, 1]]))
    np.testing.assert_allclose(P[0], [[-1, 0, 0, 1], [0, -1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]],
                               atol=1e-15)
    (tmp_path / "bad.csv").write_text("x,y,z\n1,2,oops\n")
    with pytest.raises(ValueError, match="line"):
        load_targets(str(tmp_path / "bad.csv"))
    (tmp_path / "five.csv").write_text("1,2,3,4,5\n")
    with pytest.raises(ValueError, match="16"):
        load_targets(str(tmp_path / "five.csv"))
    with pytest.raises(ValueError, match="unknown file type"):
        load_targets(str(tmp_path / "t.xlsx"))
    ap = argparse.ArgumentParser()
    add_solve_parser(ap.add_subparsers(dest="cmd"))
    a = ap.parse_args(["solve", "--robot", "pa10", "--random", "10", "--strict"])
    assert a.random == 10 and a.strict and callable(a.func)
