"""Malformed input at every public entry point: a clear ValueError naming the argument, or a
documented result (success False, finite fields); never an exception from deep inside jax, a
NaN in an output or a silent wrong answer. Kept fast: few examples, tiny MNI, few targets."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxik
from jaxik.cli import main
from jaxik.cli.targets import load_targets
from jaxik.dh import DH_KEYS

import reference as ref

FAST = settings(max_examples=25, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
CFG = "JPI-VJM(TM)-MNI5"

# ------------------------------------------------------------------------------ from_dh
_cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(-400, 400),
    st.sampled_from(["-9O", "90", " -45 ", "", "-", "\u2013", "nan", "inf", "x", "1e3"]),
    st.none(), st.booleans(), st.just([1.0]))
_key = st.one_of(st.sampled_from(DH_KEYS), st.sampled_from(["lowr", "uper", "Theta", "offset"]))
_row = st.dictionaries(_key, _cell, max_size=8).map(
    lambda r: {**dict(theta=0.0, alpha=0.0, a=0.1, d=0.0), **r})
_type = st.sampled_from(["revolute", "prismatic", "fixed", "continuous", "r", "spherical", None, 3])


def _is_number(v):
    if isinstance(v, bool) or v is None:
        return False
    try:
        float(v.strip() if isinstance(v, str) else v)
        return True
    except (TypeError, ValueError, AttributeError):
        return False


@FAST
@given(st.lists(st.tuples(_row, _type), min_size=1, max_size=4))
def test_from_dh_fuzz(rows_types):
    rows = []
    for r, t in rows_types:
        r = {k: v for k, v in r.items() if k not in ("name", "link", "limited")}
        if t is not None:
            r["type"] = t
        else:
            r.pop("type", None)
        rows.append(r)
    try:
        c = jaxik.Chain.from_dh(rows, convention="standard", angle_unit="rad", length_unit="m")
    except ValueError as exc:
        assert str(exc).startswith("DH row ") or "at least one revolute" in str(exc), str(exc)
        return
    # accepted: every key valid, every parameter a finite number, and the chain is that table
    T = np.eye(4)
    j = 0
    for r in rows:
        assert set(r) <= set(DH_KEYS)
        p = {k: float(r[k].strip() if isinstance(r[k], str) else r[k]) for k in ("theta", "alpha", "a", "d")}
        assert all(math.isfinite(v) for v in p.values())
        kind = {"r": "revolute", "continuous": "revolute"}.get(r.get("type", "revolute"),
                                                              r.get("type", "revolute"))
        if kind != "fixed":
            for k, lim in (("lower", c.lower[j]), ("upper", c.upper[j])):
                if _is_number(r.get(k)):
                    assert lim == float(r[k].strip() if isinstance(r[k], str) else r[k])
                else:
                    assert not np.isfinite(lim)
            j += 1
        T = T @ ref.dh_standard(p["theta"], p["alpha"], p["a"], p["d"])
    assert j == c.dof
    np.testing.assert_allclose(np.asarray(jaxik.fk(c, np.zeros(c.dof))), T, atol=1e-9, rtol=1e-9)


# ------------------------------------------------------------------------------ from_urdf
def _urdf(n, mutation, seed):
    rng = np.random.default_rng(seed)
    links = [f'<link name="l{i}"/>' for i in range(n + 1)]
    joints = []
    for i in range(n):
        lo, hi = sorted(rng.uniform(-3, 3, 2))
        joints.append(dict(name=f"j{i}", type="revolute", parent=f"l{i}", child=f"l{i + 1}",
                           xyz=" ".join(f"{v:.3f}" for v in rng.uniform(-.3, .3, 3)),
                           rpy=" ".join(f"{v:.3f}" for v in rng.uniform(-3, 3, 3)),
                           axis=" ".join(f"{v:.3f}" for v in rng.normal(size=3)),
                           lower=f"{lo:.3f}", upper=f"{hi:.3f}"))
    k = int(rng.integers(n))
    j = joints[k]
    if mutation == "drop_name":
        j["name"] = None
    elif mutation == "drop_type":
        j["type"] = None
    elif mutation == "bad_number":
        j[["xyz", "rpy", "axis", "lower", "upper"][int(rng.integers(5))]] = "0 x 0"
    elif mutation == "nan":
        j["xyz"] = "nan 0 0"
    elif mutation == "inverted":
        j["lower"], j["upper"] = "1", "-1"
    elif mutation == "missing_link":
        j["child"] = "nowhere"
    elif mutation == "cycle":
        joints.append(dict(j, name="back", parent=f"l{n}", child="l0"))
    elif mutation == "zero_axis":
        j["axis"] = "0 0 0"
    elif mutation == "floating":
        j["type"] = "floating"
    elif mutation == "mimic":
        j["mimic"] = '<mimic joint="j0"/>'
    elif mutation == "truncate":
        pass
    parts = []
    for j in joints:
        a = "".join(f' {x}="{j[x]}"' for x in ("name", "type") if j[x] is not None)
        parts.append(f'<joint{a}><parent link="{j["parent"]}"/><child link="{j["child"]}"/>'
                     f'<origin xyz="{j["xyz"]}" rpy="{j["rpy"]}"/><axis xyz="{j["axis"]}"/>'
                     f'<limit lower="{j["lower"]}" upper="{j["upper"]}"/>{j.get("mimic", "")}</joint>')
    text = '<robot name="fz">' + "".join(links + parts) + "</robot>"
    if mutation == "truncate":
        text = text[: int(rng.integers(1, len(text)))]
    return text


MUTATIONS = ["none", "drop_name", "drop_type", "bad_number", "nan", "inverted", "missing_link",
             "cycle", "zero_axis", "floating", "mimic", "truncate"]


@FAST
@given(st.integers(1, 4), st.sampled_from(MUTATIONS), st.integers(0, 10_000))
def test_from_urdf_fuzz(n, mutation, seed):
    text = _urdf(n, mutation, seed)
    try:
        c = jaxik.Chain.from_urdf(text, base_link="l0", tip_link=f"l{n}")
    except ValueError as exc:
        assert mutation != "none", exc
        msg = str(exc)
        assert ("URDF" in msg or "joint " in msg or "tip_link" in msg or "link" in msg), msg
        return
    # accepted: only a well-formed chain (a joint back into the base link is off the chain)
    # a mimic of j0 on a later joint is honoured: one variable fewer
    assert mutation in ("none", "cycle", "mimic"), mutation
    assert c.dof == n - (mutation == "mimic")
    q = c.random_q(3, seed=1)
    T = np.asarray(jaxik.fk(c, q))
    assert np.all(np.isfinite(T))


@FAST
@given(st.text(max_size=60))
def test_from_urdf_arbitrary_text(text):
    with pytest.raises(ValueError):
        jaxik.Chain.from_urdf("<" + text)


# ------------------------------------------------------------------------------ load_robot
@FAST
@given(st.one_of(st.text(max_size=12), st.integers(), st.none(), st.floats()))
def test_load_robot_fuzz(name):
    valid = set(jaxik.robot_names())
    try:
        c = jaxik.load_robot(name)
    except ValueError as exc:
        msg = str(exc)
        assert "unknown robot" in msg and "nearest" in msg or "must be a string" in msg, msg
        return
    assert c.name in valid


# ------------------------------------------------------------------------------ solve, solve_batch
@pytest.fixture(scope="module")
def puma():
    chain = jaxik.load_robot("puma")
    T = np.asarray(jaxik.fk(chain, chain.random_q(3, seed=2)))
    return chain, T


def _finite_result(r, n):
    for f in ("q", "pos_err", "rot_err", "residual_norm"):
        a = np.asarray(getattr(r, f))
        assert a.shape[:1] == (n,), f
        assert np.all(np.isfinite(a)), f"{f} is not finite: {a}"


def _bad_targets(T):
    R_scaled = T.copy()
    R_scaled[:, :3, :3] *= 1.01
    nan = T.copy()
    nan[1, 0, 3] = np.nan
    inf = T.copy()
    inf[0, 2, 2] = np.inf
    row = T.copy()
    row[2, 3, 0] = 0.5
    mirror = T.copy()
    mirror[:, :3, 0] *= -1
    return dict(scaled=R_scaled, nan=nan, inf=inf, last_row=row, mirror=mirror)


@pytest.mark.parametrize("kind", ["scaled", "nan", "inf", "last_row", "mirror"])
@pytest.mark.parametrize("entry", ["solve", "solve_batch"])
def test_invalid_targets_are_refused_by_name(puma, kind, entry):
    chain, T = puma
    fn = getattr(jaxik, entry)
    with pytest.raises(ValueError, match="T_target"):
        fn(chain, _bad_targets(T)[kind], config=CFG)


@pytest.mark.parametrize("kind", ["scaled", "nan", "inf", "last_row", "mirror"])
def test_invalid_targets_under_jit_are_flagged(puma, kind):
    chain, T = puma
    bad = _bad_targets(T)[kind]
    r = jax.jit(lambda t: jaxik.solve(chain, t, config=CFG))(jnp.asarray(bad))
    ok_rows = np.all(np.isclose(bad, T) | (np.isnan(bad) & np.isnan(T)), axis=(1, 2))
    status = np.asarray(r.status)
    assert np.all(status[~ok_rows] == jaxik.Status.INVALID_TARGET), status
    assert not np.any(np.asarray(r.success)[~ok_rows])
    _finite_result(r, len(T))


@pytest.mark.parametrize("shape", [(0, 4, 4), (2, 0, 4, 4)])
@pytest.mark.parametrize("entry", ["solve", "solve_batch"])
def test_empty_batches_give_empty_results(puma, shape, entry):
    chain, _ = puma
    r = getattr(jaxik, entry)(chain, np.zeros(shape), config=CFG)
    assert np.asarray(r.q).shape == shape[:-2] + (chain.dof,)
    assert np.asarray(r.success).shape == shape[:-2]


@pytest.mark.parametrize("T, match", [
    (np.eye(3), "T_target"), (np.zeros((2, 3, 4)), "T_target"), (np.zeros((4,)), "T_target"),
    (np.array([["a"] * 4] * 4), "T_target"), (np.eye(4, dtype=complex), "T_target"),
    ("eye", "T_target"), (None, "T_target"),
])
@pytest.mark.parametrize("entry", ["solve", "solve_batch"])
def test_malformed_target_arrays(puma, T, match, entry):
    chain, _ = puma
    with pytest.raises(ValueError, match=match):
        getattr(jaxik, entry)(chain, T, config=CFG)


@pytest.mark.parametrize("entry", ["solve", "solve_batch"])
def test_integer_targets_are_poses(puma, entry):
    """An integer identity is a valid pose (converted to the float dtype)."""
    chain, _ = puma
    r = getattr(jaxik, entry)(chain, np.eye(4, dtype=int)[None], config=CFG)
    _finite_result(r, 1)
    np.testing.assert_allclose(np.asarray(jaxik.fk(chain, np.asarray(r.q)))[np.asarray(r.success)],
                               np.eye(4)[None].repeat(int(np.sum(r.success)), 0), atol=0.02)


@pytest.mark.parametrize("q0, match", [
    (np.zeros(5), "q0"), (np.zeros((2, 6)), "q0"), (np.full(6, np.nan), "q0"),
    (np.full(6, np.inf), "q0"), ("zeros", "q0"),
])
@pytest.mark.parametrize("entry", ["solve", "solve_batch"])
def test_malformed_starts(puma, q0, match, entry):
    chain, T = puma
    with pytest.raises(ValueError, match=match):
        getattr(jaxik, entry)(chain, T, q0=q0, config=CFG)


@pytest.mark.parametrize("kw, match", [
    (dict(config="JPI-VJM(TN)"), "VJM"), (dict(config=3), "config"),
    (dict(max_iters=2.5), "max_iters"), (dict(max_iters=-1), "max_iters"),
    (dict(pos_tol=-1.0), "pos_tol"), (dict(rot_tol=float("inf")), "rot_tol"),
    (dict(damping_factor=float("nan")), "damping"), (dict(no_such_option=1), "no_such_option"),
])
@pytest.mark.parametrize("entry", ["solve", "solve_batch"])
def test_malformed_options(puma, kw, match, entry):
    chain, T = puma
    kw = {"config": CFG, **kw}
    with pytest.raises(ValueError, match=match):
        getattr(jaxik, entry)(chain, T, **kw)


@pytest.mark.parametrize("chunk", [0, -4, 2.5])
def test_solve_batch_chunk_size(puma, chunk):
    chain, T = puma
    with pytest.raises(ValueError, match="chunk_size"):
        jaxik.solve_batch(chain, T, config=CFG, chunk_size=chunk)


@FAST
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=16, max_size=16))
def test_solve_random_matrices(puma, vals):
    """Any 4x4 of floats: refused as T_target, or (a real pose) solved with finite fields."""
    chain, _ = puma
    T = np.asarray(vals).reshape(1, 4, 4)
    try:
        r = jaxik.solve(chain, T, config=CFG)
    except ValueError as exc:
        assert "T_target" in str(exc), exc
        return
    R = T[0, :3, :3]
    assert np.max(np.abs(R.T @ R - np.eye(3))) <= 1e-4 and np.linalg.det(R) > 0
    _finite_result(r, 1)


# ------------------------------------------------------------------------------ CLI files
_line = st.lists(st.one_of(st.floats(width=32), st.sampled_from(["x", "", "nan", "1e400"])),
                 min_size=0, max_size=17).map(lambda v: ",".join(str(x) for x in v))


@FAST
@given(st.lists(_line, max_size=4), st.sampled_from([".csv", ".txt", ".npz", ".npy", ".dat"]))
def test_target_files_fuzz(tmp_path_factory, lines, ext):
    f = tmp_path_factory.mktemp("fz") / f"t{ext}"
    f.write_text("\n".join(lines))
    try:
        T = load_targets(str(f))
    except ValueError as exc:
        assert str(f) in str(exc), exc
        return
    # accepted: finite poses whose last row is 0 0 0 1
    assert T.ndim == 3 and T.shape[1:] == (4, 4) and len(T) >= 1
    assert np.all(np.isfinite(T))
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (len(T), 1)), atol=1e-6)


@pytest.mark.parametrize("content, match", [
    ("1,2,3\n", "16"), ("", "no target rows"), (",".join(["nan"] * 16), "non-finite"),
    ("\x00\x01\x02", "not a row of numbers"),
])
def test_cli_bad_target_files_exit_with_a_message(tmp_path, content, match):
    f = tmp_path / "t.csv"
    f.write_text(content)
    with pytest.raises(SystemExit, match=match):
        main(["solve", "--robot", "puma", "--targets", str(f), "--quiet"])


@pytest.mark.parametrize("argv, match", [
    (["fk", "--robot", "pumaa"], "nearest: \\['puma'"),
    (["fk", "--urdf", "<robot"], "malformed URDF"),
    (["fk", "--robot", "puma", "--q", "1 2 3 4 5 inf"], "finite"),
    (["fk", "--robot", "puma", "--ee", "hand"], "unknown end-effector"),
    (["solve", "--robot", "puma", "--random", "2", "--config", "JPI-VJM(TN)", "--quiet"], "VJM"),
])
def test_cli_bad_arguments_exit_with_a_message(argv, match):
    with pytest.raises(SystemExit, match=match):
        main(argv)
