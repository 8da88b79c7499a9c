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


def test_directory_is_named_as_a_directory(tmp_path):
    with pytest.raises(ValueError, match=r"URDF path '.*' is a directory, not a URDF file"):
        jaxik.Chain.from_urdf(str(tmp_path))
    with pytest.raises(ValueError, match="does not exist"):
        jaxik.Chain.from_urdf(str(tmp_path / "absent.urdf"))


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


def _robot(*parts):
    return '<robot name="t">' + "".join(parts) + "</robot>"


def _links(*names):
    return "".join(f'<link name="{n}"/>' for n in names)


def _joint(name, parent, child, type_="revolute", extra='<limit lower="-1" upper="1"/>',
           origin='<origin xyz="0.1 0 0"/>'):
    return (f'<joint name="{name}" type="{type_}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{origin}<axis xyz="0 0 1"/>{extra}</joint>')


ARM = _links("b", "l1", "l2") + _joint("j1", "b", "l1") + _joint("j2", "l1", "l2")


def _planar_fk(q):
    """Two z-revolute joints, each 0.1 m along x from the previous frame (numpy reference)."""
    T = np.eye(4)
    for v in q:
        T = T @ ref.pose((0.1, 0, 0)) @ ref.pose(rpy_=(0, 0, v))
    return T


@pytest.mark.parametrize("extra", [
    # a floating joint, a second root, a planar joint and a mimic joint off the chain
    _links("world", "cam") + '<joint name="float" type="floating"><parent link="world"/>'
                             '<child link="cam"/></joint>',
    _links("other_root"),
    _links("slide") + '<joint name="pl" type="planar"><parent link="l1"/><child link="slide"/></joint>',
    _links("finger") + _joint("fj", "l2", "finger", extra='<limit lower="0" upper="1"/>'
                                                          '<mimic joint="j2" multiplier="2"/>'),
    # off the chain, malformed numbers do not matter either
    _links("bad") + _joint("bj", "b", "bad", origin='<origin xyz="zero 0 0"/>'),
    # a closed loop elsewhere in the file
    _links("p", "q") + _joint("pq", "p", "q") + _joint("qp", "q", "p"),
])
def test_parts_off_the_chain_do_not_matter(extra):
    chain = jaxik.Chain.from_urdf(_robot(ARM, extra), base_link="b", tip_link="l2")
    assert chain.active_joint_names == ("j1", "j2")
    q = np.array([0.3, -0.7])
    np.testing.assert_allclose(np.asarray(jaxik.fk(chain, q)), _planar_fk(q), atol=1e-12)


def test_default_base_is_the_root_above_the_tip():
    text = _robot(ARM, _links("world", "cam"),
                  '<joint name="float" type="floating"><parent link="world"/><child link="cam"/></joint>')
    assert jaxik.Chain.from_urdf(text, tip_link="l2").active_joint_names == ("j1", "j2")
    with pytest.raises(ValueError, match=r"2 root links \['b', 'world'\]"):
        jaxik.Chain.from_urdf(text)
    assert jaxik.Chain.from_urdf(text, base_link="b").ee_names == ("l2",)


def test_mimic_joint_follows_its_leader_and_narrows_its_limits():
    text = _robot(_links("b", "l1", "l2"), _joint("j1", "b", "l1"),
                  _joint("j2", "l1", "l2", extra='<limit lower="-1" upper="1"/>'
                                                 '<mimic joint="j1" multiplier="-1" offset="0.5"/>'))
    c = jaxik.Chain.from_urdf(text)
    assert c.dof == 1 and c.active_joint_names == ("j1",) and c.n_rows == 2
    # j2 = 0.5 - j1 in [-1, 1]  <=>  j1 in [-0.5, 1.5], intersected with j1's own [-1, 1]
    np.testing.assert_allclose([c.lower[0], c.upper[0]], [-0.5, 1.0])
    q = np.array([0.3])
    np.testing.assert_allclose(np.asarray(jaxik.fk(c, q)), _planar_fk([0.3, 0.5 - 0.3]), atol=1e-12)
    # the part before the follower is a chain of its own
    assert jaxik.Chain.from_urdf(text, tip_link="l1").active_joint_names == ("j1",)


@pytest.mark.parametrize("text, kwargs, match", [
    (_robot(_links("a", "b"), '<joint type="fixed"><parent link="a"/><child link="b"/></joint>'), {},
     "<joint> number 1 has no name"),
    (_robot(_links("a", "b"), '<joint name="j"><parent link="a"/><child link="b"/></joint>'), {},
     "<joint name='j'> has no type"),
    (_robot(_links("a", "b"), '<joint name="j" type="fixed"><child link="b"/></joint>'), {},
     r"<joint name='j'> needs <parent link=...>"),
    (_robot(_links("a", "b"), '<joint name="j" type="fixed"><parent link="a"/><child/></joint>'), {},
     r"<joint name='j'> needs <child link=...>"),
    (_robot('<link/>'), {}, "<link> number 1 has no name"),
    (_robot(_links("a", "a")), {}, r"duplicate <link> names \['a'\]"),
    (_robot(_links("a", "b", "c"), _joint("j", "a", "b"), _joint("j", "b", "c")), {},
     "duplicate <joint name='j'>"),
    (_robot(), {}, "no <link> elements"),
    (_robot(_links("a", "b"), _joint("j", "a", "b", extra='<limit lower="-1" upper="x"/>')), {},
     r"<joint name='j'> <limit upper> must be 1 numbers"),
    (_robot(_links("a", "b"), _joint("j", "a", "b", extra='<limit lower="nan" upper="1"/>')), {},
     r"<limit lower> must be 1 finite numbers"),
    (_robot(_links("a", "b"), _joint("j", "a", "b", origin='<origin rpy="0 0"/>')), {},
     r"<joint name='j'> <origin rpy> must be 3"),
    (_robot(_links("a", "b"), _joint("j", "a", "b").replace('xyz="0 0 1"', 'xyz="0 0 0"')), {},
     r"<axis xyz> must be non-zero"),
    # a cycle through the chain, two parents of a chain link
    (_robot(_links("a", "b", "c"), _joint("ab", "a", "b"), _joint("bc", "b", "c"), _joint("ca", "c", "a")),
     {"tip_link": "c"}, "form a cycle"),
    (_robot(_links("a", "b", "c"), _joint("ab", "a", "b"), _joint("cb", "c", "b")),
     {"base_link": "a", "tip_link": "b"}, r"link 'b' on the chain has more than one parent joint \['ab', 'cb'\]"),
    (_robot(_links("a", "b"), _joint("j", "a", "b", type_="fixed")), {}, "only fixed joints"),
    (_robot(_links("a", "b"), _joint("j", "a", "b")), {"tip_link": 3}, "unknown tip_link 3"),
    (b"\x00\x01", {}, "does not exist"),
    (42, {}, "URDF must be given as XML text"),
])
def test_malformed_urdf_names_the_element(text, kwargs, match):
    with pytest.raises(ValueError, match=match):
        jaxik.Chain.from_urdf(text, **kwargs)


def test_urdf_limits_default_to_zero_as_the_spec_says():
    text = _robot(_links("a", "b"), _joint("j", "a", "b", extra='<limit upper="0.5"/>'))
    c = jaxik.Chain.from_urdf(text)
    assert c.lower[0] == 0.0 and c.upper[0] == 0.5 and c.limited == (True,)
