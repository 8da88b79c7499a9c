"""The default solver: the closed-form Jacobian (jaxik.solvers.lm), the active-set step and the
restart pool (jaxik.multistart.pool, a runner of the one driver) behind
``jaxik.solve(chain, T)`` with no config."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.memo import TRACES
from jaxik.multistart import pool
from jaxik.solvers import lm
from jaxik.solvers.residual import error_jacobian, resolve_metric
from jaxik.solvers.result import Status

from reference import dh_fk

TOL = 1e-6


def _angle(Ra, Rb):
    R = Ra @ Rb.T
    c = (np.trace(R) - 1.0) / 2.0
    s = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return math.atan2(s, c)


def _recheck(name, q, T, pos_tol=TOL, rot_tol=TOL):
    """Independent numpy FK (straight from the robot's data file) at the strict criterion."""
    ok = []
    for qi, Ti in zip(np.asarray(q, np.float64), np.asarray(T, np.float64)):
        F = dh_fk(name, qi)
        ok.append(np.linalg.norm(F[:3, 3] - Ti[:3, 3]) <= pos_tol and
                  _angle(F[:3, :3], Ti[:3, :3]) <= rot_tol)
    return np.array(ok)


def _targets(chain, n, seed):
    return np.array(jaxik.fk(chain, chain.random_q((n,), seed)))


@pytest.fixture(scope="module")
def puma():
    return jaxik.load_robot("puma")


# ---------------------------------------------------------------------- the LM lane
def test_lm_residual_and_jacobian_match_the_generic_autodiff_ones(rng):
    chain = jaxik.load_robot("pa10")
    metric = resolve_metric(lm.LM_METRIC_KEY)
    qs = chain.random_q((6,), 3)
    Ts = _targets(chain, 6, 4)
    # include a target at the start itself and one nearly a half turn away in orientation
    Ts[0] = np.asarray(jaxik.fk(chain, qs[0]))
    F = np.asarray(jaxik.fk(chain, qs[2]))
    a = np.pi - 1e-3
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ts[2] = F
    Ts[2, :3, :3] = F[:3, :3] @ Rz
    for q, T in zip(qs, Ts):
        e, J, Tq, J6, pe2, th2 = lm.residual_jacobian(chain, jnp.asarray(q), jnp.asarray(T))
        e_ref, J_ref, T_ref, J6_ref = error_jacobian(metric, chain, jnp.asarray(q),
                                                     jnp.asarray(T), 0)
        np.testing.assert_allclose(e, e_ref, atol=1e-12)
        np.testing.assert_allclose(J, J_ref, atol=1e-9)
        np.testing.assert_allclose(Tq, T_ref, atol=1e-14)
        np.testing.assert_allclose(J6, J6_ref, atol=1e-14)
        np.testing.assert_allclose(pe2, np.sum(np.asarray(e_ref)[:3] ** 2), rtol=1e-12,
                                   atol=1e-30)
        np.testing.assert_allclose(th2, np.sum(np.asarray(e_ref)[3:] ** 2), rtol=1e-12,
                                   atol=1e-30)
    # and against central finite differences of the residual
    q = jnp.asarray(qs[3])
    T = jnp.asarray(Ts[3])
    f = lambda x: lm.residual_jacobian(chain, x, T)[0]  # noqa: E731
    J = np.asarray(lm.residual_jacobian(chain, q, T)[1])
    h = 1e-6
    Jfd = np.stack([(np.asarray(f(q.at[j].add(h))) - np.asarray(f(q.at[j].add(-h)))) / (2 * h)
                    for j in range(chain.dof)], axis=1)
    np.testing.assert_allclose(J, Jfd, atol=1e-7)


def test_closed_form_rotation_jacobian_matches_forward_mode_autodiff_of_the_log(rng):
    """D = d log((I + [w]x) Re) / dw at w = 0 in closed form (both branches of its
    coefficient, up to a half turn) against jax.jacfwd through jaxik's own log."""
    from jaxik.rotations import exp, log

    def dlog_ad(Re):
        def f(w):
            W = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
            return log(Re + W @ Re)
        return jax.jacfwd(f)(jnp.zeros(3))

    for theta in (0.0, 1e-7, 0.03, 0.0999, 0.1001, 0.7, 2.0, 3.0, 3.14):
        u = rng.normal(size=3)
        Re = exp(jnp.asarray(theta * u / np.linalg.norm(u)))
        W = jnp.asarray(rng.normal(size=(3, 5)))
        phi, DW = lm.log_and_dlog(Re, W)
        np.testing.assert_allclose(phi, log(Re), atol=1e-15)
        np.testing.assert_allclose(DW, dlog_ad(Re) @ W, atol=1e-12, err_msg=f"theta {theta}")


def test_host_seed_bank_equals_the_traced_one():
    """The numpy bank (no compile) has the traced bank's configurations bit for bit and its
    pose features to rounding; the two-reduction nearest lookup is argmin's first index."""
    from jaxik.multistart import pool_bank as restarts
    for name in ("pa10", "ur5"):
        chain = jaxik.load_robot(name)
        for dtype, tol in ((jnp.float64, 1e-14), (jnp.float32, 2e-6)):
            a = restarts.make_bank(chain, -3, dtype, 0, 64)
            b = restarts.host_bank(chain, -3, dtype, 0, 64)
            assert b[0].dtype == dtype and b[1].dtype == dtype
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_allclose(a[1], b[1], atol=tol)
    T = jnp.asarray(_targets(chain, 40, 2))
    qb, Fb, nb = restarts.host_bank(chain, 0, jnp.float64, 0, 64)
    F = np.concatenate([np.asarray(T)[:, :3, 3], restarts.ROT_WEIGHT *
                        np.asarray(T)[:, :3, :3].reshape(-1, 9)], axis=1)
    brute = np.argmin(((F[:, None, :] - np.asarray(Fb)[None]) ** 2).sum(-1), axis=1)
    np.testing.assert_array_equal(restarts.bank_starts((qb, Fb, nb), T), np.asarray(qb)[brute])
    # k slices: each slice's nearest, nearest first (brute force per slice)
    d = ((F[:, None, :] - np.asarray(Fb)[None]) ** 2).sum(-1).reshape(len(F), 4, 16)
    per = d.argmin(axis=2) + 16 * np.arange(4)[None, :]
    ranked = np.take_along_axis(per, np.argsort(d.min(axis=2), axis=1, kind="stable"), axis=1)
    np.testing.assert_array_equal(restarts.bank_starts((qb, Fb, nb), T, 4), np.asarray(qb)[ranked])
    # 600 targets: blocks of 512, the second one all padding (skipped: bank entry 0)
    T6 = jnp.concatenate([T] * 15)
    valid = np.zeros(600, bool)
    valid[3] = True
    got = np.asarray(restarts.bank_starts((qb, Fb, nb), T6, 4, jnp.asarray(valid)))
    np.testing.assert_array_equal(got[3], np.asarray(qb)[ranked[3]])
    np.testing.assert_array_equal(got[512:], np.broadcast_to(np.asarray(qb)[0], (88, 4) +
                                                             qb.shape[1:]))


def test_active_set_step_holds_the_joints_pushed_out_of_range(rng):
    """``active_set=True``: the DLS step with the joints at a limit that ``J^T e`` pushes
    further out held (their columns removed), against the formula in numpy."""
    from jaxik.solvers.driver import init_lane
    from jaxik.solvers.problem import Problem
    chain = jaxik.load_robot("pa10")
    cfg = jaxik.DEFAULT_CONFIG.cast(jnp.float64)
    P = Problem(chain, cfg, jnp.float64)
    lo, hi = np.asarray(chain.lower), np.asarray(chain.upper)
    T = jnp.asarray(_targets(chain, 1, 5)[0])
    s = init_lane(chain, cfg, T, jnp.asarray(chain.midrange()))
    held_any = False
    for trial in range(6):
        J = rng.normal(size=(6, 7))
        e = rng.normal(size=6)
        q = chain.midrange().copy()
        q[:3] = np.where(rng.random(3) < 0.5, lo[:3], hi[:3])   # three joints at a limit
        lam = 0.3
        st = s._replace(J=jnp.asarray(J), e=jnp.asarray(e), q=jnp.asarray(q),
                        x=jnp.asarray(q), lam=jnp.asarray(lam))
        dx = np.asarray(P.step(st, T)[0])
        g = J.T @ e
        hold = ((q <= lo) & (g > 0)) | ((q >= hi) & (g < 0))
        Jm = np.where(hold[None, :], 0.0, J)
        ref = -Jm.T @ np.linalg.solve(Jm @ Jm.T + lam * lam * np.eye(6), e)
        ref[hold] = 0.0
        np.testing.assert_allclose(dx, ref, rtol=1e-9, atol=1e-12)
        held_any |= bool(hold.any())
        # without the active set: the plain DLS step (eq. 3.28)
        P0 = Problem(chain, cfg.replace(active_set=False), jnp.float64)
        ref0 = -J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(6), e)
        np.testing.assert_allclose(np.asarray(P0.step(st, T)[0]), ref0, rtol=1e-9, atol=1e-12)
    assert held_any


def test_wrap_picks_the_in_range_representative_then_the_driver_clamps():
    """The driver's start map (wrap of limited revolute joints, then the clamp): the
    representative ``x + 2 pi k`` in range where one is, else the one nearest the range."""
    from jaxik.solvers.driver import start_point
    chain = jaxik.load_robot("puma")
    lo = np.array([-3.0, -1.0, -np.inf, -1.0, -1.0, -1.0])
    hi = np.array([3.0, 1.0, np.inf, 1.0, 1.0, 1.0])
    chain = chain.with_limits(lo, hi)
    cfg = jaxik.DEFAULT_CONFIG.cast(jnp.float64)

    def start(x):
        return np.asarray(start_point(chain, cfg, jnp.asarray(x), jnp.float64))

    # 3.3 - 2 pi = -2.98; 7 - 2 pi = 0.717
    np.testing.assert_allclose(start([3.3, 7.0, 12.0, 0.0, 0.0, 0.0])[:3],
                               [3.3 - 2 * np.pi, 7.0 - 2 * np.pi, 12.0], atol=1e-12)
    # -9 + 2 pi = -2.72; 2.5 has no representative in [-1, 1]: clamped
    np.testing.assert_allclose(start([-9.0, 2.5, -5.0, 0.0, 0.0, 0.0])[:3],
                               [-9.0 + 2 * np.pi, 1.0, -5.0], atol=1e-12)
    # a joint in range, at its limits included, is kept bit for bit (the modulo's rounding
    # would move a joint at its limit off it, and the active set would let it go)
    exo = jaxik.load_robot("exo")
    cfg_exo = jaxik.DEFAULT_CONFIG.cast(jnp.float64)
    for q in (exo.upper, exo.lower):
        q = np.where(np.asarray(exo.limited), q, 0.5)
        got = np.asarray(start_point(exo, cfg_exo, jnp.asarray(q), jnp.float64))
        np.testing.assert_array_equal(got, q)


# ---------------------------------------------------------------------- the default solve
def test_default_solve_reaches_1e6_and_every_success_rechecks(puma):
    T = _targets(puma, 48, 101)
    res = jaxik.solve(puma, T)
    assert res.q.shape == (48, 6) and res.success.shape == (48,)
    ok = np.asarray(res.success)
    assert ok.mean() >= 47 / 48
    assert np.all(_recheck("puma", np.asarray(res.q)[ok], T[ok]))
    assert np.all(np.asarray(res.pos_err)[ok] <= TOL)
    assert np.all(np.asarray(res.rot_err)[ok] <= TOL)
    q = np.asarray(res.q)
    lim = np.asarray(puma.limited)
    assert np.all((q[:, lim] >= puma.lower[lim]) & (q[:, lim] <= puma.upper[lim]))
    assert np.all(np.asarray(res.status)[ok] == Status.SUCCESS)
    assert np.all(np.asarray(res.trial)[ok] >= 0)
    assert np.all(np.asarray(res.n_trials) >= 1)


def test_solve_and_solve_batch_agree_and_a_new_target_set_compiles_nothing(puma):
    T = _targets(puma, 20, 102)
    a = jaxik.solve(puma, T)
    b = jaxik.solve_batch(puma, T)
    for name, x, y in zip(a._fields, a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)
    before = TRACES["multistart.pool"]
    c = jaxik.solve_batch(puma, _targets(puma, 20, 103))
    entry_before = TRACES["multistart.entry"]
    d = jaxik.solve_batch(puma, _targets(puma, 17, 104))   # the same padded size (32)
    assert TRACES["multistart.pool"] == before
    assert TRACES["multistart.entry"] == entry_before      # padded on the host: no new program
    assert np.asarray(c.success).mean() > 0.9 and np.asarray(d.success).mean() > 0.9


def test_default_solve_works_under_jit_with_invalid_targets_flagged(puma):
    T = _targets(puma, 6, 105)
    eager = jaxik.solve(puma, T)
    jitted = jax.jit(lambda x: jaxik.solve(puma, x))(jnp.asarray(T))
    np.testing.assert_array_equal(np.asarray(jitted.success), np.asarray(eager.success))
    np.testing.assert_allclose(np.asarray(jitted.q), np.asarray(eager.q), atol=1e-9)
    bad = T.copy()
    bad[1, 0, 3] = np.nan
    bad[2, :3, :3] *= 1.1                  # not a rotation
    r = jax.jit(lambda x: jaxik.solve(puma, x))(jnp.asarray(bad))
    st = np.asarray(r.status)
    assert st[1] == Status.INVALID_TARGET and st[2] == Status.INVALID_TARGET
    assert not np.asarray(r.success)[[1, 2]].any()
    assert np.all(np.isfinite(np.asarray(r.q)))
    assert np.asarray(r.success)[[0, 3, 4, 5]].mean() >= 0.75
    # vmap over groups of targets: each group is its own pool, as if solved alone
    groups = jnp.asarray(T.reshape(2, 3, 4, 4))
    v = jax.vmap(lambda x: jaxik.solve(puma, x))(groups)
    for g in range(2):
        alone = jaxik.solve(puma, T.reshape(2, 3, 4, 4)[g])
        np.testing.assert_array_equal(np.asarray(v.success[g]), np.asarray(alone.success))
        np.testing.assert_allclose(np.asarray(v.q[g]), np.asarray(alone.q), atol=1e-9)


def test_unreachable_target_uses_every_trial_and_reports_failure(puma):
    T = _targets(puma, 2, 106)
    T[1, :3, 3] = [5.0, 0.0, 0.0]          # 5 m away: out of reach
    res = jaxik.solve(puma, T, seeds="restart:6")
    assert not bool(res.success[1])
    assert int(res.status[1]) in (Status.MAX_ITERATIONS, Status.STALLED)
    assert int(res.n_trials[1]) == 6 and int(res.trial[1]) == -1
    q = np.asarray(res.q[1])
    assert np.all(np.isfinite(q))
    # the best configuration visited: closer to the target than the arm's mid pose
    mid = np.asarray(jaxik.fk(puma, puma.midrange()))
    reached = np.asarray(jaxik.fk(puma, q))
    assert np.linalg.norm(reached[:3, 3] - T[1, :3, 3]) < np.linalg.norm(mid[:3, 3] - T[1, :3, 3])


def test_q0_starts_trial_zero_and_thesis_config_stays_single_start(puma):
    qt = puma.random_q((3,), 107)
    T = np.asarray(jaxik.fk(puma, qt))
    res = jaxik.solve(puma, T, q0=qt)
    # the start is a solution: no step taken, trial 0 wins
    assert np.all(np.asarray(res.iterations) == 0) and np.all(np.asarray(res.trial) == 0)
    thesis = jaxik.solve(puma, T, config="THESIS")
    assert np.all(np.asarray(thesis.n_trials) == 1)


def test_restart_runs_any_config_with_the_drivers_trials(puma):
    """One engine: the pool's lanes are the driver's, so ``restart:1`` from ``q0`` is the
    single-start solve of the same config (a thesis key with the virtual joint map here), and
    ``restart:K`` runs any config's trials. (A config that converges quadratically: with a
    linearly converging one the last bits of separately compiled programs can move a
    borderline success by an iteration.)"""
    qt = puma.random_q((12,), 141)
    T = np.array(jaxik.fk(puma, qt))
    # starts near the targets' own configurations (most trials converge), some out of range
    q0 = qt + 0.4 * np.random.default_rng(141).standard_normal(qt.shape)
    key = "DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI40-STRICT"
    for cfg in (key, jaxik.DEFAULT_CONFIG):
        # the default config too: its one start under "single" is trial 0 of its restarts
        single = jaxik.solve(puma, T, q0=q0, config=cfg, seeds="single")
        pooled = jaxik.solve(puma, T, q0=q0, config=cfg, seeds="restart:1")
        for name in ("success", "iterations", "status"):
            np.testing.assert_array_equal(np.asarray(getattr(pooled, name)),
                                          np.asarray(getattr(single, name)), err_msg=name)
        # solved targets: the same solution (a failed one may wander for 40 iterations,
        # where the last bits of two programs are carried anywhere)
        won = np.asarray(single.success)
        assert won.sum() >= 6
        np.testing.assert_allclose(np.asarray(pooled.q)[won], np.asarray(single.q)[won],
                                   atol=1e-9)
    many = jaxik.solve(puma, T, q0=q0, config=key, seeds="restart:8")
    ok = np.asarray(many.success)
    assert ok.sum() >= np.asarray(single.success).sum() and ok.mean() >= 0.9
    assert np.all(_recheck("puma", np.asarray(many.q)[ok], T[ok]))


def test_restart_is_a_stage_of_a_cascade(puma):
    """``"restart:K,..."``: the restart pool is the cascade's first stage (the same answer as
    the pool alone where it solves), and the next stage takes only the targets it left;
    jaxik.solve (traced runner) and solve_batch (host runner) agree."""
    T = _targets(puma, 24, 131)
    T[::8, :3, 3] += 3.0                       # unreachable: left to the second stage
    alone = jaxik.solve_batch(puma, T, seeds="restart:2")
    for run in (jaxik.solve, jaxik.solve_batch):
        res = run(puma, T, seeds="restart:2,parallel:2")
        st, ok = np.asarray(res.stage), np.asarray(res.success)
        first = np.asarray(alone.success)
        np.testing.assert_array_equal(st[first], 0)
        np.testing.assert_allclose(np.asarray(res.q)[first], np.asarray(alone.q)[first],
                                   atol=1e-12)
        np.testing.assert_array_equal(np.asarray(res.iterations)[first],
                                      np.asarray(alone.iterations)[first])
        assert not ok[::8].any() and np.all(st[::8] == -1)
        # the unsolved targets ran both stages: the pool's 2 trials and then 2 more
        np.testing.assert_array_equal(np.asarray(res.n_trials)[::8], 4)
        assert np.all(np.asarray(res.iterations)[::8] >
                      np.asarray(alone.iterations)[::8])


def test_float32_default_uses_the_float32_tolerances(puma):
    T = _targets(puma, 16, 108)
    res = jaxik.solve(puma, T.astype(np.float32))
    assert res.q.dtype == jnp.float32
    ok = np.asarray(res.success)
    assert ok.mean() >= 14 / 16
    p, r = lm.FLOAT32_TOLERANCES
    # re-checked exactly (float64 numpy FK) with the rounding of float32 allowed for
    assert np.all(_recheck("puma", np.asarray(res.q, np.float64)[ok], T[ok], p + 1e-6, r + 2e-6))


def test_one_target_path_equals_the_pool_on_one_lane():
    """A lone target skips the work list; its answer is the pool's with one lane (here the
    general loop, run on the same target beside an invalid one)."""
    chain = jaxik.load_robot("pa10")
    T = _targets(chain, 6, 109)
    T[5, :3, 3] += 3.0                     # unreachable: every trial used
    cfg = jaxik.DEFAULT_CONFIG.cast(jnp.float64)
    for i in range(6):
        a = pool.pool_solve(chain, cfg, jnp.asarray(T[i:i + 1]), jnp.ones(1, bool),
                            jnp.int32(0), 8, lanes=1)
        both = jnp.asarray(np.stack([T[i], np.full((4, 4), np.nan)]))
        b = pool.pool_solve(chain, cfg, both, jnp.ones(2, bool), jnp.int32(0), 8, lanes=1)
        for name, x, y in zip(a._fields, a, b):
            x, y = np.asarray(x)[0], np.asarray(y)[0]
            if name in ("q", "pos_err", "rot_err", "residual_norm"):
                np.testing.assert_allclose(x, y, atol=1e-9, err_msg=name)
            else:
                np.testing.assert_array_equal(x, y, err_msg=name)
        assert int(b.status[1]) == Status.INVALID_TARGET
    assert int(a.n_trials[0]) == 8 and not bool(a.success[0])


def test_first_use_under_jit_caches_nothing_traced():
    """The seed bank, the device copy of the chain and the config cast made while tracing a
    caller's jit are concrete: a later eager call reuses them without leaked tracers."""
    chain = jaxik.load_robot("ur5").with_tool(np.eye(4))    # a fresh chain object
    T = _targets(chain, 4, 110)
    jitted = jax.jit(lambda x: jaxik.solve(chain, x, max_iters=24))(jnp.asarray(T))
    eager = jaxik.solve(chain, T, max_iters=24)
    np.testing.assert_array_equal(np.asarray(jitted.success), np.asarray(eager.success))
    np.testing.assert_allclose(np.asarray(jitted.q), np.asarray(eager.q), atol=1e-9)
    assert np.asarray(eager.success).mean() >= 0.75


def test_pieces_cover_the_batch_evenly():
    from jaxik.multistart.api import pieces
    for n, chunk, workers in [(1, 8192, 2), (300, 8192, 2), (600, 8192, 2), (10000, 8192, 2),
                              (100000, 8192, 2), (5000, 1000, 3), (7, 2, 4), (1000, 100, 2)]:
        p = pieces(n, chunk, workers, min_piece=256 if n > 10 else 1)
        assert p[0][0] == 0 and p[-1][1] == n
        assert all(a < b for a, b in p) and all(p[i][1] == p[i + 1][0] for i in range(len(p) - 1))
        sizes = [b - a for a, b in p]
        assert max(sizes) <= chunk and max(sizes) - min(sizes) <= 1
    assert len(pieces(10000, 8192, 2)) == 2 and len(pieces(300, 8192, 2)) == 1
    assert len(pieces(100000, 8192, 2)) % 2 == 0


def test_solve_batch_on_two_workers_is_solve_on_each_piece(puma):
    T = _targets(puma, 520, 111)
    b = jaxik.solve_batch(puma, T, workers=2)       # two pieces of 260 on two threads
    for lo, hi in [(0, 260), (260, 520)]:
        a = jaxik.solve(puma, T[lo:hi])
        for name, x, y in zip(a._fields, a, b):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y)[lo:hi], err_msg=name)
    assert np.asarray(b.success).mean() >= 0.99
    with pytest.raises(ValueError, match="workers"):
        jaxik.solve_batch(puma, T[:4], workers=0)


def test_float32_answers_are_within_the_exact_limits():
    chain = jaxik.load_robot("pr2_right_arm")
    T = _targets(chain, 64, 112)
    res = jaxik.solve(chain, T.astype(np.float32))
    q = np.asarray(res.q, np.float64)
    lim = np.asarray(chain.limited)
    ok = np.asarray(res.success)
    assert ok.mean() > 0.9
    inside = (q[:, lim] >= chain.lower[lim]) & (q[:, lim] <= chain.upper[lim])
    assert inside[ok].all()


def test_lane_count_changes_no_answer_and_small_pools_run_fewer_lanes_than_targets():
    """lanes_for gives a pool about a quarter as many lanes as targets (a small batch is
    mostly its hard tail); the answer is that of any other lane count (the same trials,
    starts and iterations per target, whichever lane runs them; ``q`` to the last bits that
    programs for other lane widths may round differently)."""
    assert [pool.lanes_for(n) for n in (1, 2, 8, 32, 128, 512, 2048, 8192)] == \
        [1, 2, 8, 8, 32, 128, 256, 256]
    chain = jaxik.load_robot("puma")
    T = _targets(chain, 12, 311)
    T[3, :3, 3] += 3.0                     # unreachable: all trials, best failed one returned
    cfg = jaxik.DEFAULT_CONFIG.cast(jnp.float64)
    args = (chain, cfg, jnp.asarray(T), jnp.ones(12, bool), jnp.int32(0), 16)
    ref = pool.pool_solve(*args, lanes=2)
    other = pool.pool_solve(*args, lanes=16)
    for name, x, y in zip(ref._fields, ref, other):
        if name in ("q", "pos_err", "rot_err", "residual_norm"):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-12,
                                       err_msg=name)
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)
    assert not bool(ref.success[3]) and int(ref.n_trials[3]) == 16
    assert np.asarray(ref.success)[np.arange(12) != 3].all()
