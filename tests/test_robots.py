import numpy as np
import pytest

import jaxik

import reference as ref

EXPECTED = {  # name: (dof, rows)
    "puma": (6, 6), "pa10": (7, 7), "exo": (9, 15), "pr2_right_arm": (7, 7), "pr2_left_arm": (7, 7),
    "pr2": (18, 18), "pr2_right_arm_free_base": (11, 11), "pr2_left_arm_free_base": (11, 11),
    "panda": (7, 7), "ur5": (6, 6), "ur5e": (6, 6), "iiwa14": (7, 7),
    "pr2_right_arm_magiks": (7, 7),
}


def test_bundled_robot_list_and_sizes():
    assert set(jaxik.robot_names()) == set(EXPECTED)
    for name, (dof, rows) in EXPECTED.items():
        c = jaxik.load_robot(name)
        assert (c.dof, c.n_rows) == (dof, rows), name
        info = jaxik.robot_info(name)
        assert info["source"], f"{name} data file must state its source"
        assert np.all(c.lower <= c.upper)


def test_exo_has_six_fixed_rows_and_one_prismatic():
    c = jaxik.load_robot("exo")
    assert c.kinds.count("fixed") == 6 and c.kinds.count("prismatic") == 1
    np.testing.assert_allclose(c.upper[2], 0.2)


def test_aliases():
    assert jaxik.load_robot("PUMA560") is jaxik.load_robot("puma")
    assert jaxik.load_robot("pr2_arm").name == "pr2_right_arm"
    assert jaxik.load_robot("franka_panda").name == "panda"
    assert jaxik.load_robot("UR5e").name == "ur5e" and jaxik.load_robot("ur5_e").name == "ur5e"


@pytest.mark.parametrize("name, near", [("ur5x", "ur5"), ("pumaa", "puma"), ("pana", "panda"),
                                        ("iiwa7", "iiwa")])
def test_unknown_robot_names_the_nearest(name, near):
    with pytest.raises(ValueError, match=rf"unknown robot '{name}'; nearest: \['{near}"):
        jaxik.load_robot(name)
    with pytest.raises(ValueError, match="robot name must be a string"):
        jaxik.load_robot(5)


def test_ur5e_matches_the_published_dh_table():
    """Universal Robots' published UR5e table (standard DH), re-derived here in numpy."""
    d = [0.1625, 0, 0, 0.1333, 0.0997, 0.0996]
    a = [0, -0.425, -0.3922, 0, 0, 0]
    alpha = [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    c = jaxik.load_robot("ur5e")
    assert c.active_joint_names == ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1",
                                    "wrist_2", "wrist_3")
    np.testing.assert_allclose(c.upper, np.full(6, 2 * np.pi))
    qs = np.vstack([np.zeros(6), np.full(6, 0.5), c.random_q(4, seed=7)])
    for q in qs:
        T = np.eye(4)
        for i in range(6):
            T = T @ ref.dh_standard(q[i], alpha[i], a[i], d[i])
        np.testing.assert_allclose(np.asarray(jaxik.fk(c, q)), T, atol=1e-12)
    # zero pose: x = a2 + a3, y = -(d4 + d6), z = d1 - d5; and not the UR5's
    T0 = np.asarray(jaxik.fk(c, np.zeros(6)))
    np.testing.assert_allclose(T0[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-12)
    assert not np.allclose(T0, np.asarray(jaxik.fk(jaxik.load_robot("ur5"), np.zeros(6))),
                           atol=1e-3)


def test_table_values_and_known_poses():
    # PA10 stretched straight up: reach 0.45 + 0.5 + 0.08 = 1.03 m (thesis: max reach 1030 mm)
    T = np.asarray(jaxik.fk(jaxik.load_robot("pa10"), np.zeros(7)))
    np.testing.assert_allclose(T[:3, 3], [0, 0, 1.03], atol=1e-12)
    # iiwa 14 zero pose: 0.36 + 0.42 + 0.40 + 0.126 = 1.306 m straight up
    T = np.asarray(jaxik.fk(jaxik.load_robot("iiwa14"), np.zeros(7)))
    np.testing.assert_allclose(T[:3, 3], [0, 0, 1.306], atol=1e-12)
    # UR5 zero pose (standard DH): x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    T = np.asarray(jaxik.fk(jaxik.load_robot("ur5"), np.zeros(6)))
    np.testing.assert_allclose(T[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-6)
    # Panda zero pose flange: x = 0.088, z = 0.333 + 0.316 + 0.384 - 0.107 (flange points down)
    T = np.asarray(jaxik.fk(jaxik.load_robot("panda"), np.zeros(7)))
    np.testing.assert_allclose(T[:3, 3], [0.088, 0, 0.926], atol=1e-12)
    # PR2 limits in radians from Table 4.1 (upper-arm roll -224..44 deg)
    c = jaxik.load_robot("pr2_right_arm")
    np.testing.assert_allclose(np.rad2deg(c.lower), [-130, 60, -224, 0, -180, 0, -180])
    np.testing.assert_allclose(np.rad2deg(c.upper), [40, 170, 44, 133, 180, 130, 180])
    assert c.limited == (True, True, True, True, False, True, False)


def test_pr2_arms_are_mirror_images_at_mirrored_configurations():
    r, l = jaxik.load_robot("pr2_right_arm"), jaxik.load_robot("pr2_left_arm")
    q = r.random_q(10, seed=0)
    mirror = np.array([-1, 1, -1, 1, -1, 1, -1.0])  # pan, roll joints flip sign
    Tr, Tl = np.asarray(jaxik.fk(r, q)), np.asarray(jaxik.fk(l, q * mirror))
    np.testing.assert_allclose(Tl[:, 0, 3], Tr[:, 0, 3], atol=1e-12)
    np.testing.assert_allclose(Tl[:, 1, 3], -Tr[:, 1, 3], atol=1e-12)
    np.testing.assert_allclose(Tl[:, 2, 3], Tr[:, 2, 3], atol=1e-12)


@pytest.mark.parametrize("name", ["puma", "exo"])
def test_reference_agrees_on_limits_from_data(name):
    d = ref.load(name)
    c = jaxik.load_robot(name)
    lows = [r["lower"] for r in d["rows"] if r.get("type", "revolute") != "fixed"]
    kinds = [r.get("type", "revolute") for r in d["rows"] if r.get("type", "revolute") != "fixed"]
    scale = [np.pi / 180 if k == "revolute" else 1e-3 for k in kinds]
    np.testing.assert_allclose(c.lower, np.asarray(lows) * scale)
