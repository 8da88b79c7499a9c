"""jaxik.analytic (thesis chapter 4): closed-form PR2 arm IK, permission set, redundancy
Jacobian, optimal redundancy resolution (Table 6.5) and the analytic seeding strategy.

References are independent: the chain's DH forward kinematics, a numpy transcription of the
hand formulas (A.4)-(A.6) (with the corrected e51), central finite differences of the closed
form, and brute-force scans over phi."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.analytic import pr2
from jaxik.multistart.starts import analytic_starts

D = np.deg2rad
Q_TABLE = D([-28, 126, -45.6, 78, 36, 78, 36])   # wrist pose of the Table 6.5 target


@pytest.fixture(scope="module")
def arm():
    return jaxik.load_robot("pr2_right_arm")


@pytest.fixture(scope="module")
def magiks():
    return jaxik.load_robot("pr2_right_arm_magiks")


@pytest.fixture(scope="module")
def target():
    """The Table 6.5 wrist pose (relative to the arm base) from the DH chain."""
    ch = jaxik.load_robot("pr2_right_arm")
    return np.asarray(jaxik.fk(ch, Q_TABLE)) @ np.linalg.inv(np.asarray(ch.tools[0]))


def _wrap(d):
    return (d + np.pi) % (2 * np.pi) - np.pi


def test_magiks_model_and_published_target(magiks, target):
    assert np.allclose(np.rad2deg(magiks.lower), [-130, 60, -180, 0, -180, 0, -180])
    assert np.allclose(np.rad2deg(magiks.upper), [40, 170, 44, 130, 180, 130, 180])
    assert "MAGIKS" in jaxik.robot_info("pr2_right_arm_magiks")["source"]
    printed = np.array([[0.5756, 0.1526, -0.8034, 0.2024], [0.8107, 0.0221, 0.5851, -0.3617],
                        [0.1071, -0.9880, -0.1110, -0.4521]])
    assert np.abs(target[:3] - printed).max() < 1e-4


def test_wrist_fk_formulas_equal_dh_chain(arm):
    q = arm.random_q((3, 2), seed=3)
    T = np.asarray(jaxik.fk(arm, q)) @ np.linalg.inv(np.asarray(arm.tools[0]))
    post = np.asarray(arm.post)
    p = np.asarray(pr2.wrist_position(jnp.asarray(q), post[0, 0, 3], post[2, 2, 3],
                                      post[4, 2, 3]))
    assert np.abs(p - T[..., :3, 3]).max() < 1e-12           # (4.28)-(4.30)
    assert np.abs(np.asarray(pr2.fk_wrist(q[0, 0], chain=arm)) - T[0, 0]).max() < 1e-12


def test_round_trip_branches_contain_q(arm):
    q = arm.random_q(40, seed=7)
    T = np.asarray(jaxik.fk(arm, q))
    qs, valid = pr2.ik(T, q[:, 0], chain=arm, frame="gripper")
    qs, valid = np.asarray(qs), np.asarray(valid)
    err = np.abs(_wrap(qs - q[:, None])).max(-1)
    best = np.where(valid, err, np.inf).min(-1)
    assert best.max() < 1e-9
    # every valid branch reaches the target, and is in range
    Tb = np.asarray(jaxik.fk(arm, qs))
    perr = np.abs(Tb - T[:, None]).max((-2, -1))
    assert perr[valid].max() < 1e-9
    inr = (qs >= arm.lower - 1e-9) & (qs <= arm.upper + 1e-9)
    assert np.all(inr[valid])


def test_table_target_at_minus_28_has_exactly_one_branch(magiks, target):
    qs, valid = pr2.ik(target, D(-28.0), chain=magiks)
    valid = np.asarray(valid)
    assert valid.sum() == 1
    assert np.abs(np.asarray(qs)[valid][0] - Q_TABLE).max() < 1e-9


@pytest.fixture(scope="module")
def scan(magiks, target):
    """Permission sets and a 1024-point phi scan for the Table 6.5 target and six random
    reachable targets (one compiled shape each)."""
    q = magiks.random_q(6, seed=11)
    Tw = np.concatenate([target[None], np.asarray(pr2.fk_wrist(q, chain=magiks))])
    ps = pr2.permission_set(Tw, chain=magiks)
    phis = np.linspace(magiks.lower[0], magiks.upper[0], 1024)
    _, valid = pr2.ik(Tw[:, None], phis[None], chain=magiks)
    return q, ps, phis, np.asarray(valid).any(-1)


def test_permission_set_matches_rederivation_and_scan(scan):
    q, ps, phis, feas = scan
    b = np.rad2deg(np.asarray(ps.bounds[0])[: int(ps.count[0])])
    assert b.shape == (1, 2)
    assert abs(b[0, 0] - (-109.08)) < 0.05 and abs(b[0, 1] - (-12.45)) < 0.05
    # every phi with an in-range solution lies inside; none outside; the exactly feasible
    # set of the Table 6.5 target is [-92.54, -12.46] (spacing of the scan 0.166 deg)
    inside = np.asarray(ps.contains(phis[None]))
    assert np.all(inside[feas]) and not np.any(feas & ~inside)
    assert feas.any(-1).all() and np.asarray(ps.contains(np.r_[Q_TABLE[0], q[:, 0]][:, None])).all()
    f = np.rad2deg(phis[feas[0]])
    assert abs(f.min() - (-92.54)) < 0.17 and abs(f.max() - (-12.46)) < 0.17


def _hand_jacobian(R, p, q, a0=0.1, d2=0.4, d4=0.321, misprinted_e51=False):
    """(A.4)-(A.6) transcribed (J = (J1 .. J6) by back substitution)."""
    px, py, pz = p
    r, psi, rho2 = np.hypot(px, py), np.arctan2(px, py), p @ p
    l2 = d2 ** 2 + d4 ** 2 - a0 ** 2
    al = -(d2 / a0) ** 2
    be = (rho2 - l2) * d2 / (d4 * a0 ** 2)
    c = np.cos(q)
    s = np.sin(q)
    c0, c1, c2, c3, c4, c5, c6 = c
    s0, s1, s2, s3, s4, s5, s6 = s
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = R
    E = np.zeros((6, 6))
    E[0, 2] = -2 * d4 * d2 * s3
    E[1, 1] = -2 * c2 * s2 * s3 ** 2
    E[1, 2] = -2 * al * c3 * s3 - be * s3 - 2 * c3 * s3 * s2 ** 2
    E[2, 0] = -d2 * s1 - d4 * (c3 * s1 + c2 * c1 * s3)
    E[2, 1] = d4 * s3 * s2 * s1
    E[2, 2] = -d4 * (c1 * s3 + c3 * c2 * s1)
    E[3, 0] = (r13 * (c2 * c0 * s3 * s1 - c3 * c1 * c0) + r23 * (c2 * s3 * s1 * s0 - c3 * c1 * s0)
               + r33 * (c3 * s1 + c2 * c1 * s3))
    E[3, 1] = (r13 * (c2 * s3 * s0 + c1 * c0 * s3 * s2) - r23 * (c2 * c0 * s3 - c1 * s3 * s2 * s0)
               - r33 * s3 * s2 * s1)
    E[3, 2] = (r13 * (c3 * s2 * s0 - c3 * c2 * c1 * c0 + c0 * s3 * s1)
               - r23 * (c3 * c0 * s2 + c3 * c2 * c1 * s0 - s3 * s1 * s0)
               + r33 * (c1 * s3 + c3 * c2 * s1))
    E[3, 4] = -s5
    if misprinted_e51:
        E[4, 0] = -r13 * c0 * s2 * s1 + r23 * s2 * s1 * s0 - r33 * c1 * s2
    else:
        E[4, 0] = -r13 * c0 * s2 * s1 - r23 * s2 * s1 * s0 - r33 * c1 * s2
    E[4, 1] = -r13 * (s2 * s0 - c2 * c1 * c0) + r23 * (c0 * s2 + c2 * c1 * s0) - r33 * c2 * s1
    E[4, 3] = c4 * s5
    E[4, 4] = c5 * s4
    E[5, 0] = (r11 * (-c2 * c0 * s3 * s1 + c3 * c1 * c0) + r21 * (-c2 * s3 * s1 * s0 + c3 * c1 * s0)
               - r31 * (c3 * s1 + c2 * c1 * s3))
    E[5, 1] = (-r11 * (c2 * s3 * s0 + c1 * c0 * s3 * s2) + r21 * (c2 * c0 * s3 - c1 * s3 * s2 * s0)
               + r31 * s3 * s2 * s1)
    E[5, 2] = (r11 * (-c3 * s2 * s0 + c3 * c2 * c1 * c0 - c0 * s3 * s1)
               + r21 * (c3 * c0 * s2 + c3 * c2 * c1 * s0 - s3 * s1 * s0)
               - r31 * (c1 * s3 + c3 * c2 * s1))
    E[5, 4] = c6 * c5
    E[5, 5] = -s6 * s5
    F = np.zeros(6)
    F[0] = 2 * a0 * r * np.cos(q[0] + psi)
    F[3] = (r13 * (c0 * s3 * s2 + c2 * c1 * s3 * s0 + c3 * s1 * s0)
            + r23 * (s3 * s2 * s0 - c2 * c1 * c0 * s3 - c3 * c0 * s1))
    F[4] = r13 * (c2 * c0 - c1 * s2 * s0) + r23 * (c2 * s0 + c1 * c0 * s2)
    F[5] = (-r11 * (c0 * s3 * s2 + c2 * c1 * s3 * s0 + c3 * s1 * s0)
            + r21 * (-s3 * s2 * s0 + c2 * c1 * c0 * s3 + c3 * c0 * s1))
    J3 = -F[0] / E[0, 2]
    J2 = -E[1, 2] * J3 / E[1, 1]
    J1 = -(E[2, 1] * J2 + E[2, 2] * J3) / E[2, 0]
    J5 = -(F[3] + E[3, 0] * J1 + E[3, 1] * J2 + E[3, 2] * J3) / E[3, 4]
    J4 = -(F[4] + E[4, 0] * J1 + E[4, 1] * J2 + E[4, 4] * J5) / E[4, 3]
    J6 = -(F[5] + E[5, 0] * J1 + E[5, 1] * J2 + E[5, 2] * J3 + E[5, 4] * J5) / E[5, 5]
    return np.array([1.0, J1, J2, J3, J4, J5, J6])


def _fd_jacobian(T, q, chain, h=1e-6):
    out = []
    for sgn in (1, -1):
        qs, valid = pr2.ik(T, q[0] + sgn * h, chain=chain)
        qn, _, _ = pr2.nearest_branch(qs, valid, q, chain=chain)
        out.append(np.asarray(qn))
    return _wrap(out[0] - out[1]) / (2 * h)


def test_redundancy_jacobian_autodiff_hand_and_fd(magiks, target):
    qs, valid = pr2.ik(target, D(-59.77), chain=magiks)
    q = np.asarray(qs)[np.asarray(valid)][0]
    J = np.asarray(pr2.redundancy_jacobian(target, q, chain=magiks))
    Jh = _hand_jacobian(target[:3, :3], target[:3, 3], q)
    Jfd = _fd_jacobian(target, q, magiks)
    assert np.abs(J - Jh).max() < 1e-10
    assert np.abs(J - Jfd).max() < 1e-6
    published = np.array([1.000, 0.027, -1.307, -0.006, 1.599, -0.604, -1.415])
    assert np.abs(J - published).max() < 1.5e-3
    assert abs(J[4] - 1.6001) < 5e-4           # the exact J4 (1.599 follows the misprint)
    Jmis = _hand_jacobian(target[:3, :3], target[:3, 3], q, misprinted_e51=True)
    assert round(float(Jmis[4]), 3) == 1.599 and round(float(J[4]), 3) == 1.600  # e51 misprint
    # random in-limit solutions
    arm_q = magiks.random_q(5, seed=5)
    Tw = np.asarray(pr2.fk_wrist(arm_q, chain=magiks))
    Jr = np.asarray(pr2.redundancy_jacobian(Tw, arm_q, chain=magiks))
    for i in range(5):
        assert np.abs(Jr[i] - _hand_jacobian(Tw[i, :3, :3], Tw[i, :3, 3], arm_q[i])).max() < 1e-8
        assert np.allclose(Jr[i], _fd_jacobian(Tw[i], arm_q[i], magiks), rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def table65(magiks, target):
    return pr2.orr(target, D(-59.78), chain=magiks)


def test_orr_reproduces_table_6_5(table65):
    r = table65
    assert int(r.iterations) == 3 and int(r.status) == pr2.ORRStatus.CONVERGED
    phi = np.rad2deg(np.asarray(r.history.phi[:4]))
    g = np.asarray(r.history.g[:4])
    assert np.abs(phi[1:] - [-31.52, -34.27, -33.93]).max() < 0.05
    assert np.abs(g[1:] - [0.04281, 0.04155, 0.04154]).max() < 1e-4
    assert abs(g[0] - 0.11717) < 1e-4
    # row 1: the printed theta0 -31.2 is a typo (theta0 = phi = -31.5)
    published_q = D([[-59.8, 110.0, -1.3, 81.0, -24.1, 73.0, 87.2],
                     [-31.5, 122.5, -40.1, 78.6, 28.7, 74.5, 41.6],
                     [-34.3, 120.1, -35.9, 79.0, 23.1, 72.5, 46.1],
                     [-33.9, 120.4, -36.4, 79.0, 23.8, 72.7, 45.6]])
    assert np.rad2deg(np.abs(np.asarray(r.history.q[:4]) - published_q)).max() < 0.11
    assert np.all(np.isnan(np.asarray(r.history.g[4:])))


def test_orr_steps_respect_position_and_speed_limits(magiks, target, table65):
    lo, hi = magiks.lower, magiks.upper
    ms = 0.15
    r = pr2.orr(target, D(-59.78), chain=magiks, max_speed=ms, dt=1.0, max_iters=20)
    for res, speed in ((table65, np.inf), (r, ms)):
        n = int(res.iterations)
        q = np.asarray(res.history.q[:n + 1])
        g = np.asarray(res.history.g[:n + 1])
        assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
        assert np.all(np.abs(_wrap(np.diff(q, axis=0))) <= speed * (1 + 1e-8))
        assert np.all(np.diff(g) < 0)
        Tq = np.asarray(pr2.fk_wrist(q, chain=magiks))
        assert np.abs(Tq - target).max() < 1e-9
    assert int(r.iterations) > 3 and float(r.g) < 0.0416   # slower, same basin
    assert abs(np.rad2deg(float(r.phi)) - (-33.99)) < 0.5


def test_free_base_orr_consistent(arm):
    fb_chain = jaxik.load_robot("pr2_right_arm_free_base")
    Rd = np.array([[0.3683, 0.9151, 0.1634], [0.9208, -0.3833, 0.0709],
                   [0.1276, 0.1243, -0.9839]])
    u, _, vt = np.linalg.svd(Rd)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = u @ vt, [9.0869, 8.6609, 0.5734]
    q_star = D([-32.5, 122.5, -68.4, 65.8, -145.8, 67.5, -151.4])
    phi0 = pr2.free_base_start(T, q_star, D(-45.0), chain=arm)
    r = pr2.orr(T, phi0, chain=arm, mode="free", max_iters=8)
    n = int(r.iterations)
    assert n >= 3
    g = np.asarray(r.history.g[:n + 1])
    assert np.all(np.diff(g) < 0) and g[-1] < 0.5 * g[0]
    Tf = np.asarray(jaxik.fk(fb_chain, np.asarray(r.history.q[:n + 1])))
    assert np.abs(Tf - T).max() < 1e-9                       # every iterate keeps the pose
    lo, hi = np.asarray(fb_chain.lower), np.asarray(fb_chain.upper)
    qh = np.asarray(r.history.q[:n + 1])
    lim = np.asarray(fb_chain.limited)
    assert np.all((qh >= lo - 1e-9) | ~lim) and np.all((qh <= hi + 1e-9) | ~lim)
    # J (implicit differentiation of A.9, what the descent uses) against central differences
    # of the closed form on the final branch
    from jaxik.analytic.free_base import free_base_jacobian, free_base_joints
    P = pr2.arm_params(arm)
    Tw = T @ np.linalg.inv(np.asarray(arm.tools[0]))
    Rw, pw, fb = jnp.asarray(Tw[:3, :3]), jnp.asarray(Tw[:3, 3]), pr2.FreeBase()
    phi, qf = jnp.asarray(r.phi), np.asarray(r.q)
    allq = jax.jit(jax.vmap(lambda ph: jax.vmap(
        lambda b: free_base_joints(ph, Rw, pw, b, P, fb)[0])(jnp.arange(8))))
    h = 1e-6
    rows = np.asarray(allq(jnp.concatenate([phi[None], phi + h * jnp.eye(5), phi - h * jnp.eye(5)])))
    b = int(np.argmin(np.abs(_wrap(rows[0] - qf)).max(-1)))
    assert np.abs(_wrap(rows[0, b] - qf)).max() < 1e-12
    Jfd = (rows[1:6, b] - rows[6:, b]).T / (2 * h)
    J = np.asarray(jax.jit(lambda: free_base_jacobian(phi, jnp.asarray(qf), Rw, pw, P, fb))())
    assert J.shape == (11, 5) and np.allclose(J, Jfd, rtol=1e-5, atol=1e-6)


def test_analytic_starts_are_exact_solutions(arm):
    q = arm.random_q(6, seed=21)
    T = np.asarray(jaxik.fk(arm, q))
    s = np.asarray(analytic_starts(arm, jnp.asarray(T), 3, jnp.float64))
    assert s.shape == (6, 3, 7)
    err = np.abs(np.asarray(jaxik.fk(arm, s)) - T[:, None]).max((-2, -1))
    q0 = arm.lower + 0.3 * (arm.upper - arm.lower)
    # each start is an exact in-range solution, or (fewer found on the grid) the default q0
    fill = np.all(np.abs(s - q0) < 1e-12, -1)
    assert np.all((err < 1e-9) | fill) and np.all(err[:, 0] < 1e-9)
    assert np.all((s >= arm.lower - 1e-9) & (s <= arm.upper + 1e-9))
    _, valid = pr2.ik(T, np.asarray(s[..., 0]).T, chain=arm, frame="gripper")
    assert np.asarray(valid).any(-1).T[~fill].all()
    with pytest.raises(ValueError, match="chain"):
        analytic_starts(jaxik.load_robot("puma"), jnp.asarray(T), 3, jnp.float64)


def test_seeds_analytic_solves_pr2_targets(arm):
    q = arm.random_q(8, seed=31)
    T = np.asarray(jaxik.fk(arm, q))
    res = jaxik.solve(arm, T, seeds="analytic:2")
    assert np.all(np.asarray(res.success))
    Tq = np.asarray(jaxik.fk(arm, np.asarray(res.q)))
    assert np.abs(Tq - T).max() < 1e-6
    # the closed-form starts are solutions already: no iteration needed
    assert np.all(np.asarray(res.iterations) <= 1)


def test_bad_input_names_the_argument(arm, target):
    with pytest.raises(ValueError, match="T"):
        pr2.ik(np.eye(3), 0.0)
    bad = target.copy()
    bad[0, 0] += 0.1
    with pytest.raises(ValueError, match="T"):
        pr2.ik(bad, 0.0)
    with pytest.raises(ValueError, match="chain"):
        pr2.ik(target, 0.0, chain=jaxik.load_robot("puma"))
    with pytest.raises(ValueError, match="chain"):
        pr2.permission_set(target, chain=jaxik.load_robot("pa10"))
    with pytest.raises(ValueError, match="phi"):
        pr2.ik(np.stack([target] * 3), np.zeros(2))
    with pytest.raises(ValueError, match="frame"):
        pr2.ik(target, 0.0, frame="tool")
    with pytest.raises(ValueError, match="mode"):
        pr2.orr(target, 0.0, mode="mobile")
    with pytest.raises(ValueError, match="phi0"):
        pr2.orr(target, np.zeros(3), mode="free")


def test_ik_under_jit_and_batch_shapes(arm, target):
    f = jax.jit(lambda T, ph: pr2.ik(T, ph, chain=arm))
    q1, v1 = f(target, D(-28.0))
    q2, v2 = pr2.ik(np.broadcast_to(target, (2, 3, 4, 4)), np.full((2, 3), D(-28.0)), chain=arm)
    assert q2.shape == (2, 3, 8, 7) and v2.shape == (2, 3, 8)
    assert np.array_equal(np.asarray(v1), np.asarray(v2[1, 2]))
    assert np.abs(np.asarray(q1) - np.asarray(q2[1, 2])).max() < 1e-12
