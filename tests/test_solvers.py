"""Driver-level tests of jaxik.solvers: round trips with stated success rates, a numpy
re-derivation of whole iterations, solved-alone == solved-in-batch, jit / vmap / no
recompile, float32, input validation and failure data.

Success rates are stated for the thesis start configuration q0 = q_l + 0.3 (q_h - q_l),
the thesis criterion (10 mm per coordinate, 1 deg per axis) and MNI 60 on the PA10 of thesis
Table 6.3; they were measured on 500 random targets (seeds below) and the asserted bounds sit
a few points under the measured values.
"""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.memo import trace_counts
from jaxik.chain import Chain
from jaxik import solve, solve_batch
from jaxik.multistart import host as host_runner
from jaxik.solvers import inputs as solver_inputs
from jaxik.solvers import SolverConfig, Status, parse_config

PA10_DH = [(0, 0, 0, 0), (0, -90, 0, 0), (0, 90, 0, 450), (0, -90, 0, 0), (0, 90, 0, 500),
           (0, -90, 0, 0), (0, 90, 0, 80)]
PA10_LIM = [177, 91, 174, 137, 180, 165, 180]


def pa10_chain():
    rows = [dict(theta=t, alpha=a, a=aa, d=d, lower=-l, upper=l)
            for (t, a, aa, d), l in zip(PA10_DH, PA10_LIM)]
    return Chain.from_dh(rows, convention="modified", angle_unit="deg", length_unit="mm",
                         name="pa10_table_6_3")


# ---------------------------------------------------------------------- numpy reference
def np_fk(q):
    """Plain numpy FK of the Table 6.3 PA10 (modified DH, eq. 2.2)."""
    T = np.eye(4)
    for (th, al, a, d), qi in zip(PA10_DH, q):
        al, a, d = np.radians(al), a / 1000.0, d / 1000.0
        ca, sa, ct, st = np.cos(al), np.sin(al), np.cos(qi + np.radians(th)), np.sin(qi + np.radians(th))
        A = np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa],
                      [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1]])
        T = T @ A
    return T


def np_residual(q, Tt):
    """DiCaCo + AxInPr(ijk) in numpy (thesis 5.1.1, 5.2.1.1)."""
    T = np_fk(q)
    return np.concatenate([T[:3, 3] - Tt[:3, 3], np.sum(T[:3, :3] * Tt[:3, :3], axis=0) - 1])


def np_jac(f, x, h=1e-6):
    return np.stack([(f(x + h * ei) - f(x - h * ei)) / (2 * h) for ei in np.eye(len(x))], 1)


@pytest.fixture(scope="module")
def chain():
    return pa10_chain()


@pytest.fixture(scope="module")
def targets(chain):
    q = chain.random_q(1000, seed=7)
    return np.asarray(jaxik.fk(chain, q)), q


# ---------------------------------------------------------------------- configs
def test_parse_thesis_keys():
    c = parse_config("DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60")
    assert (c.method, c.effective_damping, c.joint_limits, c.metric.key) == \
        ("dls", "adaptive", "vjm_trig", "DiCaCo+AxInPr(ijk)")
    assert int(c.max_iters) == 60
    c = parse_config("JPI-GPM*-MNI100")
    assert c.method == "jpi" and c.joint_limits == "gpm" and not c.in_range_required
    assert parse_config("JPI-GPM").in_range_required
    c = parse_config("DLS(CDF)-VJM(LM)-DF0.002-DiCaCo+ReOrVe(CGR)")
    assert (c.effective_damping, c.joint_limits, c.metric.key) == \
        ("constant", "vjm_linear", "DiCaCo+ReOrVe(CGR)")
    assert c.damping_factor == pytest.approx(0.002)
    c = parse_config("HALLEY-NM-STRICT")
    assert c.method == "halley" and c.criterion == "geodesic" and c.pos_tol == 1e-6
    assert parse_config("DLS(MAF)").effective_damping == "manipulability"
    assert parse_config("JPI-GWPI-CHIAVERINI").weighting == "gwpi"
    assert parse_config("JPI-CHIAVERINI").projector == "dls"
    c = SolverConfig(method="pseudo_inverse", joint_limits="VJM(TM)")
    assert c.method == "jpi" and c.joint_limits == "vjm_trig"
    assert "VJM(TM)" in c.name and c.name.startswith("JPI")
    with pytest.raises(ValueError, match="method"):
        SolverConfig(method="magic")
    with pytest.raises(ValueError, match="joint_limits"):
        parse_config(None, joint_limits="sometimes")


def test_invalid_combinations(chain, targets):
    T = targets[0][:2]
    with pytest.raises(ValueError, match="square"):
        solve(chain, T, config="JI")       # 6 residual rows, 7 joints
    with pytest.raises(ValueError, match="does not apply"):
        solve(chain, T, config=SolverConfig(method="jt", damping="adaptive"))
    with pytest.raises(ValueError, match="Jacobian-based"):
        solve(chain, T, config="NEWTON-GPM")


# ---------------------------------------------------------------------- round trips
@pytest.fixture(scope="module")
def default_result(chain, targets):
    return solve(chain, targets[0], config="THESIS")   # DLS(ADF)-VJM(TM)-DiCaCo+AxInPr(ijk)-MNI60


def test_default_round_trip_success_rate(chain, targets, default_result):
    r = default_result
    T = targets[0]
    # measured 90.3 % on these 1000 targets (thesis Test 8 MSPT1, PA10: 95.2 %)
    assert r.success.mean() >= 0.87
    assert r.q.shape == (1000, 7) and r.iterations.shape == (1000,)
    assert np.all(np.isfinite(np.asarray(r.q)))
    # VJM(TM): never out of range, successful or not
    lo, hi = np.asarray(chain.lower), np.asarray(chain.upper)
    assert np.all((np.asarray(r.q) >= lo) & (np.asarray(r.q) <= hi)) and bool(r.in_range.all())
    # success flags and errors agree with an independent numpy evaluation of the pose
    for i in range(0, 1000, 50):
        Ta = np_fk(np.asarray(r.q[i]))
        dp = Ta[:3, 3] - T[i, :3, 3]
        cosang = np.clip(np.sum(Ta[:3, :3] * T[i, :3, :3], axis=0), -1, 1)
        thesis_ok = np.all(np.abs(dp) <= 0.01) and np.all(np.degrees(np.arccos(cosang)) <= 1.0)
        assert bool(r.success[i]) == thesis_ok
        assert float(r.pos_err[i]) == pytest.approx(np.linalg.norm(dp), abs=1e-12)
        ang = np.arccos(np.clip((np.trace(Ta[:3, :3] @ T[i, :3, :3].T) - 1) / 2, -1, 1))
        assert float(r.rot_err[i]) == pytest.approx(ang, abs=1e-6)
    st = np.asarray(r.status)
    assert set(np.unique(st)) <= {Status.SUCCESS, Status.MAX_ITERATIONS}
    assert np.all((st == Status.SUCCESS) == np.asarray(r.success))
    assert np.all(np.asarray(r.iterations)[~np.asarray(r.success)] == 60)


def test_jpi_vjm_trig_round_trip(chain, targets):
    r = solve(chain, targets[0][:250], config="JPI-VJM(TM)-AxInPr(ijk)-MNI60")
    assert r.success.mean() >= 0.86   # measured 89.6 % (thesis Table 6.10: 95.2 %)
    assert bool(r.in_range.all())


def test_gpm_star_and_gpm(chain, targets):
    """GPM* stops when the pose is reached; GPM only counts in-range solutions and keeps
    iterating for them (thesis Tests 2-3)."""
    T = targets[0][:250]
    star = solve(chain, T, config="JPI-GPM*-MNI60")
    # measured 99.6 % reached (thesis JPI-GPM, stop at the pose: 99.3 %); the mid-range
    # projection keeps 78 % in range (thesis 75.2 %)
    assert star.success.mean() >= 0.96
    assert star.in_range.mean() >= 0.7 and star.in_range.mean() < star.success.mean()
    full = solve(chain, T, config="JPI-GPM-MNI60")
    assert bool(np.all(np.asarray(full.in_range)[np.asarray(full.success)]))
    # every GPM* solution that happened to be in range is also a GPM success
    both = np.asarray(star.success & star.in_range)
    assert np.all(np.asarray(full.success)[both])
    assert full.success.mean() > (star.success & star.in_range).mean()
    # measured 76.8 % on these 250 targets (thesis Table 6.10 GPM*: 73.4 %); JPI-GPM wanders on
    # the unsolved ones, so last-bit changes of the arithmetic move a few outcomes
    assert full.success.mean() >= 0.74
    # MNI-limited GPM failures that reached the pose out of range report OUT_OF_RANGE/MAX
    assert set(np.unique(np.asarray(full.status))) <= {0, 1, 2}


def test_strict_criterion_float64(chain, targets):
    r = solve(chain, targets[0][:250], config="DLS(ADF)-NM-STRICT-MNI60")
    ok = np.asarray(r.success)
    assert ok.mean() >= 0.9
    assert np.all(np.asarray(r.pos_err)[ok] <= 1e-6) and np.all(np.asarray(r.rot_err)[ok] <= 1e-6)


# ---------------------------------------------------------------------- one iteration vs numpy
def _iterate(chain, T, key, n, **kw):
    """State after exactly n driver iterations (the result reports the best state visited,
    which need not be the last one)."""
    Tf, q0, cfg, _ = solver_inputs.prepare(chain, T[None], None, key, kw)
    s = host_runner._init_core(chain, cfg, Tf, q0)
    s = host_runner._run_core(chain, cfg, Tf, s, jnp.asarray(n, jnp.int32))
    assert int(s.it[0]) == n
    return np.asarray(s.q[0])


def test_iterations_match_numpy(chain, targets):
    """Two JPI iterations and one DLS(CDF)-VJM(TM) iteration recomputed with numpy FK,
    finite-difference Jacobians and numpy linear algebra (eq. 3.22, 3.27, 3.49-3.50)."""
    T = targets[0][3]
    q0 = solver_inputs.default_q0(chain)
    std = lambda q: (q + np.pi) % (2 * np.pi) - np.pi  # noqa: E731  standard angle (Alg. 1)
    # JPI, no mapping, k = 1: q1 = q0 - J^+ e
    e = np_residual(q0, T)
    J = np_jac(lambda q: np_residual(q, T), q0)
    q1 = std(q0 - np.linalg.pinv(J) @ e)
    e1 = np_residual(q1, T)
    J1 = np_jac(lambda q: np_residual(q, T), q1)
    q2 = std(q1 - np.linalg.pinv(J1) @ e1)
    np.testing.assert_allclose(_iterate(chain, T, "JPI-NM-MNI60", 1), q1, atol=1e-7)
    # (the finite-difference Jacobians' error is amplified by the second pseudo-inverse)
    np.testing.assert_allclose(_iterate(chain, T, "JPI-NM-MNI60", 2), q2, atol=2e-5)
    # DLS with constant damping in the trigonometric virtual space, step size k = 0.7
    lam, k = 0.3, 0.7
    lo, hi = np.radians(-np.array(PA10_LIM)), np.radians(np.array(PA10_LIM))
    al, be = (hi - lo) / 2, (hi + lo) / 2
    th0 = np.arccos((q0 - be) / al)
    f = lambda th: al * np.cos(th) + be  # noqa: E731
    e = np_residual(f(th0), T)
    JA = np_jac(lambda th: np_residual(f(th), T), th0)
    dth = -k * JA.T @ np.linalg.solve(JA @ JA.T + lam ** 2 * np.eye(6), e)
    got = _iterate(chain, T, "DLS(CDF)-VJM(TM)-MNI60", 1, damping_factor=lam, step_size=k)
    np.testing.assert_allclose(got, f(th0 + dth), atol=1e-7)


# ---------------------------------------------------------------------- batching
def test_alone_equals_batch_of_1000(chain, targets, default_result):
    """A target's answer does not depend on its batch: every field of a target solved alone or
    inside a permuted batch of 1000 is bitwise the one of the batch of 1000 (the solver's sums
    run in a fixed order, so XLA's shape-dependent reduction order does not enter)."""
    T = targets[0]
    big = default_result
    for i in [0, 5, 50, 200, 999]:
        one = solve(chain, T[i], config="THESIS")
        assert one.q.shape == (7,)
        for f, a, b in zip(big._fields, one, big):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i], err_msg=f)
    perm = np.random.default_rng(0).permutation(1000)
    pr = solve(chain, T[perm], config="THESIS")
    for f, a, b in zip(big._fields, pr, big):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[perm], err_msg=f)
    # solve_batch (host rounds, compaction, chunks: other compiled programs): the same q and
    # every discrete field bitwise here; the residual norm may differ in its last bit
    sb = solve_batch(chain, T[:304], config="THESIS", chunk_size=128, round_iters=7)
    for f, a, b in zip(big._fields, sb, big):
        if f == "residual_norm":
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[:304], rtol=1e-12, atol=0)
        else:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[:304], err_msg=f)


def test_solve_batch_shapes_progress(chain):
    q = chain.random_q((6, 20), seed=11)
    T = np.asarray(jaxik.fk(chain, q))
    calls = []
    r = solve_batch(chain, T, chunk_size=64, round_iters=10, progress=calls.append)
    assert r.q.shape == (6, 20, 7) and r.success.shape == (6, 20)
    assert calls and calls[-1]["done"] == 120 and calls[-1]["total"] == 120
    assert calls[-1]["solved"] == int(np.sum(r.success))
    with pytest.raises(ValueError, match="round_iters"):
        solve_batch(chain, T, round_iters=0)
    with pytest.raises(ValueError, match="chunk_size"):
        solve_batch(chain, T, chunk_size=0)


# ---------------------------------------------------------------------- jit / vmap / dtypes
def test_jit_vmap_and_no_recompile(chain, targets):
    T = jnp.asarray(targets[0][:8])
    cfg = parse_config("DLS(ADF)-VJM(TM)-MNI60")
    ref = solve(chain, T, config=cfg)
    # no recompile for new targets or new numeric hyperparameters
    before = trace_counts("multistart")
    r2 = solve(chain, T[::-1], config=cfg)
    r3 = solve(chain, T, config=cfg.replace(damping_factor=0.3, damping_gain=3.0,
                                            pos_tol=0.005, rot_tol=0.01, max_iters=40,
                                            step_size=0.9))
    assert trace_counts("multistart") == before
    np.testing.assert_allclose(np.asarray(r2.q), np.asarray(ref.q)[::-1], atol=1e-12)
    assert int(jnp.max(r3.iterations)) <= 40
    # under the caller's jit
    jf = jax.jit(lambda T_: solve(chain, T_, config=cfg))
    rj = jf(T)
    np.testing.assert_allclose(np.asarray(rj.q), np.asarray(ref.q), atol=1e-12)
    # under the caller's vmap over single targets
    rv = jax.vmap(lambda T_: solve(chain, T_, config=cfg))(T)
    np.testing.assert_allclose(np.asarray(rv.q), np.asarray(ref.q), atol=1e-12)
    np.testing.assert_array_equal(np.asarray(rv.iterations), np.asarray(ref.iterations))
    # a hyperparameter can itself be traced, and a NaN target is a per-target failure
    jl = jax.jit(lambda T_, lam: solve(chain, T_, config=cfg.replace(damping_factor=lam)))
    rd = jl(T, 0.4)
    np.testing.assert_allclose(np.asarray(rd.q), np.asarray(ref.q), atol=1e-12)
    rn = jl(T.at[2, 1, 1].set(jnp.nan), 0.4)
    assert not bool(rn.success[2]) and int(rn.status[2]) == Status.INVALID_TARGET
    assert bool(jnp.all(jnp.isfinite(rn.q)))
    keep = [0, 1, 3, 4, 5, 6, 7]
    np.testing.assert_allclose(np.asarray(rn.q)[keep], np.asarray(ref.q)[keep], atol=1e-12)


def test_float32(chain, targets):
    T = jnp.asarray(targets[0][:100], jnp.float32)
    r = solve(chain, T)
    assert r.q.dtype == jnp.float32 and r.pos_err.dtype == jnp.float32
    assert r.success.mean() >= 0.85
    assert bool(jnp.all(jnp.isfinite(r.q)))


# ---------------------------------------------------------------------- inputs and failures
def test_input_validation(chain, targets):
    T = targets[0][:3].copy()
    with pytest.raises(ValueError, match="T_target.*shape"):
        solve(chain, T[:, :3, :])
    bad = T.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="T_target.*NaN"):
        solve(chain, bad)
    skew = T.copy()
    skew[2, :3, :3] *= 1.1
    with pytest.raises(ValueError, match="T_target.*orthonormal"):
        solve(chain, skew)
    with pytest.raises(ValueError, match="q0"):
        solve(chain, T, q0=np.zeros(6))
    with pytest.raises(ValueError, match="q0"):
        solve(chain, T, q0=np.zeros((2, 7)))
    with pytest.raises(TypeError, match="chain"):
        solve("pa10", T)


@pytest.mark.parametrize("key", [None, "JPI-VJM(TM)-AxInPr(ijk)-MNI60"])
def test_unreachable_targets_fail_cleanly(chain, targets, key):
    n = 1000 if key is None else 250      # configs and shapes already compiled above
    T = targets[0][:n].copy()
    T[:6, :3, 3] *= 5.0          # 5x the reach: unreachable
    r = solve(chain, T, config=key)
    assert not bool(r.success[:6].any())
    assert bool(jnp.all(jnp.isfinite(r.q))) and bool(jnp.all(jnp.isfinite(r.pos_err)))
    # the default config's trials end by its stall exit; a thesis key runs its MNI out
    want = Status.STALLED if key is None else Status.MAX_ITERATIONS
    assert np.all(np.asarray(r.status)[:6] == want)
    assert np.all(np.asarray(r.pos_err)[:6] > 0.5)
    lo, hi = np.asarray(chain.lower), np.asarray(chain.upper)
    assert np.all((np.asarray(r.q) >= lo) & (np.asarray(r.q) <= hi))


def test_orthonormalize_host_equals_traced_and_the_polar_factor():
    """The host (numpy) re-orthonormalisation of targets against the traced one and against
    the polar factor U V^T of an SVD (the nearest rotation), on rotations perturbed by up to
    the accepted 1e-4; sanitize_targets gives the same valid flags on both paths."""
    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.standard_normal((40, 3, 3)))[0]
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    R = Q + 3e-5 * rng.uniform(-1, 1, (40, 3, 3))
    host = solver_inputs.orthonormalize(R, xp=np)
    traced = np.asarray(jax.jit(solver_inputs.orthonormalize)(jnp.asarray(R)))
    np.testing.assert_allclose(host, traced, rtol=0, atol=1e-15)
    U, _, Vt = np.linalg.svd(R)
    np.testing.assert_allclose(host, U @ Vt, rtol=0, atol=1e-14)
    np.testing.assert_allclose(host @ np.swapaxes(host, -1, -2), np.broadcast_to(np.eye(3),
                               (40, 3, 3)), rtol=0, atol=1e-15)
    T = np.broadcast_to(np.eye(4), (40, 4, 4)).copy()
    T[:, :3, :3], T[:, :3, 3] = R, rng.standard_normal((40, 3))
    T[5, :3, :3] *= -1.0            # a reflection
    T[7, 0, 0] += 1e-3              # too far from a rotation
    T[9, 2, 3] = np.nan
    hc, hv = solver_inputs.sanitize_targets(T)
    tc, tv = jax.jit(solver_inputs.sanitize_targets)(jnp.asarray(T))
    np.testing.assert_array_equal(hv, np.asarray(tv))
    assert set(np.flatnonzero(~hv)) == {5, 7, 9}
    np.testing.assert_allclose(hc[hv], np.asarray(tc)[hv], rtol=0, atol=1e-15)
    assert np.all(np.isnan(hc[~hv]))
