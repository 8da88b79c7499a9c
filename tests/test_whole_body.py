"""Whole-body solves (several tips and the centre of mass at once, ``jaxik.solvers.frames``):
targets ``(..., n_tips, 4, 4)`` and ``com=(..., 3)`` with free NaN components, against a numpy
re-derivation of a small two-arm tree with link masses and against Pinocchio on Baxter's two
wrists; under ``jit``, ``vmap`` and ``grad`` (finite differences); the errors."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik import JointSpec
from jaxik.metrics import MultiFrame
from jaxik.solvers import frames
from jaxik.solvers.implicit import solution_jacobian
from test_tree_urdf import chain_of, model_of, pin_poses, pin_q   # Pinocchio references

DICACO = jaxik.metrics.get("DiCaCo")


def _trans(x, y, z):
    T = np.eye(4)
    T[:3, 3] = x, y, z
    return T


def _rotx(a):
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _rotz(a):
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


#: the two-arm tree: (name, parent, pre) per row; every row revolute about its frame's z,
#: the waist's child link raised by 0.3 m (its post transform)
ROWS = [("waist", -1, np.eye(4)),
        ("a1", 0, _trans(0, 0.2, 0) @ _rotx(-np.pi / 2)), ("a2", 1, _trans(0.25, 0, 0)),
        ("a3", 2, _trans(0.2, 0, 0) @ _rotx(np.pi / 2)),
        ("b1", 0, _trans(0, -0.2, 0) @ _rotx(np.pi / 2)), ("b2", 4, _trans(0.25, 0, 0)),
        ("b3", 5, _trans(0.2, 0, 0) @ _rotx(-np.pi / 2))]
POST = [_trans(0, 0, 0.3)] + [np.eye(4)] * 6
TOOL = _trans(0.1, 0, 0)
BODIES = [("torso", 0, 8.0, [0.0, 0.0, 0.1]), ("a1", 1, 1.5, [0.12, 0, 0]),
          ("a2", 2, 1.0, [0.1, 0, 0]), ("a3", 3, 0.5, [0.05, 0, 0]),
          ("b1", 4, 1.5, [0.12, 0, 0]), ("b2", 5, 1.0, [0.1, 0, 0]),
          ("b3", 6, 0.5, [0.05, 0, 0])]


@functools.lru_cache(maxsize=None)
def tree():
    specs = [JointSpec(n, "revolute", p, pre, POST[i], -2.5, 2.5, link_name=n)
             for i, (n, p, pre) in enumerate(ROWS)]
    return jaxik.Chain.from_joints(specs, name="two_arms",
                                   end_effectors=[("tip_a", 3, TOOL), ("tip_b", 6, TOOL)],
                                   bodies=BODIES)


def numpy_frames(q):
    """Tips' poses (2, 4, 4) and the centre of mass (3,) of the tree, in plain numpy."""
    X = []
    for i, (_, p, pre) in enumerate(ROWS):
        A = pre if p < 0 else X[p] @ POST[p] @ pre
        X.append(A @ _rotz(q[i]))
    tips = np.stack([X[3] @ POST[3] @ TOOL, X[6] @ POST[6] @ TOOL])
    m = np.array([b[2] for b in BODIES])
    pts = np.stack([(X[b[1]] @ POST[b[1]] @ np.r_[b[3], 1.0])[:3] for b in BODIES])
    return tips, (m[:, None] * pts).sum(0) / m.sum()


POSITIONS = MultiFrame.repeat(DICACO, 2)
#: the tips' positions and the CoM's x, y: 8 equations in 7 joints, a consistent target's
#: solution is isolated (so finite differences of the solve exist); converged tightly, one
#: config (one compiled program) for every test here
TASK = dict(metric=POSITIONS, jacobian="autodiff", pos_tol=1e-12, rot_tol=1e-12, max_iters=80,
            stall_exit=False)


@functools.lru_cache(maxsize=None)
def targets(n=6, seed=3):
    ch = tree()
    q = ch.random_q((n,), seed=seed)
    T = np.stack([numpy_frames(x)[0] for x in q])
    c = np.stack([numpy_frames(x)[1] for x in q])
    c[:, 2] = np.nan
    return q, T, c


def test_tree_frames_and_com_equal_the_numpy_rederivation():
    ch = tree()
    q = ch.random_q((5,), seed=1)
    T = np.asarray(jaxik.ee_poses(ch, q))
    c = np.asarray(jaxik.center_of_mass(ch, q))
    for k in range(5):
        Tn, cn = numpy_frames(q[k])
        np.testing.assert_allclose(T[k], Tn, atol=1e-12)
        np.testing.assert_allclose(c[k], cn, atol=1e-12)
    # the lane's frames: both tips, then the CoM as a translation
    P = np.asarray(frames.pose(ch, jaxik.solvers.make_config(ee=(0, 1), com=True,
                                                                metric=POSITIONS), q[0]))
    np.testing.assert_allclose(P[:2], T[0], atol=1e-12)
    np.testing.assert_allclose(P[2, :3, 3], c[0], atol=1e-12)


def test_positions_and_com_xy_solve_and_recheck_in_numpy():
    ch = tree()
    q, T, c = targets()
    r = jaxik.solve(ch, T, com=c, q0=q + 0.3, **TASK)
    assert r.q.shape == (6, 7) and r.success.shape == (6,)
    assert bool(np.all(r.success)) and np.all(np.asarray(r.status) == 0)
    for k in range(6):
        Tn, cn = numpy_frames(np.asarray(r.q[k]))
        assert np.abs(Tn[:, :3, 3] - T[k, :, :3, 3]).max() <= 1e-11
        assert np.abs(cn[:2] - c[k, :2]).max() <= 1e-11    # the free z is not constrained
    assert float(np.max(r.pos_err)) <= 1e-11


def test_whole_body_solve_under_jit_and_vmap_matches_the_batch():
    """``jax.jit(jax.vmap(solve))`` over targets gives the batch's answers; a target with
    one bad tip is invalid as a whole (a per-target flag under tracing, not an exception)."""
    ch = tree()
    q, T, c = targets()
    r = jaxik.solve(ch, T, com=c, q0=q + 0.3, **TASK)
    bad = jnp.asarray(T).at[2, 1, 0, 0].set(jnp.nan)
    rv = jax.jit(jax.vmap(lambda TT, cc, qq: jaxik.solve(ch, TT, com=cc, q0=qq, **TASK)))(
        bad, jnp.asarray(c), jnp.asarray(q + 0.3))
    assert int(rv.status[2]) == jaxik.Status.INVALID_TARGET and not bool(rv.success[2])
    keep = [0, 1, 3, 4, 5]
    np.testing.assert_array_equal(np.asarray(rv.success)[keep], np.asarray(r.success)[keep])
    np.testing.assert_array_equal(np.asarray(rv.iterations)[keep],
                                  np.asarray(r.iterations)[keep])
    np.testing.assert_allclose(np.asarray(rv.q)[keep], np.asarray(r.q)[keep], rtol=0,
                               atol=1e-12)


def test_grad_of_a_whole_body_solve_matches_finite_differences():
    """``jax.grad`` w.r.t. the tips' targets and the CoM target (the implicit function theorem
    on the stacked residual) against central differences of tightly converged solves."""
    ch = tree()
    q, T, c = targets()
    w = np.linspace(-1.0, 1.0, 7)

    def loss(TT, cc):
        return jnp.sum(jaxik.solve(ch, TT, com=cc, q0=q + 0.3, **TASK).q @ w)
    gT, gc = jax.grad(loss, argnums=(0, 1))(jnp.asarray(T), jnp.asarray(c))
    assert np.all(np.isfinite(gT)) and np.all(np.asarray(gc)[:, 2] == 0)   # z is free
    eps = 1e-6
    for idx in [(0, 0, 0, 3), (1, 1, 2, 3), (4, 0, 1, 3)]:
        d = np.zeros_like(T)
        d[idx] = eps
        fd = (loss(T + d, c) - loss(T - d, c)) / (2 * eps)
        np.testing.assert_allclose(float(gT[idx]), float(fd), rtol=1e-4, atol=1e-6)
    for idx in [(0, 0), (3, 1)]:
        d = np.zeros_like(c)
        d[idx] = eps
        fd = (loss(T, c + d) - loss(T, c - d)) / (2 * eps)
        np.testing.assert_allclose(float(gc[idx]), float(fd), rtol=1e-4, atol=1e-6)


def test_baxter_both_wrists_defaults_checked_by_pinocchio():
    """The default solver (restart pool, closed-form LM on every tip) on Baxter's two wrists:
    every target solved, every answer confirmed by Pinocchio's FK; the same answers from
    ``solve_batch`` and for a permuted batch (one compiled program: pieces of other sizes
    are covered for single tips in test_determinism)."""
    ch, model = chain_of("baxter_wrists"), model_of("baxter")
    q = ch.random_q((16,), seed=29)
    T = np.asarray(jaxik.ee_poses(ch, q))
    r = jaxik.solve(ch, T)
    assert bool(np.all(r.success))
    for k in range(16):
        P = pin_poses(model, ch, "baxter_wrists", pin_q(model, ch, np.asarray(r.q[k])))
        assert np.linalg.norm(P[:, :3, 3] - T[k, :, :3, 3], axis=-1).max() <= 1e-6
        ang = [np.arccos(np.clip((np.trace(P[i, :3, :3] @ T[k, i, :3, :3].T) - 1) / 2, -1, 1))
               for i in range(2)]
        assert max(ang) <= 1e-6
    perm = np.random.default_rng(0).permutation(16)
    for order in (np.arange(16), perm):
        rb = jaxik.solve_batch(ch, T[order], workers=1)
        for f in ("success", "status", "iterations", "trial", "n_trials"):
            np.testing.assert_array_equal(np.asarray(getattr(rb, f)),
                                          np.asarray(getattr(r, f))[order], err_msg=f)
        np.testing.assert_allclose(np.asarray(rb.q), np.asarray(r.q)[order], rtol=0,
                                   atol=1e-12)


def test_whole_body_errors_name_the_argument():
    ch = tree()
    q, T, c = targets()
    with pytest.raises(ValueError, match=r"\(\.\.\., 2, 4, 4\)"):
        jaxik.solve(ch, T[:, 0])                        # a chain with two tips: every tip
    with pytest.raises(ValueError, match="com must have shape"):
        jaxik.solve(ch, T, com=c[:, :2], **TASK)
    with pytest.raises(ValueError, match="com of shape"):
        jaxik.solve(ch, T, com=c[:4], **TASK)
    with pytest.raises(ValueError, match="infinite"):
        jaxik.solve(ch, T, com=np.full(3, np.inf), **TASK)
    with pytest.raises(ValueError, match="link masses"):
        jaxik.solve(jaxik.load_robot("pr2"), np.broadcast_to(np.eye(4), (2, 4, 4)),
                    com=[0.0, 0.0, np.nan])
    with pytest.raises(ValueError, match="kdtree"):
        jaxik.solve(ch, T, seeds="kdtree:4", **TASK)
    with pytest.raises(ValueError, match="distinct"):
        jaxik.solve(ch, T, ee=("tip_a", "tip_a"), **TASK)
    with pytest.raises(ValueError, match="unknown|tip_c"):
        jaxik.solve(ch, T, ee=("tip_a", "tip_c"), **TASK)
    with pytest.raises(ValueError, match="MultiFrame metric with 2 parts"):
        jaxik.solvers.make_config(ee=(0, 1), metric=MultiFrame.repeat(DICACO, 3)).validate(
            ch, 9)
    with pytest.raises(ValueError, match="one end-effector"):
        jaxik.solve(ch, T, objectives=(jaxik.solvers.JointMidrange(),), **TASK)
    with pytest.raises(ValueError, match="solution_jacobian"):
        solution_jacobian(ch, None, T, jaxik.solvers.make_config(ee=(0, 1), metric=POSITIONS))


def test_closed_form_com_jacobian_equals_autodiff_numpy_and_pinocchio():
    """The solvers' centre-of-mass Jacobian (``com_and_jacobian_lane``, closed form) against
    ``jax.jacfwd`` of the centre of mass, central differences of the numpy tree, and Pinocchio
    on the Panda (a mimic finger)."""
    from jaxik.com import com_and_jacobian_lane
    from test_tree_urdf import pin_com
    ch = tree()
    q = ch.random_q((3,), seed=8)
    c, J = jax.vmap(lambda x: com_and_jacobian_lane(ch, x))(jnp.asarray(q))
    np.testing.assert_allclose(J, jaxik.com_jacobian(ch, q), atol=1e-13)
    eps = 1e-6
    for k in range(3):
        np.testing.assert_allclose(c[k], numpy_frames(q[k])[1], atol=1e-13)
        fd = np.stack([(numpy_frames(q[k] + eps * e)[1] - numpy_frames(q[k] - eps * e)[1])
                       / (2 * eps) for e in np.eye(7)], axis=1)
        np.testing.assert_allclose(J[k], fd, atol=1e-8)
    panda, model = chain_of("panda"), model_of("panda")
    qp = panda.random_q((3,), seed=2)
    c, J = jax.vmap(lambda x: com_and_jacobian_lane(panda, x))(jnp.asarray(qp))
    from test_tree_urdf import map_jacobian
    for k in range(3):
        cp, Jp = pin_com(model, pin_q(model, panda, qp[k]))
        np.testing.assert_allclose(c[k], cp, atol=1e-9)
        np.testing.assert_allclose(J[k], map_jacobian(model, panda, Jp), atol=1e-9)
