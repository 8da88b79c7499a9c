import jax
import numpy as np
import pandas as pd
import pytest

import jaxik

import reference as ref


def test_dh_units_and_conventions():
    rows_mm_deg = [dict(theta=10, alpha=-90, a=100, d=50, lower=-90, upper=90),
                   dict(theta=0, alpha=30, a=250, d=0, type="prismatic", lower=0, upper=300),
                   dict(theta=25, alpha=0, a=0, d=80, type="fixed")]
    rows_m_rad = [dict(r, theta=np.deg2rad(r["theta"]), alpha=np.deg2rad(r["alpha"]),
                       a=r["a"] / 1000, d=r["d"] / 1000) for r in rows_mm_deg]
    rows_m_rad[0].update(lower=-np.pi / 2, upper=np.pi / 2)
    rows_m_rad[1].update(lower=0.0, upper=0.3)
    q = np.array([0.3, 0.12])
    for conv, mat in (("standard", ref.dh_standard), ("modified", ref.dh_modified)):
        a = jaxik.Chain.from_dh(rows_mm_deg, convention=conv, angle_unit="deg", length_unit="mm")
        b = jaxik.Chain.from_dh(pd.DataFrame(rows_m_rad), convention=conv, angle_unit="rad",
                                length_unit="m")
        assert a.dof == 2 and a.n_rows == 3 and a.kinds == ("revolute", "prismatic", "fixed")
        np.testing.assert_allclose(a.lower, [-np.pi / 2, 0.0])
        np.testing.assert_allclose(a.upper, [np.pi / 2, 0.3])
        np.testing.assert_allclose(a.lower, b.lower)
        expect = (mat(np.deg2rad(10) + q[0], -np.pi / 2, 0.1, 0.05)
                  @ mat(0.0, np.deg2rad(30), 0.25, q[1])
                  @ mat(np.deg2rad(25), 0.0, 0.0, 0.08))
        np.testing.assert_allclose(np.asarray(jaxik.fk(a, q)), expect, atol=1e-12)
        np.testing.assert_allclose(np.asarray(jaxik.fk(b, q)), expect, atol=1e-12)


def test_missing_limits_are_unlimited():
    c = jaxik.Chain.from_dh([dict(theta=0, alpha=0, a=1, d=0)], convention="standard",
                            angle_unit="rad", length_unit="m")
    assert c.lower[0] == -np.inf and c.upper[0] == np.inf and c.limited == (False,)
    lo, hi = c.nominal_limits()
    assert lo[0] == -np.pi and hi[0] == np.pi


@pytest.mark.parametrize("kwargs, match", [
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, lower=2, upper=1)]), "lower limit .* greater"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, lower=float("nan"), upper=1)]), "must not be NaN"),
    (dict(rows=[dict(theta=0, alpha=0, a=0)]), r"missing \['d'\]"),
    (dict(rows=[dict(theta="x", alpha=0, a=0, d=0)]), r"DH row 0 \('joint1'\): theta must be a number, got 'x'"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, type="spherical")]), "type must be"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, type="revolut")]), r"nearest.*\['revolute'"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, type=None)]), "type must be"),
    (dict(rows=[dict(theta=True, alpha=0, a=0, d=0)]), "theta must be a number, got True"),
    (dict(rows=[dict(theta=0, alpha=float("inf"), a=0, d=0)]), "alpha must be finite"),
    (dict(rows=[dict(theta=0, alpha=0, a=float("nan"), d=0)]), "a must not be NaN"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, lower=-90)]), "both lower and upper"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0), dict(theta=0, alpha=0, a=0, d=0, type="fixed",
                                                       lower=-1, upper=1)]),
     r"DH row 1 \('joint2'\): a fixed row has no limits"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, limited="false")]), "limited must be true or false"),
    (dict(rows=dict(theta=0, alpha=0, a=0, d=0)), "rows must be a sequence"),
    (dict(rows="theta alpha a d"), "rows must be a sequence"),
    (dict(rows=[[0, 0, 0, 0]]), "DH row 0 must be a mapping"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, type="fixed")]), "at least one revolute or prismatic"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0, name="j"), dict(theta=0, alpha=0, a=0, d=0, name="j")]),
     "duplicate joint names"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], convention=None), "convention must be"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], angle_unit=None), "angle_unit must be"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], tool="eye"), "tool must be a 4x4"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], base=np.full((4, 4), np.nan)), "base contains NaN"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], points=[("p", 0, [0, 0])]), "task point 'p'"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], points=[("p", 0)]), "entry of points"),
    (dict(rows=[]), "at least one row"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], convention="weird"), "convention must be"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], angle_unit="grad"), "angle_unit must be"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], length_unit="inch"), "length_unit must be"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], tool=np.eye(3)), "4x4"),
    (dict(rows=[dict(theta=0, alpha=0, a=0, d=0)], tool=np.diag([1, 1, 2, 1.0])), "orthonormal"),
])
def test_from_dh_errors(kwargs, match):
    args = dict(convention="standard", angle_unit="deg", length_unit="mm")
    args.update(kwargs)
    rows = args.pop("rows")
    with pytest.raises(ValueError, match=match):
        jaxik.Chain.from_dh(rows, **args)


def test_misspelled_dh_key_names_row_key_and_nearest_valid_keys():
    rows = [dict(theta=0, alpha=0, a=0.1, d=0, lower=-1, upper=1),
            dict(theta=0, alpha=0, a=0.1, d=0, name="elbow", lowr=-1, upper=1)]
    with pytest.raises(ValueError) as e:
        jaxik.Chain.from_dh(rows, convention="standard", angle_unit="rad", length_unit="m")
    msg = str(e.value)
    assert "DH row 1 ('elbow')" in msg and "unknown key 'lowr'" in msg and "value -1" in msg
    listed = msg.split("nearest first: ")[1]
    assert listed.startswith("['lower'")
    for k in ("theta", "alpha", "a", "d", "type", "upper", "name", "link", "limited"):
        assert repr(k) in listed


@pytest.mark.parametrize("bad", ["-9O", "9 0", "ninety", [1], {}])
def test_limit_that_does_not_parse_names_the_row(bad):
    rows = [dict(theta=0, alpha=0, a=0.1, d=0, lower=-90, upper=90),
            dict(theta=0, alpha=0, a=0.1, d=0, lower=bad, upper=90, name="wrist")]
    with pytest.raises(ValueError, match=r"DH row 1 \('wrist'\): lower must be a number, got "):
        jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg", length_unit="m")


def test_limit_cells_that_parse():
    """Numeric strings parse; None and the printed-table placeholders mean "no limit"."""
    rows = [dict(theta=0, alpha=0, a=0.1, d=0, lower="-90", upper=" 45 "),
            dict(theta=0, alpha=0, a=0.1, d=0, lower="-", upper="-"),
            dict(theta=0, alpha=0, a=0.1, d=0, lower=None, upper=None),
            dict(theta=0, alpha=0, a=0.1, d=0, type="fixed", lower="\u2013", upper=""),
            dict(theta=0, alpha=0, a=0.1, d=0, type="continuous", lower=-180, upper=180)]
    c = jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg", length_unit="m")
    np.testing.assert_allclose(c.lower, [-np.pi / 2, -np.inf, -np.inf, -np.pi])
    np.testing.assert_allclose(c.upper, [np.pi / 4, np.inf, np.inf, np.pi])
    assert c.limited == (True, False, False, False)
    assert c.kinds == ("revolute",) * 3 + ("fixed", "revolute")


def test_from_joints_errors():
    from jaxik.chain import JointSpec

    ok = dict(name="j", kind="revolute", parent=-1, pre=np.eye(4), post=np.eye(4))
    cases = [
        (dict(ok, kind="revolve"), r"kind must be one of \['revolute'"),
        (dict(ok, parent=0), "parent index 0 must refer to an earlier row"),
        (dict(ok, parent=-1.0), "parent index -1.0"),
        (dict(ok, name=""), "name must be a non-empty string"),
        (dict(ok, lower="a", upper=1), "limits must be numbers"),
        (dict(ok, lower=1, upper=0), "lower limit 1.0 is greater"),
        (dict(ok, lower=np.inf, upper=np.inf), "leave no value"),
        (dict(ok, limited="no"), "limited must be True or False"),
        (dict(ok, pre="eye"), r"joint 'j' fixed transform \(pre\) must be a 4x4"),
        (dict(ok, post=np.diag([2.0, 1, 1, 1])), r"\(post\) rotation block is not orthonormal"),
    ]
    for kw, match in cases:
        with pytest.raises(ValueError, match=match):
            jaxik.Chain.from_joints([JointSpec(**kw)])
    with pytest.raises(ValueError, match="joints must not be empty"):
        jaxik.Chain.from_joints([])
    with pytest.raises(ValueError, match=r"joints\[0\] must be a JointSpec"):
        jaxik.Chain.from_joints([ok])
    with pytest.raises(ValueError, match="end_effectors must not be empty"):
        jaxik.Chain.from_joints([JointSpec(**ok)], end_effectors=[])


def test_with_limits_and_names_errors():
    c = jaxik.load_robot("puma")
    with pytest.raises(ValueError, match="lower > upper for joints"):
        c.with_limits(c.upper, c.lower)
    with pytest.raises(ValueError, match=r"lower must have shape \(6,\)"):
        c.with_limits(c.lower[:3], c.upper)
    with pytest.raises(ValueError, match="unknown link 'hand'"):
        c.with_points([("p", "hand", [0, 0, 0])])
    with pytest.raises(ValueError, match="unknown robot 'r2d2'"):
        jaxik.load_robot("r2d2")
    with pytest.raises(ValueError, match="lower and upper must be arrays of numbers"):
        c.with_limits(["a"] * 6, c.upper)
    with pytest.raises(ValueError, match="end-effector must be an index or a name"):
        c.ee_index(1.5)
    with pytest.raises(ValueError, match="link must be a name or a row index"):
        c.row_of_link(None)


def test_chain_is_a_pytree_with_static_structure():
    c = jaxik.load_robot("pa10")
    leaves, treedef = jax.tree_util.tree_flatten(c)
    # pre, post, lower, upper, base, tools, points, mimic multiplier/offset, masses, coms
    assert len(leaves) == 11
    c2 = jax.tree_util.tree_unflatten(treedef, leaves)
    assert c2.kinds == c.kinds and c2.dof == 7
    scaled = jax.tree_util.tree_map(lambda x: x, c)
    assert hash(jax.tree_util.tree_structure(scaled)) == hash(treedef)
    with pytest.raises(ValueError):
        c.lower[0] = 0.0  # shared cached arrays are read-only


def test_random_q_within_limits():
    c = jaxik.load_robot("exo")
    q = c.random_q(1000, seed=0)
    lo, hi = c.nominal_limits()
    assert q.shape == (1000, 9) and np.all(q >= lo) and np.all(q <= hi)
    assert c.active_kinds[2] == "prismatic" and 0.0 <= q[:, 2].min() and q[:, 2].max() <= 0.2
