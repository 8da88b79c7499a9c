"""Trees, mimic joints, locked joints and the centre of mass from URDF, against Pinocchio (built
from the same URDF, mimic joints as ordinary joints driven by hand) and numpy re-derivations."""

import dataclasses
import functools

import jax
import numpy as np
import pytest

import jaxik
import jaxik.com as com_mod
from jaxik.robots import example_robot_urdf

import pinocchio as pin  # noqa: E402  (the test extra installs it and example-robot-data)

BAXTER_ALL = ("head", "l_gripper_l_finger", "l_gripper_r_finger", "r_gripper_l_finger",
              "r_gripper_r_finger")
ROBOTS = {
    "baxter_wrists": ("baxter", dict(base_link="torso", tip_link=("left_wrist", "right_wrist"))),
    "baxter_all": ("baxter", dict(tip_link=BAXTER_ALL)),
    "g1": ("g1", dict(base_link="pelvis", tip_link=(
        "left_ankle_roll_link", "right_ankle_roll_link", "left_wrist_yaw_link",
        "right_wrist_yaw_link"))),
    "panda": ("panda", dict(tip_link=("panda_leftfinger", "panda_rightfinger"))),
    "ur5": ("ur5", dict(tip_link="tool0")),
}
TOL = 1e-9


@functools.lru_cache(maxsize=None)
def chain_of(key):
    robot, kw = ROBOTS[key]
    return jaxik.Chain.from_urdf(example_robot_urdf(robot), **kw)


@functools.lru_cache(maxsize=None)
def model_of(robot):
    return pin.buildModelFromUrdf(example_robot_urdf(robot))  # mimic joints: ordinary joints


def pin_q(model, chain, q, extra=None):
    """Pinocchio's q for jaxik's q: every moving row (a mimic row at multiplier * q_leader +
    offset, computed here from the URDF values stored on the chain), plus ``extra`` joints."""
    vals = dict(extra or {})
    mult, off = np.asarray(chain.mimic_multiplier), np.asarray(chain.mimic_offset)
    for i, (nm, k) in enumerate(zip(chain.joint_names, chain.kinds)):
        if k != "fixed":
            vals[nm] = mult[i] * q[chain.q_index[i]] + off[i]
    out = pin.neutral(model)
    for nm, v in vals.items():
        jid = model.getJointId(nm)
        i0 = model.joints[jid].idx_q
        if model.nqs[jid] == 2:  # continuous joint: (cos, sin)
            out[i0:i0 + 2] = np.cos(v), np.sin(v)
        else:
            out[i0] = v
    return out


def pin_columns(model, chain):
    """For each Pinocchio velocity index: (jaxik q index, multiplier) of the row it belongs to."""
    cols = {}
    mult = np.asarray(chain.mimic_multiplier)
    for i, (nm, k) in enumerate(zip(chain.joint_names, chain.kinds)):
        if k != "fixed":
            cols[model.joints[model.getJointId(nm)].idx_v] = (chain.q_index[i], mult[i])
    return cols


def map_jacobian(model, chain, Jp):
    """Pinocchio's (m, nv) Jacobian as jaxik's (m, dof): a follower's column, scaled by its
    multiplier, adds to its leader's."""
    J = np.zeros((Jp.shape[0], chain.dof))
    for v, (j, m) in pin_columns(model, chain).items():
        J[:, j] += m * Jp[:, v]
    return J


def pin_poses(model, chain, robot_key, qp):
    data = model.createData()
    pin.framesForwardKinematics(model, data, qp)
    base = ROBOTS[robot_key][1].get("base_link")
    Tb = np.eye(4) if base is None else data.oMf[model.getFrameId(base, pin.BODY)].homogeneous
    return np.stack([np.linalg.inv(Tb) @ data.oMf[model.getFrameId(t, pin.BODY)].homogeneous
                     for t in chain.ee_names])


def pin_com(model, qp):
    """Pinocchio's centre of mass and its Jacobian, with the universe body's inertia (the root
    link and links fixed to it, which ``centerOfMass`` leaves out) added back."""
    data = model.createData()
    c = pin.centerOfMass(model, data, qp)
    Jc = pin.jacobianCenterOfMass(model, data, qp)
    M, m0, c0 = data.mass[0], model.inertias[0].mass, model.inertias[0].lever
    return (M * c + m0 * c0) / (M + m0), Jc * M / (M + m0)


@pytest.mark.parametrize("key", list(ROBOTS))
def test_fk_of_every_tip_matches_pinocchio(key):
    chain, model = chain_of(key), model_of(ROBOTS[key][0])
    tips = ROBOTS[key][1]["tip_link"]
    assert chain.ee_names == ((tips,) if isinstance(tips, str) else tips)
    q = chain.random_q((3, 2), seed=11)  # the shape the other tests use: compiled once
    T = np.asarray(jaxik.ee_poses(chain, q)).reshape(6, chain.n_ee, 4, 4)
    err = max(np.abs(T[k] - pin_poses(model, chain, key, pin_q(model, chain, x))).max()
              for k, x in enumerate(q.reshape(6, -1)))
    assert err < TOL, err


def test_tree_rows_shared_once_parents_first():
    c = chain_of("baxter_wrists")
    assert c.dof == 14 and c.n_ee == 2 and len(set(c.joint_names)) == c.n_rows
    assert all(p < i for i, p in enumerate(c.parents))
    # the left arm's path is one branch, the right arm's starts again from the torso
    assert c.active_joint_names[:7] == tuple(f"left_{j}" for j in
                                            ("s0", "s1", "e0", "e1", "w0", "w1", "w2"))
    g = chain_of("g1")
    assert g.dof == 29 and model_of("g1").nv == 29


def test_single_string_tip_is_todays_serial_chain():
    path = example_robot_urdf("ur5")
    one = jaxik.Chain.from_urdf(path, tip_link="tool0")
    tup = jaxik.Chain.from_urdf(path, tip_link=("tool0",))
    assert one.ee_names == tup.ee_names == ("tool0",) and one.is_serial
    assert jax.tree_util.tree_structure(one) == jax.tree_util.tree_structure(tup)
    np.testing.assert_array_equal(np.asarray(one.pre), np.asarray(tup.pre))


@pytest.mark.parametrize("key, with_jacobian", [("panda", True), ("ur5", False), ("g1", False)])
def test_center_of_mass_and_its_jacobian_match_pinocchio(key, with_jacobian):
    chain, model = chain_of(key), model_of(ROBOTS[key][0])
    # every moving joint of the file is on the tree, so both count the same links
    assert len(pin_columns(model, chain)) == model.nv
    q = chain.random_q((3, 2), seed=5)
    c = np.asarray(jaxik.center_of_mass(chain, q)).reshape(6, 3)
    np.testing.assert_allclose(float(com_mod.total_mass(chain)),
                               sum(i.mass for i in model.inertias), rtol=1e-12)
    J = np.asarray(jaxik.com_jacobian(chain, q)).reshape(6, 3, chain.dof) if with_jacobian \
        else None
    for k, x in enumerate(q.reshape(6, -1)):
        cp, Jp = pin_com(model, pin_q(model, chain, x))
        assert np.abs(c[k] - cp).max() < TOL
        if with_jacobian:
            assert np.abs(J[k] - map_jacobian(model, chain, Jp)).max() < TOL


def test_mimic_jacobian_against_pinocchio_autodiff_and_finite_differences():
    chain, model, ee = chain_of("panda"), model_of("panda"), "panda_rightfinger"
    assert chain.has_mimic and chain.dof == 8 and model.nv == 9
    q = chain.random_q((), seed=2)
    J = np.asarray(jaxik.jacobian(chain, q, ee=ee))
    data = model.createData()
    Jp = pin.computeFrameJacobian(model, data, pin_q(model, chain, q),
                                  model.getFrameId(ee, pin.BODY), pin.LOCAL_WORLD_ALIGNED)
    assert np.abs(J - map_jacobian(model, chain, Jp)).max() < TOL
    np.testing.assert_allclose(J, np.asarray(jaxik.jacobian_autodiff(chain, q, ee=ee)), atol=1e-12)
    h, fd = 1e-6, np.zeros((3, chain.dof))
    for j in range(chain.dof):
        dq = np.zeros(chain.dof)
        dq[j] = h
        fd[:, j] = (np.asarray(jaxik.fk(chain, q + dq, ee=ee))[:3, 3]
                    - np.asarray(jaxik.fk(chain, q - dq, ee=ee))[:3, 3]) / (2 * h)
    np.testing.assert_allclose(J[:3], fd, atol=1e-8)
    # the right finger moves only by its mimic joint: its motion is the leader's column
    lead = chain.active_joint_names.index("panda_finger_joint1")
    assert np.abs(J[:3, lead]).max() > 0.5


def _mimic_urdf(mult="-2", off="0.3"):
    def joint(name, parent, child, axis, extra, typ="revolute", xyz="0.1 0.02 0.05", rpy="0.3 0 0.2"):
        return (f'<joint name="{name}" type="{typ}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{extra}</joint>')
    lim = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'
    return ('<robot name="mimic_arm">' + "".join(f'<link name="l{i}"/>' for i in range(5))
            + joint("a", "l0", "l1", "0 0 1", lim)
            + joint("b", "l1", "l2", "0 1 0", '<limit lower="-0.2" upper="0.9" effort="1" velocity="1"/>'
                    f'<mimic joint="a" multiplier="{mult}" offset="{off}"/>')
            + joint("c", "l2", "l3", "1 0 0", '<limit lower="0" upper="0.5" effort="1" velocity="1"/>', typ="prismatic")
            + joint("d", "l3", "l4", "0.6 0.8 0", '<limit lower="-2" upper="2" effort="1" velocity="1"/>'
                    '<mimic joint="b" multiplier="0.5"/>')  # a follower of a follower
            + "</robot>")


def _rot(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return T


def _numpy_mimic_fk(qa, qc, mult=-2.0, off=0.3):
    import reference as ref
    O = ref.pose((0.1, 0.02, 0.05), (0.3, 0, 0.2))
    qb = mult * qa + off
    slide = np.eye(4)
    slide[0, 3] = qc
    return (O @ _rot((0, 0, 1), qa) @ O @ _rot((0, 1, 0), qb) @ O @ slide
            @ O @ _rot((0.6, 0.8, 0), 0.5 * qb))


def test_hand_written_mimic_chain_against_numpy():
    c = jaxik.Chain.from_urdf(_mimic_urdf())
    assert c.active_joint_names == ("a", "c") and c.mimic_rows == (-1, 0, -1, 0)
    # b = 0.3 - 2a in [-0.2, 0.9] -> a in [-0.3, 0.25]; d = 0.5 b in [-2, 2] -> no narrowing
    np.testing.assert_allclose(c.lower, [-0.3, 0.0])
    np.testing.assert_allclose(c.upper, [0.25, 0.5])
    q = c.random_q(5, seed=4)
    T = np.asarray(jaxik.fk(c, q))
    for k in range(5):
        np.testing.assert_allclose(T[k], _numpy_mimic_fk(*q[k]), atol=1e-12)
    J = np.asarray(jaxik.jacobian(c, q))
    np.testing.assert_allclose(J, np.asarray(jaxik.jacobian_autodiff(c, q)), atol=1e-12)
    # and against Pinocchio on the same text (the followers driven by hand)
    model = pin.buildModelFromXML(_mimic_urdf())
    data = model.createData()
    for k in range(5):
        qp = pin_q(model, c, q[k])
        pin.framesForwardKinematics(model, data, qp)
        fid = model.getFrameId("l4", pin.BODY)
        assert np.abs(T[k] - data.oMf[fid].homogeneous).max() < TOL
        Jp = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)
        assert np.abs(J[k] - map_jacobian(model, c, Jp)).max() < TOL


def test_mimic_factors_are_arrays_no_recompile():
    c = jaxik.Chain.from_urdf(_mimic_urdf())
    q = np.array([0.1, 0.2])
    jaxik.fk(c, q)
    import jaxik.kinematics as kin
    n = kin._fk_core._cache_size()
    c2 = jaxik.Chain.from_urdf(_mimic_urdf(mult="1.5", off="-0.1"))
    T2 = np.asarray(jaxik.fk(c2, q))
    assert kin._fk_core._cache_size() == n
    np.testing.assert_allclose(T2, _numpy_mimic_fk(0.1, 0.2, 1.5, -0.1), atol=1e-12)


def test_locked_joints_make_a_reduced_model():
    model = model_of("baxter")
    lock = {"left_e1": 0.7, "right_w2": -0.3, "left_w0": 1.1}
    c = jaxik.Chain.from_urdf(example_robot_urdf("baxter"), base_link="torso",
                              tip_link=("left_wrist", "right_wrist"), locked=lock)
    assert c.dof == 11 and not set(lock) & set(c.active_joint_names)
    q = c.random_q(4, seed=8)
    T = np.asarray(jaxik.ee_poses(c, q))
    for k in range(4):
        ref = pin_poses(model, c, "baxter_wrists", pin_q(model, c, q[k], extra=lock))
        assert np.abs(T[k] - ref).max() < TOL
    # locking a mimic leader locks its followers: the panda's fingers become fixed
    p = jaxik.Chain.from_urdf(example_robot_urdf("panda"), tip_link=ROBOTS["panda"][1]["tip_link"],
                              locked={"panda_finger_joint1": 0.03})
    assert p.dof == 7 and not p.has_mimic
    qp = p.random_q((), seed=1)
    Tp = np.asarray(jaxik.ee_poses(p, qp))
    Tr = pin_poses(model_of("panda"), p, "panda", pin_q(model_of("panda"), p, qp, extra={
        "panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}))
    assert np.abs(Tp - Tr).max() < TOL


def test_jit_vmap_grad_on_a_tree():
    c = chain_of("panda")  # two tips and a mimic finger
    q = c.random_q((3, 2), seed=3)
    Ts = np.asarray(jaxik.ee_poses(c, q))
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(lambda x: jaxik.ee_poses(c, x)))(q)),
                               Ts, atol=1e-14)
    np.testing.assert_allclose(np.asarray(jaxik.fk(c, q[1, 0], ee="panda_rightfinger")),
                               Ts[1, 0, 1], atol=1e-14)
    com = jaxik.center_of_mass(c, q)
    assert com.shape == (3, 2, 3)
    # jit of vmap of grad: the CoM's height and the right finger's y, against the Jacobians
    qf = q.reshape(6, c.dof)
    g = jax.jit(jax.vmap(jax.grad(lambda x: jaxik.center_of_mass(c, x)[2])))(qf)
    np.testing.assert_allclose(np.asarray(g).reshape(3, 2, -1),
                               np.asarray(jaxik.com_jacobian(c, q))[:, :, 2], atol=1e-14)
    gt = np.asarray(jax.jit(jax.vmap(jax.grad(lambda x: jaxik.ee_poses(c, x)[1, 1, 3])))(qf))
    for k in range(6):
        np.testing.assert_allclose(gt[k], np.asarray(jaxik.jacobian(c, qf[k], ee=1))[1],
                                   atol=1e-12)
    # new masses and base (array fields): no recompile, values follow. All the mass on the
    # right finger: the CoM is that link's centre, placed by Pinocchio
    n = com_mod._com_core._cache_size()
    b = c.body_names.index("panda_rightfinger")
    heavier = dataclasses.replace(c, masses=np.eye(len(c.body_rows))[b])
    model = model_of("panda")
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin_q(model, c, q[2, 1]))
    ref = data.oMf[model.getFrameId("panda_rightfinger", pin.BODY)].act(np.asarray(c.coms)[b])
    np.testing.assert_allclose(np.asarray(jaxik.center_of_mass(heavier, q))[2, 1], ref,
                               atol=1e-12)
    T = np.eye(4)
    T[:3, :3] = _rot((1, 2, 3), 0.7)[:3, :3]
    T[:3, 3] = [0.5, -1.0, 2.0]
    np.testing.assert_allclose(np.asarray(jaxik.center_of_mass(c.with_base(T), q)),
                               np.asarray(com) @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    assert com_mod._com_core._cache_size() == n


def test_solve_round_trip_with_a_mimic_joint():
    # two variables driving four joints (b = 0.3 - 2 a, d = b / 2): targets from FK
    c = jaxik.Chain.from_urdf(_mimic_urdf())
    q = c.random_q(16, seed=21)
    T = np.asarray(jaxik.fk(c, q))
    res = jaxik.solve(c, T)
    assert np.asarray(res.success).all()
    qs = np.asarray(res.q)
    assert np.all(qs >= c.lower - 1e-12) and np.all(qs <= c.upper + 1e-12)
    Tq = np.asarray(jaxik.fk(c, qs))  # every claim re-checked by forward kinematics
    assert np.abs(Tq[:, :3, 3] - T[:, :3, 3]).max() < 1e-6
    assert np.abs(Tq[:, :3, :3] - T[:, :3, :3]).max() < 1e-6


def test_clear_errors():
    path = example_robot_urdf("panda")
    with pytest.raises(ValueError, match="unknown tip_link 'hand'"):
        jaxik.Chain.from_urdf(path, tip_link=("panda_leftfinger", "hand"))
    with pytest.raises(ValueError, match=r"locked joint 'elbow' \(argument locked\) is not a "
                                         r"moving joint of the chain"):
        jaxik.Chain.from_urdf(path, tip_link="panda_hand", locked={"elbow": 0.1})
    with pytest.raises(ValueError, match=r"locked value 9 of joint 'panda_joint1' \(argument "
                                         r"locked\) must be a number inside its limits"):
        jaxik.Chain.from_urdf(path, tip_link="panda_hand", locked={"panda_joint1": 9})
    with pytest.raises(ValueError, match=r"joint 'panda_finger_joint2' mimics "
                                         r"'panda_finger_joint1', which is not a joint of the chain"):
        jaxik.Chain.from_urdf(path, tip_link="panda_rightfinger")
    with pytest.raises(ValueError, match="more than once"):
        jaxik.Chain.from_urdf(path, tip_link=("panda_leftfinger", "panda_leftfinger"))
    with pytest.raises(ValueError, match=r"chain 'pa10' has no link masses"):
        jaxik.center_of_mass(jaxik.load_robot("pa10"), np.zeros(7))
    with pytest.raises(ValueError, match="unknown example-robot-data robot 'baxtr'"):
        example_robot_urdf("baxtr")


def test_seed_bank_host_fk_honours_mimic_couplings():
    from jaxik.multistart import pool_bank
    c = jaxik.Chain.from_urdf(_mimic_urdf())
    q = c.random_q(4, seed=0)
    np.testing.assert_allclose(pool_bank._np_ee_poses(c, q, 0), np.asarray(jaxik.fk(c, q)),
                               atol=1e-12)
