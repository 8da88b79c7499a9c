"""Implicit-function derivatives of the IK solution (jaxik.solvers.implicit) through
``jaxik.solve``: against central finite differences of the solve itself, the pose tangent on a
redundant arm, the chain's parameters, unsolved and singular lanes, jit / vmap / recompiles, and
the learning example of benchmarks/examples."""

import dataclasses
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.memo import TRACES
from jaxik.solvers import implicit

TIGHT = dict(pos_tol=1e-12, rot_tol=1e-12)   # solutions far below the FD step's effect
H = 1e-5                                     # central-difference step
B = 12                                       # lanes of the one compiled PUMA program
Q_A = np.array([0.3, -0.5, 0.4, 0.2, 0.6, -0.3])
Q_B = np.array([-0.8, 0.2, -0.3, 1.1, -0.9, 0.7])
Q_SING = np.array([0.3, -0.5, 0.4, 0.2, 0.0, -0.3])      # PUMA wrist singularity (q5 = 0)


def _exp(w):
    """Rodrigues in numpy (independent of jaxik)."""
    th = np.linalg.norm(w)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-12:
        return np.eye(3) + W
    return np.eye(3) + np.sin(th) / th * W + (1 - np.cos(th)) / th ** 2 * W @ W


def _moved(T, d):
    """``T`` moved by the world-frame twist ``d = (v, w)``: ``[exp(w) R, p + v]``."""
    out = np.array(T, dtype=np.float64, copy=True)
    out[:3, :3] = _exp(d[3:]) @ T[:3, :3]
    out[:3, 3] += d[:3]
    return out


def _tangent(T, d):
    """The tangent ``dT`` of :func:`_moved` at ``d = 0`` along ``d``."""
    w = d[3:]
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    dT = np.zeros((4, 4))
    dT[:3, :3] = W @ T[:3, :3]
    dT[:3, 3] = d[:3]
    return dT


@pytest.fixture(autouse=True, scope="module")
def _quick_compiles():
    """This module compiles a few whole programs (solve + backward pass) that run for
    milliseconds: XLA's optimisation passes would cost most of the module's time."""
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", before)


@pytest.fixture(scope="module")
def puma():
    return jaxik.load_robot("puma")


@pytest.fixture(scope="module")
def lanes(puma):
    """One jitted, vmapped program (a single target per lane inside ``jaxik.solve``):
    ``(chain, T (B,4,4), q0 (B,6), g (B,6)) -> (q, success, g_chain per lane, g_T)``, the
    vector-Jacobian product of the solution w.r.t. the chain and the target."""
    def one(ch, T, q0, g):
        def f(c, TT):
            r = jaxik.solve(c, TT, q0=q0, **TIGHT)
            return r.q, r.success
        q, pull, ok = jax.vjp(f, ch, T, has_aux=True)
        gc, gT = pull(g)
        return q, ok, gc, gT
    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def _batch(puma, qs, starts):
    """Targets at ``qs`` and their starts, padded to ``B`` lanes by repeating the first."""
    qs, starts = list(qs), list(starts)
    qs += [qs[0]] * (B - len(qs))
    starts += [starts[0]] * (B - len(starts))
    T = np.stack([np.asarray(jaxik.fk(puma, q)) for q in qs])
    return T, np.stack(starts)


class _Result:
    def __init__(self, q, success):
        self.q, self.success = q, success


def _fd_twist(lanes, chain, T, q0):
    """Central differences of the solution w.r.t. the 6 twist coordinates of one target:
    (6 dof, 6) from 12 solves in one call of the lanes program."""
    dirs = np.concatenate([np.eye(6), -np.eye(6)]) * H
    Ts = np.stack([_moved(T, d) for d in dirs])
    q, ok, _, _ = lanes(chain, Ts, np.broadcast_to(q0, (B, 6)), np.zeros((B, 6)))
    assert np.all(np.asarray(ok))
    q = np.asarray(q)
    return (q[:6] - q[6:]).T / (2 * H)


def _jac_twist(lanes, chain, T, q0):
    """dq/dtwist (dof, 6) of each lane from 6 vector-Jacobian products (one row each)."""
    rows = []
    for k in range(6):
        g = np.zeros((B, 6))
        g[:, k] = 1.0
        _, _, _, gT = lanes(chain, T, q0, g)
        rows.append(np.asarray(gT))
    gT = np.stack(rows, 1)                                  # (B, 6 dof, 4, 4)
    out = np.zeros((B, 6, 6))
    for b in range(B):
        for j in range(6):
            out[b, :, j] = np.einsum("kij,ij->k", gT[b], _tangent(T[b], np.eye(6)[j]))
    return out


def test_dq_dT_matches_central_differences_of_the_solve_on_puma(puma, lanes):
    T, q0 = _batch(puma, [Q_A, Q_B], [Q_A + 0.02, Q_B - 0.02])
    D = _jac_twist(lanes, puma, T, q0)
    for b in range(2):
        F = _fd_twist(lanes, puma, T[b], q0[b])
        rel = np.abs(D[b] - F).max() / np.abs(F).max()
        assert rel < 1e-5, rel
    # the same derivative in closed form (one SVD per lane, no autodiff of the solve)
    q, ok, _, _ = lanes(puma, T, q0, np.zeros((B, 6)))
    Dc, det = implicit.solution_jacobian(puma, _Result(q, ok), T, config=jaxik.DEFAULT_CONFIG)
    np.testing.assert_allclose(np.asarray(Dc), D, rtol=0, atol=1e-9 * np.abs(D).max())
    assert np.all(np.asarray(det))


def test_gradients_wrt_the_chain_parameters_match_central_differences(puma, lanes):
    T, q0 = _batch(puma, [Q_A], [Q_A + 0.02])
    entries = [("tools", (0, 0, 3)), ("tools", (0, 2, 3)), ("base", (1, 3)),
               ("post", (2, 0, 3)), ("post", (1, 1, 0)), ("pre", (3, 2, 3))]
    G = []
    for k in range(6):
        g = np.zeros((B, 6))
        g[0, k] = 1.0
        _, ok, gc, _ = lanes(puma, T, q0, g)
        assert bool(ok[0])
        G.append([float(np.asarray(getattr(gc, f))[(0,) + idx]) for f, idx in entries])
    G = np.array(G)                                         # (dof, n_params)
    F = np.zeros_like(G)
    for j, (f, idx) in enumerate(entries):
        qs = []
        for s in (1.0, -1.0):
            a = np.array(getattr(puma, f), dtype=np.float64, copy=True)
            a[idx] += s * H
            qs.append(np.asarray(lanes(dataclasses.replace(puma, **{f: a}), T, q0,
                                       np.zeros((B, 6)))[0])[0])
        F[:, j] = (qs[0] - qs[1]) / (2 * H)
    rel = np.abs(G - F).max() / np.abs(F).max()
    assert rel < 1e-5, rel
    assert np.abs(F).max() > 0.1                              # the parameters do matter


def test_unreachable_and_singular_lanes_give_finite_gradients_and_a_flag(puma, lanes):
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]                               # 5 m: out of reach
    T_s = np.asarray(jaxik.fk(puma, Q_SING))
    T, q0 = _batch(puma, [Q_A], [Q_A + 0.02])
    T[1], q0[1] = far, Q_A
    T[2], q0[2] = T_s, Q_SING                                  # the singular one starts solved
    g = np.ones((B, 6))
    q, ok, gc, gT = lanes(puma, T, q0, g)
    ok = np.asarray(ok)
    assert ok[:3].tolist() == [True, False, True]
    gT = np.asarray(gT)
    assert np.all(np.isfinite(gT)) and np.all(np.isfinite(np.asarray(q)))
    for leaf in jax.tree_util.tree_leaves(gc):
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert np.all(gT[1] == 0.0)                                # unsolved: zero gradient
    assert all(np.all(np.asarray(x)[1] == 0.0) for x in jax.tree_util.tree_leaves(gc))
    assert np.abs(gT[0]).max() > 0.1 and np.abs(gT[2]).max() > 0.0
    D, det = implicit.solution_jacobian(puma, _Result(q, ok), T)
    assert np.asarray(det)[:3].tolist() == [True, False, False]  # determined on lane 0 only
    assert np.all(np.isfinite(np.asarray(D))) and np.all(np.asarray(D)[1] == 0.0)
    # the singular lane: the derivative keeps the directions J_e keeps (finite, bounded)
    assert np.abs(np.asarray(D)[2]).max() < 1e3


def test_new_targets_compile_nothing_and_vmap_matches_the_closed_form(puma, lanes):
    T, q0 = _batch(puma, [Q_A, Q_B], [Q_A + 0.02, Q_B - 0.02])
    g = np.tile(np.array([1.0, -0.5, 0.25, 2.0, 0.0, 1.0]), (B, 1))
    lanes(puma, T, q0, g)
    before = (TRACES["multistart.pool"], TRACES["solvers.implicit.cotangent"],
              lanes._cache_size())
    T2, q02 = _batch(puma, [Q_A + 0.01, Q_B + 0.03], [Q_A + 0.03, Q_B])
    q, ok, _, gT = lanes(puma, T2, q02, g)
    assert (TRACES["multistart.pool"], TRACES["solvers.implicit.cotangent"],
            lanes._cache_size()) == before
    # the vmapped vector-Jacobian product equals g^T D of the closed form, per lane
    D, _ = implicit.solution_jacobian(puma, _Result(q, ok), T2)
    gT = np.asarray(gT)
    for b in range(2):
        via_vjp = [np.sum(gT[b] * _tangent(T2[b], e)) for e in np.eye(6)]
        np.testing.assert_allclose(via_vjp, g[b] @ np.asarray(D[b]), rtol=1e-8, atol=1e-10)


def test_redundant_pa10_tangent_is_the_pose_tangent_with_minimum_norm():
    pa10 = jaxik.load_robot("pa10")
    qs = np.array([[0.3, -0.4, 0.2, 1.0, -0.5, 0.6, 0.1], [-0.6, 0.5, -0.2, -1.2, 0.4, -0.7, 0.3]])
    T = np.asarray(jaxik.fk(pa10, qs))
    f = lambda TT: jaxik.solve(pa10, TT, q0=qs + 0.01).q  # noqa: E731
    q, G = jax.jit(lambda TT: (f(TT), jax.jacrev(f)(TT)))(jnp.asarray(T))
    q, G = np.asarray(q), np.asarray(G)                      # (2, 7), (2, 7, 2, 4, 4)
    J = np.asarray(jaxik.jacobian(pa10, q))                 # geometric Jacobian (2, 6, 7)
    rng = np.random.default_rng(0)
    for i in range(2):
        assert np.all(G[i, :, 1 - i] == 0.0)                 # lanes are independent
        for d in rng.normal(size=(3, 6)) * 0.1:
            dq = np.einsum("kab,ab->k", G[i, :, i], _tangent(T[i], d))
            np.testing.assert_allclose(J[i] @ dq, d, atol=1e-7)   # FK of the tangent
            null = np.linalg.svd(J[i])[2][-1]                    # minimum norm: no
            assert abs(null @ dq) < 1e-8                         # self-motion in it


def test_learn_targets_example_converges_in_a_few_steps():
    root = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "examples"
    sys.path.insert(0, str(root))
    try:
        import learn_targets
    finally:
        sys.path.remove(str(root))
    hist = learn_targets.run(n_targets=4, steps=40, seed=0, lr=1e-2, halve_every=1000,
                             verbose=False)
    assert min(hist["solved"]) == 1.0
    assert hist["loss"][-1] < 0.1 * hist["loss"][0]
    p, r = hist["final"]
    assert p < 0.5 * hist["pos_err"][0] and r < 0.5 * hist["rot_err"][0]
