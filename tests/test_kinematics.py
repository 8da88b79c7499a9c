import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik import kinematics as kin

import reference as ref

DH_ROBOTS = ["puma", "pa10", "exo", "pr2_right_arm", "pr2_left_arm", "panda", "ur5", "iiwa14"]


@pytest.mark.parametrize("name", DH_ROBOTS)
def test_fk_matches_numpy_reference(name, rng):
    chain = jaxik.load_robot(name)
    q = chain.random_q(20, seed=1)
    T = np.asarray(jaxik.fk(chain, q))
    for k in range(len(q)):
        np.testing.assert_allclose(T[k], ref.dh_fk(name, q[k]), atol=1e-12)


@pytest.mark.parametrize("arm", ["right", "left"])
def test_free_base_arm_matches_thesis_eq_4_24(arm):
    chain = jaxik.load_robot(f"pr2_{arm}_arm_free_base")
    q = chain.random_q(10, seed=2)
    T = np.asarray(jaxik.fk(chain, q))
    for k in range(len(q)):
        np.testing.assert_allclose(T[k], ref.pr2_fk(q[k], arm), atol=1e-12)


def test_pr2_tree_shares_base_and_spine():
    pr2 = jaxik.load_robot("pr2")
    assert pr2.dof == 18 and pr2.ee_names == ("right_gripper", "left_gripper")
    q = pr2.random_q(8, seed=3)
    Ts = np.asarray(jaxik.ee_poses(pr2, q))
    assert Ts.shape == (8, 2, 4, 4)
    for k in range(8):
        qr = np.concatenate([q[k, :4], q[k, 4:11]])
        ql = np.concatenate([q[k, :4], q[k, 11:18]])
        np.testing.assert_allclose(Ts[k, 0], ref.pr2_fk(qr, "right"), atol=1e-12)
        np.testing.assert_allclose(Ts[k, 1], ref.pr2_fk(ql, "left"), atol=1e-12)
    np.testing.assert_allclose(np.asarray(jaxik.fk(pr2, q, ee="left_gripper")), Ts[:, 1], atol=1e-14)
    # the right gripper's Jacobian does not depend on the left arm joints, and vice versa
    J = np.asarray(jaxik.jacobian(pr2, q[0], ee="right_gripper"))
    assert np.all(J[:, 11:] == 0) and np.any(J[:, 4:11] != 0)
    J = np.asarray(jaxik.jacobian(pr2, q[0], ee=1))
    assert np.all(J[:, 4:11] == 0) and np.any(J[:, 11:] != 0)


def test_link_poses_are_dh_frames():
    chain = jaxik.load_robot("exo")
    q = chain.random_q((), seed=4)
    Ts = np.asarray(jaxik.link_poses(chain, q))
    assert Ts.shape == (15, 4, 4)
    d = ref.load("exo")
    T, j = np.eye(4), 0
    for i, r in enumerate(d["rows"]):
        th, dd = np.deg2rad(r["theta"]), r["d"] * 1e-3
        if r["type"] == "revolute":
            th += q[j]; j += 1
        elif r["type"] == "prismatic":
            dd += q[j]; j += 1
        T = T @ ref.dh_standard(th, np.deg2rad(r["alpha"]), r["a"] * 1e-3, dd)
        np.testing.assert_allclose(Ts[i], T, atol=1e-12)


def test_task_points_and_tool():
    chain = jaxik.load_robot("pa10").with_points([("elbow", "link4", [0.0, 0.1, 0.0]),
                                                  ("base_pt", "base", [1.0, 2.0, 3.0])])
    q = chain.random_q(5, seed=5)
    P = np.asarray(jaxik.task_points(chain, q))
    L = np.asarray(jaxik.link_poses(chain, q))
    assert P.shape == (5, 2, 3)
    np.testing.assert_allclose(P[:, 0], L[:, 3, :3, :3] @ [0, 0.1, 0] + L[:, 3, :3, 3], atol=1e-12)
    np.testing.assert_allclose(P[:, 1], np.broadcast_to([1.0, 2.0, 3.0], (5, 3)), atol=1e-15)
    tool = ref.pose([0.01, 0.02, 0.1], [0.3, -0.2, 0.1])
    chain2 = chain.with_tool(tool)
    np.testing.assert_allclose(np.asarray(jaxik.fk(chain2, q)), np.asarray(jaxik.fk(chain, q)) @ tool,
                               atol=1e-12)
    base = ref.pose([0.5, -0.2, 0.3], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.asarray(jaxik.fk(chain.with_base(base), q)),
                               base @ np.asarray(jaxik.fk(chain, q)), atol=1e-12)


def _fd_jacobian(chain, q, h=1e-6):
    """Central differences of FK, every perturbed configuration in one batched FK call."""
    E = h * np.eye(chain.dof)
    Ts = np.asarray(jaxik.fk(chain, np.concatenate([q + E, q - E, q[None]])))
    Tp, Tm, T0 = Ts[:chain.dof], Ts[chain.dof:-1], Ts[-1]
    cols = []
    for i in range(chain.dof):
        lin = (Tp[i, :3, 3] - Tm[i, :3, 3]) / (2 * h)
        S = (Tp[i, :3, :3] - Tm[i, :3, :3]) / (2 * h) @ T0[:3, :3].T
        cols.append(np.concatenate([lin, [S[2, 1], S[0, 2], S[1, 0]]]))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("name", ["puma", "pa10", "exo", "pr2_right_arm_free_base", "panda"])
def test_jacobian_vs_central_differences_and_autodiff(name):
    chain = jaxik.load_robot(name)
    for q in chain.random_q(3, seed=6):
        J = np.asarray(jaxik.jacobian(chain, q))
        assert J.shape == (6, chain.dof)
        np.testing.assert_allclose(J, _fd_jacobian(chain, q), atol=1e-7)
        np.testing.assert_allclose(np.asarray(jaxik.jacobian_autodiff(chain, q)), J, atol=1e-12)
    T, J2 = jaxik.fk_and_jacobian(chain, q)
    np.testing.assert_allclose(np.asarray(J2), J, atol=1e-14)
    np.testing.assert_allclose(np.asarray(T), np.asarray(jaxik.fk(chain, q)), atol=1e-14)


@pytest.mark.parametrize("shape", [(), (1,), (3, 2)])
def test_batch_shapes(shape):
    chain = jaxik.load_robot("pa10")
    q = chain.random_q(shape, seed=7)
    T, J = jaxik.fk(chain, q), jaxik.jacobian(chain, q)
    assert T.shape == shape + (4, 4) and J.shape == shape + (6, 7)
    flat = q.reshape(-1, 7)
    Tf = np.asarray(T).reshape(-1, 4, 4)
    for k in range(len(flat)):
        np.testing.assert_allclose(Tf[k], ref.dh_fk("pa10", flat[k]), atol=1e-12)
    assert jaxik.link_poses(chain, q).shape == shape + (7, 4, 4)
    assert jaxik.ee_poses(chain, q).shape == shape + (1, 4, 4)


def test_jit_vmap_grad():
    chain = jaxik.load_robot("puma")
    q = jnp.asarray(chain.random_q(4, seed=8))
    f = jax.jit(lambda c, x: jaxik.fk(c, x))
    np.testing.assert_allclose(np.asarray(f(chain, q)), np.asarray(jaxik.fk(chain, q)), atol=1e-14)
    v = jax.vmap(lambda x: jaxik.jacobian(chain, x))(q)
    np.testing.assert_allclose(np.asarray(v), np.asarray(jaxik.jacobian(chain, q)), atol=1e-14)
    # grad of the end-effector height equals the z row of the geometric Jacobian
    g = jax.grad(lambda x: jaxik.fk(chain, x)[2, 3])(q[0])
    np.testing.assert_allclose(np.asarray(g), np.asarray(jaxik.jacobian(chain, q[0]))[2], atol=1e-12)


def test_no_recompile_for_new_values():
    chain = jaxik.load_robot("pa10")
    q1, q2 = chain.random_q(16, seed=9), chain.random_q(16, seed=10)
    jaxik.fk(chain, q1)
    jaxik.jacobian(chain, q1)
    n_fk, n_jac = kin._fk_core._cache_size(), kin._jac_core._cache_size()
    jaxik.fk(chain, q2)
    jaxik.jacobian(chain, q2)
    # new array parameters (limits, tool) of the same shapes do not recompile either
    chain2 = chain.with_limits(chain.lower * 0.5, chain.upper * 0.5).with_tool(ref.pose([0, 0, 0.1]))
    jaxik.fk(chain2, q2)
    assert kin._fk_core._cache_size() == n_fk
    assert kin._jac_core._cache_size() == n_jac


def test_float32_and_float64():
    chain = jaxik.load_robot("pr2_right_arm")
    q64 = chain.random_q(10, seed=11)
    T64 = jaxik.fk(chain, q64)
    T32 = jaxik.fk(chain, q64.astype(np.float32))
    J32 = jaxik.jacobian(chain, q64.astype(np.float32))
    assert T64.dtype == jnp.float64 and T32.dtype == jnp.float32 and J32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(T32), np.asarray(T64), atol=2e-6)
    np.testing.assert_allclose(np.asarray(J32), np.asarray(jaxik.jacobian(chain, q64)), atol=2e-6)
    # integer input is accepted and promoted
    assert jnp.issubdtype(jaxik.fk(chain, np.zeros(7, dtype=int)).dtype, jnp.floating)


def test_bad_q_is_rejected_with_clear_errors():
    chain = jaxik.load_robot("pa10")
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 7\)"):
        jaxik.fk(chain, np.zeros(6))
    with pytest.raises(ValueError, match=r"q must have shape"):
        jaxik.jacobian(chain, np.float64(0.0))
    q = np.zeros((2, 7)); q[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"q contains NaN.*\(1, 3\)"):
        jaxik.fk(chain, q)
    with pytest.raises(ValueError, match="unknown end-effector"):
        jaxik.fk(chain, np.zeros(7), ee="gripper")
    with pytest.raises(TypeError, match="chain must be a jaxik.Chain"):
        jaxik.fk("pa10", np.zeros(7))
    # not numbers: a ValueError naming q, never a SyntaxError from parsing a string
    for bad, match in (("0 0 0", r"q must be an array of numbers of shape \(\.\.\., 7\), got '0 0 0'"),
                       (None, "q must be an array of numbers"),
                       ([[0.0] * 7, [0.0] * 6], "q must be an array of numbers"),
                       (np.array(["0"] * 7), "q must hold real numbers, got dtype <U1"),
                       (np.zeros(7) + 1j, "q must hold real numbers, got dtype complex128")):
        with pytest.raises(ValueError, match=match):
            jaxik.fk(chain, bad)
    with pytest.raises(ValueError, match="q0 must be an array of numbers"):
        jaxik.control.track(chain, np.broadcast_to(np.eye(4), (2, 4, 4)), "0 0 0", dt=0.1)
