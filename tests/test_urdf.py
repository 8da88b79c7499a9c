import numpy as np
import pytest

import jaxik

import reference as ref

# PA10 (thesis Table 6.3, modified DH) written as a URDF by hand: joint i's origin is
# Trans_z(d_{i-1}) Trans_x(a_{i-1}) Rot_x(alpha_{i-1}); a fixed joint carries d_7 to the flange.
# The links carry inertial/visual origins that must not be read as joint origins.
_ALPHA = [0, -90, 90, -90, 90, -90, 90]
_D = [0.0, 0.0, 0.45, 0.0, 0.5, 0.0, 0.08]
_LIM = [177, 91, 174, 137, 180, 165, 180]


def pa10_urdf():
    links = ['<link name="base_link"><inertial><origin xyz="9 9 9" rpy="1 2 3"/>'
             '<mass value="1"/></inertial></link>']
    joints = []
    prev = "base_link"
    for i in range(7):
        child = f"link{i + 1}"
        links.append(f'<link name="{child}"><visual><origin xyz="0.3 -0.2 0.1" rpy="0.5 0 0"/>'
                     f'<geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>')
        dz = _D[i - 1] if i > 0 else 0.0
        lim = np.deg2rad(_LIM[i])
        joints.append(
            f'<joint name="j{i + 1}" type="revolute"><parent link="{prev}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {dz}" rpy="{np.deg2rad(_ALPHA[i])} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="{-lim}" upper="{lim}" effort="1" velocity="1"/></joint>')
        prev = child
    links.append('<link name="flange"/>')
    joints.append(f'<joint name="flange_joint" type="fixed"><parent link="{prev}"/>'
                  f'<child link="flange"/><origin xyz="0 0 {_D[6]}"/></joint>')
    return '<?xml version="1.0"?>\n<robot name="pa10_urdf">' + "".join(links + joints) + "</robot>"


def test_urdf_and_dh_descriptions_agree():
    dh = jaxik.load_robot("pa10")
    urdf = jaxik.Chain.from_urdf(pa10_urdf())
    assert urdf.dof == 7 and urdf.n_rows == 8 and urdf.ee_names == ("flange",)
    np.testing.assert_allclose(urdf.lower, dh.lower, atol=1e-12)
    np.testing.assert_allclose(urdf.upper, dh.upper, atol=1e-12)
    q = dh.random_q(50, seed=3)
    np.testing.assert_allclose(np.asarray(jaxik.fk(urdf, q)), np.asarray(jaxik.fk(dh, q)), atol=1e-12)
    np.testing.assert_allclose(np.asarray(jaxik.jacobian(urdf, q)), np.asarray(jaxik.jacobian(dh, q)),
                               atol=1e-12)


def test_urdf_from_path_and_sub_chain(tmp_path):
    p = tmp_path / "pa10.urdf"
    p.write_text(pa10_urdf())
    full = jaxik.Chain.from_urdf(str(p))
    sub = jaxik.Chain.from_urdf(p, base_link="link2", tip_link="link5")
    assert sub.dof == 3 and sub.active_joint_names == ("j3", "j4", "j5")
    q = full.random_q((), seed=1)
    L = np.asarray(jaxik.link_poses(full, q))
    expect = np.linalg.inv(L[1]) @ L[4]  # link5 in the frame of link2
    np.testing.assert_allclose(np.asarray(jaxik.fk(sub, q[2:5])), expect, atol=1e-12)


def _rodrigues(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return T


def test_arbitrary_axes_continuous_and_prismatic():
    axes = [(0, 0, -1), (1, 0, 0), (0.3, -0.5, 0.8), (0, 1, 0)]
    types = ["continuous", "revolute", "prismatic", "revolute"]
    origins = [((0.1, 0, 0.2), (0, 0, 0)), ((0, 0.3, 0), (0.2, -0.4, 1.1)),
               ((0.05, 0.05, 0.4), (1.0, 0.3, -0.7)), ((0, 0, 0.25), (0, np.pi / 2, 0))]
    body = ['<link name="l0"/>']
    for i, (ax, ty, (xyz, rpy)) in enumerate(zip(axes, types, origins)):
        body.append(f'<link name="l{i + 1}"/>')
        lim = '' if ty == "continuous" else '<limit lower="-1" upper="1.5"/>'
        body.append(f'<joint name="j{i}" type="{ty}"><parent link="l{i}"/><child link="l{i + 1}"/>'
                    f'<origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>'
                    f'<axis xyz="{" ".join(map(str, ax))}"/>{lim}</joint>')
    chain = jaxik.Chain.from_urdf('<robot name="t">' + "".join(body) + "</robot>")
    assert chain.lower[0] == -np.inf and chain.upper[0] == np.inf
    assert chain.limited == (False, True, True, True)
    q = np.array([0.7, -0.4, 0.3, 1.2])
    T = np.eye(4)
    for i, (ax, ty, (xyz, rpy)) in enumerate(zip(axes, types, origins)):
        T = T @ ref.pose(xyz, rpy)
        if ty == "prismatic":
            M = np.eye(4); M[:3, 3] = q[i] * np.asarray(ax) / np.linalg.norm(ax)
        else:
            M = _rodrigues(ax, q[i])
        T = T @ M
    np.testing.assert_allclose(np.asarray(jaxik.fk(chain, q)), T, atol=1e-12)


TWO_LEAVES = ('<robot name="y"><link name="b"/><link name="l"/><link name="r"/>'
              '<joint name="jl" type="fixed"><parent link="b"/><child link="l"/></joint>'
              '<joint name="jr" type="continuous"><parent link="b"/><child link="r"/></joint></robot>')


@pytest.mark.parametrize("text, kwargs, match", [
    ("<robot name='x'><link name='a'>", {}, "malformed URDF: XML parse error"),
    ("<model/>", {}, "root element must be <robot>"),
    (TWO_LEAVES, {}, r"several leaf links \['l', 'r'\]"),
    (TWO_LEAVES, {"tip_link": "hand"}, "unknown tip_link 'hand'"),
    (TWO_LEAVES, {"base_link": "torso"}, "unknown base_link 'torso'"),
    (TWO_LEAVES, {"base_link": "l", "tip_link": "r"}, "not a descendant"),
    ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
     '<parent link="a"/><child link="b"/><limit lower="1" upper="-1"/></joint></robot>', {},
     "lower limit 1.0 is greater than upper"),
    ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
     '<parent link="a"/><child link="b"/></joint></robot>', {}, "needs <limit"),
    ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="floating">'
     '<parent link="a"/><child link="b"/></joint></robot>', {}, "'floating' is not supported"),
    ('<robot name="x"><link name="a"/><joint name="j" type="fixed"><parent link="a"/>'
     '<child link="c"/></joint></robot>', {}, "unknown link 'c'"),
    ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="fixed">'
     '<parent link="a"/><child link="b"/><origin xyz="0 zero 0"/></joint></robot>', {}, "origin xyz"),
    ("/no/such/file.urdf", {}, "does not exist"),
])
def test_malformed_urdf_errors(text, kwargs, match):
    with pytest.raises(ValueError, match=match):
        jaxik.Chain.from_urdf(text, **kwargs)


def test_urdf_tip_selection_on_tree():
    chain = jaxik.Chain.from_urdf(TWO_LEAVES, tip_link="r")
    assert chain.dof == 1 and chain.ee_names == ("r",)
