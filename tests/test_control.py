"""jaxik.control: kinematic control (thesis 3.4), trajectory projection and generation.

Compiled programs are shared: every PR2 ``track`` call of one trajectory uses the same sample
count (839, the S-figure's), the same config structure (explicit gain) and relative mode, so
they compile once; the batch, second-order, gradient and generation tests add one compile each.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
import reference
from jaxik import control
from jaxik.control import api as control_api
from jaxik.control import arguments as control_args
from jaxik.control import spline
from jaxik.robots import posture

S = 839


@pytest.fixture(scope="module")
def arm():
    return jaxik.load_robot("pr2_left_arm")


@pytest.fixture(scope="module")
def small():
    """A 3-joint spatial elbow arm: small compiled programs for the batch, second-order and
    gradient tests (position metric DiCaCo, square Jacobian away from singularities)."""
    rows = [dict(theta=0, alpha=90, a=0.0, d=0.3, lower=-170, upper=170),
            dict(theta=0, alpha=0, a=0.4, d=0.0, lower=-170, upper=170),
            dict(theta=0, alpha=0, a=0.3, d=0.0, lower=-170, upper=170)]
    return jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg", length_unit="m",
                               name="elbow3")


Q_SMALL = np.array([0.3, 0.6, -1.2])


@pytest.fixture(scope="module")
def sfig():
    return control.s_figure_path(S)


def _cfg(dt, **kw):
    return control.ControlConfig(gain=kw.pop("gain", 1.0 / dt), **kw)


def _offset(p, rotvec=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3] = np.asarray(jaxik.rotations.exp(jnp.asarray(rotvec, float)))
    T[:3, 3] = p
    return T


def _path(fn, n=S):
    return np.stack([fn(k) for k in range(n)])


def _resid_norm(arm, q, Y, metric="DiCaCo+AxInPr(ijk)"):
    e = np.asarray(jaxik.metrics.residual(metric, arm, q, Y))
    return np.linalg.norm(e, axis=-1)


def _targets(arm, q0, P):
    """Relative ('base') targets rebuilt in numpy: p0 + p_k, R_k R0."""
    T0 = np.asarray(jaxik.fk(arm, q0))
    Y = np.broadcast_to(np.eye(4), P.shape).copy()
    Y[:, :3, :3] = P[:, :3, :3] @ T0[:3, :3]
    Y[:, :3, 3] = P[:, :3, 3] + T0[:3, 3]
    return Y


# ---------------------------------------------------------------------- postures
def test_postures_reproduce_printed_wrist_poses(arm):
    """FK of the converted postures gives the thesis's printed wrist centres (6.3/6.4) and
    quaternions; the right arm is the mirror image (y, and the quaternion's x and z, negated)."""
    d7 = 0.168
    printed = {"writing": ((0.6223, 0.0443, -0.2203), (0.567, 0.008, 0.620, -0.541)),
               "praying": ((0.812, 0.000, 0.065), (0.876, -0.001, 0.482, -0.001))}
    right = jaxik.load_robot("pr2_right_arm")
    for name, (p, quat) in printed.items():
        q = posture("pr2_left_arm", name)
        lo, hi = np.asarray(arm.lower), np.asarray(arm.upper)
        lim = np.asarray(arm.limited)
        assert np.all(~lim | ((q >= lo) & (q <= hi))), name
        T = np.asarray(jaxik.fk(arm, q))
        wrist = T[:3, 3] - T[:3, :3] @ [0, 0, d7]
        np.testing.assert_allclose(wrist, p, atol=1.5e-3)
        qw = np.asarray(jaxik.rotations.quat_from_matrix(jnp.asarray(T[:3, :3])))
        qw = qw if qw[0] >= 0 else -qw
        np.testing.assert_allclose(qw, quat, atol=2e-3)
        Tr = np.asarray(jaxik.fk(right, posture("pr2_right_arm", name)))
        Mx = np.diag([1.0, -1.0, 1.0])
        np.testing.assert_allclose(Tr[:3, 3], Mx @ T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(Tr[:3, :3], Mx @ T[:3, :3] @ Mx, atol=1e-12)
    with pytest.raises(ValueError, match="name"):
        posture("pr2_left_arm", "dancing")
    with pytest.raises(ValueError, match="robot"):
        posture("panda", "writing")


# ---------------------------------------------------------------------- spline
def test_spline_matches_dense_solve_and_bounds():
    rng = np.random.default_rng(0)
    n, h = 12, 0.1
    q = rng.normal(size=(n, 2))
    v0, vN = rng.normal(size=2), rng.normal(size=2)
    M = np.asarray(spline.moments(jnp.asarray(q), h, v0, vN))
    A = np.diag(np.full(n, 4.0)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
    A[0, 0] = A[-1, -1] = 2.0
    d = np.zeros((n, 2))
    d[1:-1] = 6 * (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2
    d[0] = 6 / h * ((q[1] - q[0]) / h - v0)
    d[-1] = 6 / h * (vN - (q[-1] - q[-2]) / h)
    np.testing.assert_allclose(M, np.linalg.solve(A, d), rtol=1e-10, atol=1e-9)
    t = np.linspace(0, (n - 1) * h, (n - 1) * 200 + 1)
    val, vel, acc = (np.asarray(x) for x in spline.evaluate(jnp.asarray(q), M, h, t))
    np.testing.assert_allclose(val[::200], q, atol=1e-12)          # interpolates
    np.testing.assert_allclose(vel[0], v0, atol=1e-10)
    np.testing.assert_allclose(vel[-1], vN, atol=1e-10)
    np.testing.assert_allclose(np.gradient(val, t, axis=0)[5:-5], vel[5:-5], atol=2e-3)
    vmax = np.asarray(spline.max_speed(jnp.asarray(q), M, h))
    assert np.all(vmax >= np.abs(vel).max(0) - 1e-12)
    assert np.all(vmax <= np.abs(vel).max(0) * (1 + 1e-4) + 1e-9)        # exact maximum
    np.testing.assert_allclose(np.asarray(spline.max_acceleration(M)), np.abs(acc).max(0),
                               rtol=1e-12)


# ---------------------------------------------------------------------- Jacobians (3.65)
def test_e_equals_y_minus_x_gives_identity_task_jacobian(arm):
    """For e = y - x (position): J_t = I and J_e = -J_A (eq. 3.63-3.65)."""
    metric = jaxik.metrics.Weighted(jaxik.metrics.get("DiCaCo"), -np.eye(3))
    q = posture(arm, "praying") + 0.1
    Ta = np.asarray(jaxik.fk(arm, q))
    Tt = Ta.copy()
    Tt[:3, 3] += [0.01, -0.02, 0.03]
    Jt = np.asarray(jaxik.metrics.task_jacobian(metric, Ta, Tt))
    np.testing.assert_allclose(Jt[:, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Jt[:, 3:], 0.0, atol=1e-12)
    Je = np.asarray(jaxik.metrics.error_jacobian(metric, arm, q, Tt))
    JA = np.asarray(jaxik.jacobian(arm, q))[:3]
    np.testing.assert_allclose(Je, -JA, atol=1e-12)
    e = np.asarray(jaxik.metrics.residual(metric, arm, q, Tt))
    np.testing.assert_allclose(e, Tt[:3, 3] - Ta[:3, 3], atol=1e-15)


# ---------------------------------------------------------------------- first order
def test_first_order_error_decays_exponentially(arm, sfig):
    """Constant nearby target: |e(t)| = |e0| exp(-k t) (eq. 3.54) within a few percent."""
    _, dt = sfig
    q0 = arm.midrange()
    k = 1.0
    C = _offset([0.01, -0.008, 0.006], [0.02, -0.01, 0.015])
    P = np.broadcast_to(C, (S, 4, 4))
    tr = control.track(arm, P, q0, dt=dt, relative=True, config=_cfg(dt, gain=k))
    Y = _targets(arm, q0, P)
    en = _resid_norm(arm, np.asarray(tr.q), Y)
    t = np.asarray(tr.t)
    sel = t <= 4.0
    ratio = en[sel] / (en[0] * np.exp(-k * t[sel]))
    assert np.all(np.abs(ratio - 1) < 0.03), ratio.min()
    assert not np.any(np.asarray(tr.locked))


def test_feed_forward_term(arm, sfig):
    """Constant-velocity target: the steady error is O(dt) with the J_t ydot term and
    |ydot| / k without it (eq. 3.59)."""
    _, dt = sfig
    q0 = arm.midrange()
    v, k = np.array([-0.03, 0.01, -0.02]), 2.0
    P = _path(lambda i: _offset(v * i * dt))
    cfg = _cfg(dt, gain=k)
    with_ff = control.track(arm, P, q0, dt=dt, relative=True, config=cfg)
    without = control.track(arm, P, q0, dt=dt, relative=True, config=cfg.replace(feedforward=0.0))
    t = np.asarray(with_ff.t)
    late = (t > 3.5) & (t < 6.0)
    speed = np.linalg.norm(v)
    np.testing.assert_allclose(np.asarray(without.pos_err)[late], speed / k, rtol=0.03)
    assert np.asarray(with_ff.pos_err)[late].max() < 0.01 * speed / k
    assert np.asarray(with_ff.pos_err).max() < speed * dt


def test_s_figure(arm, sfig):
    """The S-figure of 6.3 (839 samples, a = b = 5 cm, relative, constant orientation) from the
    'writing' posture: every sample within 10 mm / 1 deg (reached: < 1e-5 m, < 5e-3 rad),
    joints within limits, every step within qdot_max dt."""
    P, dt = sfig
    q0 = posture(arm, "writing")
    tr = control.track(arm, P, q0, dt=dt, relative=True, qdot_max=1.0, config=_cfg(dt))
    assert tr.q.shape == (S, 7) and bool(tr.success) and int(tr.status) == 0
    pe, re = np.asarray(tr.pos_err), np.asarray(tr.rot_err)
    assert pe.max() < 1e-5 and re.max() < 5e-3
    assert pe.max() <= 0.01 and re.max() <= math.radians(1)
    # independent recheck of the errors by FK
    Y = _targets(arm, q0, P)
    T = np.asarray(jaxik.fk(arm, np.asarray(tr.q)))
    np.testing.assert_allclose(np.linalg.norm(T[:, :3, 3] - Y[:, :3, 3], axis=-1), pe, atol=1e-12)
    q = np.asarray(tr.q)
    lim = np.asarray(arm.limited)
    assert np.all(~lim | ((q >= np.asarray(arm.lower)) & (q <= np.asarray(arm.upper))))
    assert np.abs(np.diff(q, axis=0)).max() <= 1.0 * dt * (1 + 1e-12)
    # the figure is drawn: the end-effector covers the 10 cm x 20 cm S
    span = T[:, :3, 3].max(0) - T[:, :3, 3].min(0)
    np.testing.assert_allclose(span[1:], [0.1, 0.2], atol=2e-3)
    # With k = 1/dt and the exact feed-forward of the path's position, each step solves the
    # position rows J_p dq = p_target(k+1) - p(q_k) exactly (JPI, no step scaled here), so the
    # position error of sample k+1 is the second-order remainder of that step,
    # |p(q_k + dq) - p(q_k) - J_p(q_k) dq|. Its size (~1e-6 m) depends on the null-space path,
    # which rounding steers on this 7-joint arm (max 9.0e-7 m at XLA's optimisation level 3,
    # 1.2e-6 m at level 0); the identity does not. Checked with the plain-numpy DH FK and a
    # central-difference Jacobian.
    def p_ref(x):
        return reference.dh_fk("pr2_left_arm", x)[:3, 3]

    h = 1e-5
    remainder = np.empty(S - 1)
    for k in range(S - 1):
        Jp = np.stack([(p_ref(q[k] + h * e) - p_ref(q[k] - h * e)) / (2 * h)
                       for e in np.eye(7)], 1)
        dq = q[k + 1] - q[k]
        remainder[k] = np.linalg.norm(p_ref(q[k + 1]) - p_ref(q[k]) - Jp @ dq)
    assert pe[0] == 0.0
    np.testing.assert_allclose(pe[1:], remainder, rtol=1e-6, atol=1e-12)
    assert remainder.max() < 2e-6


def test_reported_rates_respect_qdot_max(arm, sfig):
    """The S-figure at qdot_max = 0.25 rad/s, where the limit binds: the reported joint
    speeds are the rates the law applied, (q[k+1] - q[k]) / dt, all within the limit (a cubic
    spline through these samples reaches 0.29 rad/s), zero at the last sample, and qddot is
    their change; sample() moves on straight lines at those rates."""
    P, dt = sfig
    q0 = posture(arm, "writing")
    tr = control.track(arm, P, q0, dt=dt, relative=True, qdot_max=0.25, config=_cfg(dt))
    q, qd, qdd = (np.asarray(x) for x in (tr.q, tr.qdot, tr.qddot))
    assert np.abs(qd).max() <= 0.25 and np.asarray(tr.max_speed).max() <= 0.25
    np.testing.assert_allclose(np.asarray(tr.max_speed).max(), 0.25, rtol=1e-12)  # binds
    np.testing.assert_allclose(qd[:-1], np.diff(q, axis=0) / dt, rtol=1e-12, atol=1e-15)
    assert np.all(qd[-1] == 0.0)
    np.testing.assert_allclose(qdd, np.diff(np.vstack([np.zeros((1, 7)), qd]), axis=0) / dt,
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(tr.max_acceleration), np.abs(qdd).max(0), rtol=1e-15)
    k = 300
    val, vel, _ = (np.asarray(x) for x in tr.sample([(k + 0.25) * dt, (k + 0.5) * dt]))
    np.testing.assert_allclose(val[1], 0.5 * (q[k] + q[k + 1]), atol=1e-12)
    np.testing.assert_allclose(val[0], q[k] + 0.25 * (q[k + 1] - q[k]), atol=1e-12)
    np.testing.assert_array_equal(vel, np.stack([qd[k], qd[k]]))
    df = tr.to_dataframe()
    dots = df[[f"{n}_dot" for n in arm.active_joint_names]].to_numpy()
    assert np.abs(dots).max() <= 0.25


def test_divergence_lock(arm, sfig):
    """A path that leaves the workspace and comes back: no NaN, no jump, the arm holds still
    while the target is out of reach and tracks again when it returns."""
    _, dt = sfig
    q0 = arm.midrange()

    def out(i):
        t = i * dt
        s = np.clip(t / 1.5, 0, 1) - np.clip((t - 3.5) / 1.5, 0, 1)
        return _offset([0.9 * s, 0.3 * s, 0.1 * s])

    P = _path(out)
    tr = control.track(arm, P, q0, dt=dt, relative=True, qdot_max=1.0, config=_cfg(dt))
    q = np.asarray(tr.q)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(np.asarray(tr.pos_err)))
    assert np.abs(np.diff(q, axis=0)).max() <= dt * (1 + 1e-12)
    locked = np.asarray(tr.locked)
    t = np.asarray(tr.t)
    assert locked[(t > 1.5) & (t < 3.5)].any()
    assert int(tr.status) in (int(control.TrajectoryStatus.LOCKED),
                              int(control.TrajectoryStatus.OUT_OF_TOLERANCE))
    assert np.asarray(tr.pos_err)[(t > 1.5) & (t < 3.5)].max() > 0.05   # really out of reach
    assert np.asarray(tr.pos_err)[t > 6.5].max() < 1e-4                  # resumed
    assert not locked[t > 6.5].any()


def test_no_recompile_for_new_paths(arm, sfig):
    P, dt = sfig
    q0 = posture(arm, "writing")
    cfg = _cfg(dt)
    control.track(arm, P, q0, dt=dt, relative=True, qdot_max=1.0, config=cfg)
    n = control_api._track_core._cache_size()
    P2 = P.copy()
    P2[:, :3, 3] *= 0.7
    tr = control.track(arm, P2, q0 - 0.01, dt=dt * 1.01, relative=True, qdot_max=0.9,
                       config=cfg.replace(gain=50.0, damping=0.02))
    assert control_api._track_core._cache_size() == n
    assert np.asarray(tr.pos_err).max() < 0.01


def test_batch_equals_each_alone(small):
    n = 60
    P, dt = control.s_figure_path(n, a=0.03, b=0.03)
    cfg = control.ControlConfig(metric="DiCaCo", gain=1.0 / dt)
    paths = np.stack([P, P, P])
    paths[1, :, :3, 3] *= 0.6
    paths[2, :, :3, 3] = paths[2, :, :3, 3][:, [2, 0, 1]] * 0.5
    qs = np.stack([Q_SMALL, Q_SMALL + 0.05, Q_SMALL - 0.05])
    batch = control.track(small, paths, qs, dt=dt, relative=True, qdot_max=1.0, config=cfg)
    assert batch.q.shape == (3, n, 3) and batch.success.shape == (3,)
    assert np.all(np.asarray(batch.success))
    for i in range(3):
        one = control.track(small, paths[i], qs[i], dt=dt, relative=True, qdot_max=1.0,
                            config=cfg)
        np.testing.assert_allclose(np.asarray(batch.q[i]), np.asarray(one.q), atol=1e-12)
        np.testing.assert_array_equal(np.asarray(batch.locked[i]), np.asarray(one.locked))
    df = batch.to_dataframe()
    assert len(df) == 3 * n and list(df.columns[:3]) == ["trajectory", "t", "joint1"]
    np.testing.assert_allclose(df[df.trajectory == 2]["joint3"].to_numpy(),
                               np.asarray(batch.q[2, :, 2]))


# ---------------------------------------------------------------------- second order
def test_second_order_critically_damped(small):
    """Constant target from rest, K_d = 2 sqrt(K_p): |e(t)| = |e0| (1 + w t) exp(-w t),
    w = sqrt(K_p) (eq. 3.66/3.69), within a few percent."""
    dt, n, Kp = 0.002, 601, 25.0
    C = _offset([0.01, 0.006, -0.008])
    P = np.broadcast_to(C, (n, 4, 4))
    tr = control.track(small, P, Q_SMALL, dt=dt, relative=True, order=2,
                       config=control.ControlConfig(metric="DiCaCo", Kp=Kp))
    Y = _targets(small, Q_SMALL, P)
    en = _resid_norm(small, np.asarray(tr.q), Y, "DiCaCo")
    t = np.asarray(tr.t)
    w = math.sqrt(Kp)
    ref = en[0] * (1 + w * t) * np.exp(-w * t)
    sel = t <= 1.0
    assert np.all(np.abs(en[sel] / ref[sel] - 1) < 0.05)
    assert not np.any(np.asarray(tr.locked))


# ---------------------------------------------------------------------- gradient
def test_grad_of_loss_on_q_wrt_path(small):
    """jax.grad of a loss on Trajectory.q w.r.t. the path matches central finite differences
    (short path, no active limits)."""
    dt, n = 0.02, 6
    q0 = jnp.asarray(Q_SMALL)
    cfg = control.ControlConfig(metric="DiCaCo", gain=20.0)
    w = jnp.linspace(0.5, 1.5, 3)

    def loss(d):
        steps = jnp.arange(n, dtype=d.dtype)[:, None] * d[None, :]
        P = jnp.broadcast_to(jnp.eye(4, dtype=d.dtype), (n, 4, 4)).at[:, :3, 3].set(steps)
        tr = control.track(small, P, q0, dt=dt, relative=True, config=cfg)
        return jnp.sum(w * (tr.q[-1] - q0) ** 2) + jnp.sum(jnp.sin(tr.q[2]))

    d0 = jnp.asarray([0.004, -0.003, 0.002])
    vg = jax.jit(jax.value_and_grad(loss))     # one program for the gradient and the values
    g = np.asarray(vg(d0)[1])
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 1e-3
    eps = 1e-6
    fd = np.array([(vg(d0 + eps * e)[0] - vg(d0 - eps * e)[0]) / (2 * eps)
                   for e in np.eye(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-8)


# ---------------------------------------------------------------------- generation
def test_praying_to_writing_generation(arm):
    """TGS (6.4): praying -> writing pose with qdot_max 1 rad/s, qddot_max 100 rad/s^2: the
    goal is reached; the interpolated trajectory respects both limits at the samples and at
    the midpoints; the duration is at least the largest joint displacement / qdot_max (the
    printed writing configuration would need >= 2.467 s, the wrist roll)."""
    q_pray, q_write = posture(arm, "praying"), posture(arm, "writing")
    T_goal = np.asarray(jaxik.fk(arm, q_write))
    g = control.generate(arm, T_goal, q_pray, dt=0.01, qdot_max=1.0, qddot_max=100.0,
                         n_samples=401)
    assert bool(g.success) and int(g.status) == 0
    k = int(g.steps)
    assert 0 < k < 400
    assert float(g.pos_err[k]) <= 1e-4 and float(g.rot_err[k]) <= 1e-3
    T_end = np.asarray(jaxik.fk(arm, np.asarray(g.q[k])))
    assert np.linalg.norm(T_end[:3, 3] - T_goal[:3, 3]) <= 1e-4
    t = np.asarray(g.t)
    times = np.sort(np.concatenate([t, 0.5 * (t[1:] + t[:-1])]))
    _, qd, qdd = (np.asarray(x) for x in g.sample(times))
    assert np.abs(qd).max() <= 1.0 + 1e-9
    assert np.abs(qdd).max() <= 100.0 * (1 + 1e-9)
    assert np.abs(np.asarray(g.qdot)).max() <= 1.0 and np.asarray(g.max_speed).max() <= 1.0
    np.testing.assert_allclose(np.asarray(g.max_speed).max(), np.abs(qd).max(), rtol=0.02)
    q = np.asarray(g.q)
    lim = np.asarray(arm.limited)
    assert np.all(~lim | ((q >= np.asarray(arm.lower)) & (q <= np.asarray(arm.upper))))
    bound = np.abs(q[k] - q_pray).max() / 1.0
    assert float(g.duration) >= bound
    wrist_roll = abs(q_write[6] - q_pray[6])
    np.testing.assert_allclose(wrist_roll, 2.467, atol=2e-3)
    if np.abs(q[k] - q_write).max() < 1e-3:
        assert float(g.duration) >= 2.467
    df = g.to_dataframe(until_reached=True)
    assert len(df) == k + 1 and df["t"].iloc[-1] == pytest.approx(float(g.duration))


def test_bad_inputs(arm):
    q0 = posture(arm, "praying")
    P = np.broadcast_to(np.eye(4), (5, 4, 4))
    with pytest.raises(ValueError, match="poses"):
        control.track(arm, np.eye(4), q0, dt=0.01)
    with pytest.raises(ValueError, match="dt"):
        control.track(arm, P, q0, dt=-0.01)
    with pytest.raises(ValueError, match="q0"):
        control.track(arm, P, q0[:3], dt=0.01)
    with pytest.raises(ValueError, match="qdot_max"):
        control.track(arm, P, q0, dt=0.01, qdot_max=0.0)
    with pytest.raises(ValueError, match="relative"):
        control.track(arm, P, q0, dt=0.01, relative="sideways")
    with pytest.raises(ValueError, match="inverse"):
        control.ControlConfig(inverse="magic")
    bad = P.copy()
    bad[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match="poses"):
        control.track(arm, bad, q0, dt=0.01)
    with pytest.raises(ValueError, match="qddot_max"):
        control.generate(arm, np.eye(4), q0, dt=0.01, qdot_max=1.0, qddot_max=None)


def test_poses_and_start_are_checked_as_solve_checks_targets(arm):
    """Reflected (det -1) or scaled (x3) samples are refused like jaxik.solve's targets, with
    the argument and the sample index; a start 10 rad outside the joint limits is refused;
    one within Q0_LIMIT_TOL of a limit is moved onto it; a rotation written with 6 decimals
    is accepted."""
    q0 = posture(arm, "praying")
    P = np.broadcast_to(np.eye(4), (5, 4, 4)).copy()
    for k, factor in ((3, np.diag([-1.0, 1.0, 1.0])), (2, 3.0 * np.eye(3))):
        bad = P.copy()
        bad[k, :3, :3] = factor
        with pytest.raises(ValueError, match=rf"poses must hold homogeneous transforms.*"
                                             rf"index \({k},\)"):
            control.track(arm, bad, q0, dt=0.01)
        with pytest.raises(ValueError, match=r"T_target must hold homogeneous"):
            control.generate(arm, bad[k], q0, dt=0.01, qdot_max=1.0, qddot_max=10.0)
    with pytest.raises(ValueError, match=r"poses must hold.*index \(1, 3\)"):  # a batch
        bad = np.stack([P, P])
        bad[1, 3, :3, :3] *= 3
        control.track(arm, bad, q0, dt=0.01)
    far = q0.copy()
    far[0] = arm.upper[0] + 10.0
    with pytest.raises(ValueError, match=r"q0 is outside the joint limits.*'shoulder_pan' "
                                         r"\(index 0\)"):
        control.track(arm, P, far, dt=0.01)
    with pytest.raises(ValueError, match=r"q0 is outside the joint limits.*start \(1,\)"):
        control.generate(arm, np.eye(4), np.stack([q0, far]), dt=0.01, qdot_max=1.0,
                         qddot_max=10.0)
    near = q0.copy()
    near[3] = arm.lower[3] - 0.5 * control_api.Q0_LIMIT_TOL
    fixed = np.asarray(control_api.check_start(arm, near))
    assert fixed[3] == arm.lower[3] and np.array_equal(np.delete(fixed, 3), np.delete(near, 3))
    np.testing.assert_array_equal(np.asarray(control_api.check_start(arm, q0)), q0)
    six = np.round(np.asarray(jaxik.fk(arm, q0)), 6)  # |R^T R - I| ~ 1e-6: still a pose
    assert control_args.check_poses(np.stack([six, six]), "poses").shape == (2, 4, 4)
    bad = P.copy()
    bad[2, :3, :3] *= 3
    with pytest.raises(ValueError, match=r"index \(2,\)"):   # the path relative to the start
        control.track(arm, bad, q0, dt=0.01, relative="tool")


# ---------------------------------------------------------------------- CLI
def test_cli_track_round_trip(arm, sfig, tmp_path, capsys):
    """``jaxik track`` on the S-figure written as a CSV file gives the library's joints."""
    import pandas as pd

    from jaxik.cli import main

    P, dt = sfig
    path = tmp_path / "path.csv"
    np.savetxt(path, P.reshape(len(P), 16), delimiter=",", fmt="%.17g")
    out = tmp_path / "joints.csv"
    rc = main(["track", "--robot", "pr2_left_arm", "--poses", str(path), "--dt", repr(dt),
               "--relative", "base", "--q0", "writing", "--qdot-max", "0.25",
               "--gain", repr(1.0 / dt), "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "1/1 succeeded" in printed and "max speed 0.25 rad/s" in printed
    df = pd.read_csv(out)
    ref = control.track(arm, P, posture(arm, "writing"), dt=dt, relative=True, qdot_max=0.25,
                        config=_cfg(dt))
    names = list(arm.active_joint_names)
    assert len(df) == S and list(df.columns[:8]) == ["t"] + names
    np.testing.assert_allclose(df[names].to_numpy(), np.asarray(ref.q), atol=1e-12)
    np.testing.assert_allclose(df["t"].to_numpy(), np.asarray(ref.t), atol=1e-12)
    # the speeds written are the rates applied, within --qdot-max
    dots = df[[f"{n}_dot" for n in names]].to_numpy()
    assert np.abs(dots).max() <= 0.25
    np.testing.assert_allclose(dots[:-1], np.diff(df[names].to_numpy(), axis=0) / dt,
                               rtol=1e-9, atol=1e-12)
    with pytest.raises(SystemExit, match="--q0 has 2 values") as e:
        main(["track", "--robot", "pr2_left_arm", "--poses", str(path), "--dt", "0.01",
              "--q0", "1 2", "--out", str(out)])
    assert e.value.code == 2
