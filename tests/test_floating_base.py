"""The floating base (``Chain.with_floating_base``, ``from_urdf(..., floating_base=True)``):
against Pinocchio's free-flyer models of example-robot-data robots (the FK of every tip and the
centre of mass), a numpy re-derivation ``F(x, y, z, yaw, pitch, roll) @ fk_fixed``, Jacobians
against autodiff and finite differences, the errors, and IK round trips."""

import functools

import jax
import numpy as np
import pytest

import jaxik
from jaxik.floating import FLOATING_BASE_RANGE
from jaxik.multistart import pool_bank
from jaxik.robots import example_robot_urdf
import reference as ref
from test_tree_urdf import ROBOTS, chain_of, pin_columns, pin_com, pin_q

import pinocchio as pin  # noqa: E402  (a test dependency, as in test_tree_urdf)

TOL = 1e-9
VIRTUAL = ("x", "y", "z", "yaw", "pitch", "roll")
PIN_ROBOTS = ("g1", "panda")   # a humanoid tree (bodies on the pelvis), an arm with a mimic
ROOT_LINK = {"g1": "pelvis", "panda": "panda_link0"}


@functools.lru_cache(maxsize=None)
def floating_of(key):
    robot, kw = ROBOTS[key]
    return jaxik.Chain.from_urdf(example_robot_urdf(robot), floating_base=True, **kw)


@functools.lru_cache(maxsize=None)
def free_flyer(robot):
    return pin.buildModelFromUrdf(example_robot_urdf(robot), pin.JointModelFreeFlyer())


def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def base_pose(qb):
    """``Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)`` in numpy."""
    T = np.eye(4)
    T[:3, :3] = _rot("z", qb[3]) @ _rot("y", qb[4]) @ _rot("x", qb[5])
    T[:3, 3] = qb[:3]
    return T


def pin_q_floating(model, fixed, q):
    """Pinocchio's free-flyer configuration [x, y, z, qx, qy, qz, qw, joints] for jaxik's q."""
    qp = pin_q(model, fixed, q[6:])
    qp[:3] = q[:3]
    qp[3:7] = pin.Quaternion(base_pose(q)[:3, :3]).coeffs()   # (x, y, z, w)
    return qp


@pytest.mark.parametrize("key", PIN_ROBOTS)
def test_fk_of_every_tip_and_com_match_pinocchio_free_flyer(key):
    chain, fixed, model = floating_of(key), chain_of(key), free_flyer(ROBOTS[key][0])
    assert chain.dof == fixed.dof + 6 and len(pin_columns(model, fixed)) + 6 == model.nv
    assert chain.active_joint_names == tuple(f"floating_base_{s}" for s in VIRTUAL) \
        + fixed.active_joint_names
    base = ROOT_LINK[key]                 # the link Pinocchio's root joint moves
    assert chain.link_names[5] == base and chain.row_of_link(base) == 5
    q = chain.random_q((3, 2), seed=7).reshape(6, -1)
    q[:, 4] = np.linspace(-1.5, 1.5, 6)   # pitch across its range, near the gimbal lock too
    # the floating link as one more end-effector (one program, not link_poses as well)
    with_base = chain.with_end_effectors([(n, r, None) for n, r in zip(chain.ee_names,
                                                                      chain.ee_rows)]
                                         + [("base", base, None)])
    T = np.asarray(jaxik.ee_poses(with_base, q))
    c = np.asarray(jaxik.center_of_mass(chain, q))
    data = model.createData()
    for k, x in enumerate(q):
        qp = pin_q_floating(model, fixed, x)
        pin.framesForwardKinematics(model, data, qp)
        ref = np.stack([data.oMf[model.getFrameId(t, pin.BODY)].homogeneous
                        for t in chain.ee_names + (base,)])
        assert np.abs(T[k] - ref).max() < TOL
        assert np.abs(c[k] - pin_com(model, qp)[0]).max() < TOL


def dh_frames(name, q):
    """Link frames of a bundled standard-DH robot (thesis eq. 2.1), from its data file."""
    d = ref.load(name)
    assert d["convention"] == "standard"
    ka, kl = ref.ANG[d["angle_unit"]], ref.LEN[d["length_unit"]]
    T, out = np.eye(4), []
    for r, x in zip(d["rows"], q):
        T = T @ ref.dh_standard(r["theta"] * ka + x, r["alpha"] * ka, r["a"] * kl, r["d"] * kl)
        out.append(T)
    return out


def test_numpy_rederivation_with_base_tool_points_and_rows_on_the_base():
    B = ref.pose([0.3, -0.2, 0.5], [1.1, -0.3, 0.4])
    tool = ref.pose([0.0, 0.02, 0.1], [-0.3, 0.1, 0.2])
    puma = jaxik.load_robot("puma")
    fixed = (puma.with_base(B)
             .with_end_effectors([("ee", 5, puma.tools[0]), ("on_base", "base", tool)])
             .with_points([("p_base", -1, [0.1, 0.2, 0.3]), ("p2", 2, [0.0, -0.1, 0.05])]))
    chain = fixed.with_floating_base("mobile")
    assert chain.floating_base == "mobile" and fixed.floating_base == ""
    assert chain.parents[:7] == (-1, 0, 1, 2, 3, 4, 5) and chain.parents[7:] == tuple(
        p + 6 for p in fixed.parents[1:])
    assert chain.ee_rows == (11, 5) and chain.point_rows == (5, 8)
    assert chain.limited == (False,) * 6 + fixed.limited
    np.testing.assert_array_equal(chain.lower[6:], fixed.lower)
    np.testing.assert_array_equal(chain.upper[:6], [FLOATING_BASE_RANGE] * 3 + [np.inf] * 3)
    np.testing.assert_array_equal(np.asarray(chain.base), np.eye(4))
    q = chain.random_q((3, 2), seed=3)
    W = ref.pose([1.0, 2.0, 0.0], [0.0, 0.0, 0.5])   # the new base: the world frame of F
    Ts = np.asarray(jaxik.ee_poses(chain, q)).reshape(6, 2, 4, 4)
    Tw = np.asarray(jaxik.ee_poses(chain.with_base(W), q)).reshape(6, 2, 4, 4)
    P = np.asarray(jaxik.task_points(chain, q)).reshape(6, 2, 3)
    L = np.asarray(jaxik.link_poses(chain, q)).reshape(6, chain.n_rows, 4, 4)
    tool_ee = np.asarray(puma.tools[0])
    for k, x in enumerate(q.reshape(6, -1)):
        F = base_pose(x[:6])
        fr = [B @ X for X in dh_frames("puma", x[6:])]
        np.testing.assert_allclose(fr[-1] @ tool_ee, B @ ref.dh_fk("puma", x[6:]), atol=1e-12)
        assert np.abs(Ts[k] - np.stack([F @ fr[-1] @ tool_ee, F @ B @ tool])).max() < 1e-12
        assert np.abs(Tw[k] - W @ Ts[k]).max() < 1e-12
        pts = [F @ B @ [0.1, 0.2, 0.3, 1], F @ fr[2] @ [0.0, -0.1, 0.05, 1]]
        assert np.abs(P[k] - np.stack(pts)[:, :3]).max() < 1e-12
        assert np.abs(L[k, 5] - F).max() < 1e-12
        assert np.abs(L[k, 6:] - np.stack([F @ X for X in fr])).max() < 1e-12


def test_jacobians_and_com_gradient_under_jit_and_vmap():
    chain = floating_of("panda")   # a mimic finger: leader rows shifted by six
    fixed = chain_of("panda")
    assert chain.mimic_rows == (-1,) * 6 + tuple(r + 6 if r >= 0 else -1
                                                 for r in fixed.mimic_rows)
    assert 5 in chain.body_rows and -1 not in chain.body_rows
    n = chain.dof
    q = chain.random_q((3, 2), seed=9).reshape(6, n)   # the Pinocchio test's shape
    T, J = (np.asarray(a) for a in jaxik.fk_and_jacobian(chain, q, ee=1))
    # central differences of the position: all 6 x 2 n configurations in one batch
    h, E = 1e-6, np.eye(n)
    X = np.concatenate([q[:, None] + h * E, q[:, None] - h * E], axis=1).reshape(-1, n)
    p = np.asarray(jaxik.fk(chain, X, ee=1))[:, :3, 3].reshape(6, 2, n, 3)
    np.testing.assert_allclose(J[:, :3], ((p[:, 0] - p[:, 1]) / (2 * h)).transpose(0, 2, 1),
                               atol=1e-8)
    # the gradient of a fixed projection a . c(q) of the centre of mass, under jit and vmap
    a = np.array([0.3, -0.5, 0.8])
    c = np.asarray(jaxik.center_of_mass(chain, q))
    g = np.asarray(jax.jit(jax.vmap(jax.grad(lambda y: jaxik.center_of_mass(chain, y) @ a)))(q))
    Xc = np.concatenate([q[0] + h * E, q[0] - h * E, q[:(-2 * n) % 6]])   # batches of 6:
    cc = np.concatenate([np.asarray(jaxik.center_of_mass(chain, b))      # compiled once
                         for b in Xc.reshape(-1, 6, n)]) @ a
    np.testing.assert_allclose(g[0], (cc[:n] - cc[n:2 * n]) / (2 * h), atol=1e-8)
    for k, x in enumerate(q):
        # the base columns by hand: translations 1:1; the angle rates about z, Rz y, Rz Ry x
        Rz, Ry = _rot("z", x[3]), _rot("y", x[4])
        w = np.stack([[0, 0, 1], Rz[:, 1], (Rz @ Ry)[:, 0]], axis=1)
        np.testing.assert_allclose(J[k, :3, :3], np.eye(3), atol=1e-13)
        np.testing.assert_allclose(J[k, :3, 3:6], np.cross(w.T, T[k, :3, 3] - x[:3]).T,
                                   atol=1e-12)
        np.testing.assert_allclose(g[k, :3], a, atol=1e-13)
        np.testing.assert_allclose(g[k, 3:6], np.cross(w.T, c[k] - x[:3]) @ a, atol=1e-12)
        np.testing.assert_allclose(J[k, 3:, :3], 0, atol=0)
        np.testing.assert_allclose(J[k, 3:, 3:6], w, atol=1e-15)


def test_random_starts_of_the_unbounded_base_are_finite_and_nominal():
    chain = jaxik.load_robot("puma").with_floating_base()
    lo, hi = chain.nominal_limits()
    np.testing.assert_array_equal(lo[:6], [-1, -1, -1, -np.pi, -np.pi, -np.pi])
    for a, b in (pool_bank.start_range(chain, np.float64),
                 pool_bank._np_start_range(chain, np.dtype("float32"))):
        np.testing.assert_allclose(np.asarray(a), lo, rtol=1e-7)
        np.testing.assert_allclose(np.asarray(b), hi, rtol=1e-7)
    for qb in (jaxik.kdtree.random_configurations(chain, 2000, seed=1),   # kd-tree bank
               np.asarray(pool_bank.host_bank(chain, 0, np.float64, 0, 256)[0])):  # pool's
        assert np.isfinite(qb).all() and np.abs(qb[:, :3]).max() <= FLOATING_BASE_RANGE
        assert np.abs(qb[:, :3]).max() > 0.9 * FLOATING_BASE_RANGE
        assert np.abs(qb[:, 3:6]).max() > 0.9 * np.pi


def test_solve_round_trip_on_a_floating_arm():
    chain = jaxik.load_robot("puma").with_floating_base()
    q = chain.random_q(8, seed=31)
    q[:, :3] *= 2.0   # some targets outside the nominal +-1 m of the random starts
    T = np.asarray(jaxik.fk(chain, q))
    res = jaxik.solve(chain, T)
    assert np.asarray(res.success).all()
    qs = np.asarray(res.q)
    assert np.isfinite(qs).all()
    Tq = np.asarray(jaxik.fk(chain, qs))   # every claim re-checked by forward kinematics
    assert np.abs(Tq[:, :3, 3] - T[:, :3, 3]).max() < 1e-6
    assert np.abs(Tq[:, :3, :3] - T[:, :3, :3]).max() < 1e-6


def test_clear_errors():
    chain = jaxik.load_robot("puma").with_floating_base()
    for name in ("floating_base", "other"):
        with pytest.raises(ValueError, match=r"chain 'puma' already has a floating base "
                                             r"'floating_base'"):
            chain.with_floating_base(name)
    path = example_robot_urdf("ur5")
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match=r"floating_base must be True or False, got "):
            jaxik.Chain.from_urdf(path, tip_link="tool0", floating_base=bad)
    with pytest.raises(ValueError, match=r"name 'joint': .*\['joint_x'\] are already"):
        jaxik.Chain.from_joints([jaxik.JointSpec("joint_x", "revolute", -1, np.eye(4),
                                                 np.eye(4))]).with_floating_base("joint")
    with pytest.raises(ValueError, match="name .* must be a non-empty string"):
        jaxik.load_robot("puma").with_floating_base("")
