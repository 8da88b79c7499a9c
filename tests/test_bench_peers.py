"""benchmarks/bench_peers.py: the parts that need no roboticstoolbox (constraints file, the
elementary-transform decomposition of a chain, the strict re-check, the install failure
message), and, where roboticstoolbox is installed, the peer model and one ik_LM round trip."""

import importlib.metadata
import importlib.util
import subprocess
from pathlib import Path

import numpy as np
import pytest

import jaxik

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_peers.py"


@pytest.fixture(scope="module")
def bp():
    spec = importlib.util.spec_from_file_location("bench_peers", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_constraints_pin_installed_versions(bp):
    text = bp.constraints_text(("jax", "numpy", "no-such-package-xyz"))
    lines = text.strip().splitlines()
    assert lines == [f"jax=={importlib.metadata.version('jax')}",
                     f"numpy=={importlib.metadata.version('numpy')}"]
    full = dict(line.split("==") for line in bp.constraints_text().strip().splitlines())
    assert set(full) >= {"jax", "jaxlib", "numpy"}
    for name, version in full.items():
        assert importlib.metadata.version(name) == version


def test_ensure_peer_without_install_returns_none_when_missing(bp, monkeypatch):
    real = importlib.import_module

    def fake_import(name, *args, **kwargs):
        if name == "roboticstoolbox":
            raise ImportError("simulated: not installed")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(bp.importlib, "import_module", fake_import)
    assert bp.ensure_peer(install=False) is None


def test_ensure_peer_failed_pip_says_use_a_venv(bp, monkeypatch):
    real = importlib.import_module
    calls = []

    def fake_import(name, *args, **kwargs):
        if name == "roboticstoolbox":
            raise ImportError("simulated: not installed")
        return real(name, *args, **kwargs)

    def fake_check_call(cmd, *args, **kwargs):
        calls.append(list(cmd))
        cfile = Path(cmd[cmd.index("-c") + 1])
        calls.append(cfile.read_text())
        raise subprocess.CalledProcessError(1, cmd)

    monkeypatch.setattr(bp.importlib, "import_module", fake_import)
    monkeypatch.setattr(bp.subprocess, "check_call", fake_check_call)
    with pytest.raises(SystemExit) as exc:
        bp.ensure_peer(install=True)
    msg = str(exc.value)
    assert "venv" in msg and "roboticstoolbox-python" in msg
    cmd, ctext = calls
    assert cmd[1:4] == ["-m", "pip", "install"] and "roboticstoolbox-python" in cmd
    assert f"numpy=={importlib.metadata.version('numpy')}" in ctext.splitlines()
    assert f"jax=={importlib.metadata.version('jax')}" in ctext.splitlines()


@pytest.mark.parametrize("name", ["puma", "pa10", "pr2_right_arm", "exo"])
def test_segments_reproduce_jaxik_fk(bp, name):
    chain = jaxik.load_robot(name)
    items, joints = bp.serial_segments(chain)
    assert joints == list(range(chain.dof))
    n_joint_items = sum(kind != "fixed" for kind, _ in items)
    assert n_joint_items == chain.dof
    lo, hi = chain.nominal_limits()
    limits = [v for kind, v in items if kind != "fixed"]
    np.testing.assert_allclose(np.array(limits), np.stack([lo, hi], 1))
    q = chain.random_q((20,), seed=4)
    ref = np.asarray(jaxik.ee_poses(chain, q))[:, 0]
    np.testing.assert_allclose(bp.segments_fk(items, q[:, joints]), ref, rtol=0, atol=1e-12)


def test_segments_of_a_tree_follow_the_end_effector_path(bp):
    chain = jaxik.load_robot("pr2")
    for ee in range(chain.n_ee):
        items, joints = bp.serial_segments(chain, ee)
        assert len(joints) < chain.dof
        q = chain.random_q((5,), seed=ee)
        ref = np.asarray(jaxik.ee_poses(chain, q))[:, ee]
        np.testing.assert_allclose(bp.segments_fk(items, q[:, joints]), ref, atol=1e-12)


@pytest.fixture(scope="module")
def puma_solved():
    chain = jaxik.load_robot("puma")
    T = np.asarray(jaxik.ee_poses(chain, chain.random_q((8,), seed=2)))[:, 0]
    res = jaxik.solve(chain, T, config=jaxik.RECOMMENDED_CONFIG + "-STRICT")
    return chain, T, res


def test_strict_check_agrees_with_jaxik_on_its_own_results(bp, puma_solved):
    chain, T, res = puma_solved
    success = np.asarray(res.success)
    assert success.sum() >= 4
    chk = bp.strict_check(chain, np.asarray(res.q), T, success)
    np.testing.assert_array_equal(chk["verified"], success)
    ok = success
    assert np.all(chk["pos_err"][ok] <= 1e-6) and np.all(chk["rot_err"][ok] <= 1e-6)
    np.testing.assert_allclose(chk["pos_err"], np.asarray(res.pos_err), atol=1e-12)
    np.testing.assert_allclose(chk["rot_err"], np.asarray(res.rot_err), atol=1e-9)


def test_strict_check_rejects_wrong_answers(bp, puma_solved):
    chain, T, _ = puma_solved
    rep = np.ones(len(T), bool)
    # every row verifies when q is the configuration that made the target ...
    q_true = chain.random_q((8,), seed=2)
    assert bp.strict_check(chain, q_true, T, rep)["verified"].all()
    # ... but a success that was not reported never counts
    rep_off = rep.copy()
    rep_off[5] = False
    assert not bp.strict_check(chain, q_true, T, rep_off)["verified"][5]
    bad = q_true.copy()
    T = T.copy()
    bad[0, 0] += 1e-4                       # pose off by far more than 1e-6
    bad[1] = np.nan                         # non-finite answer: a failure, not an exception
    lim = np.flatnonzero(np.asarray(chain.limited, bool))[0]
    bad[2, lim] = chain.upper[lim] + 1e-9   # a limited joint just out of range ...
    T[2] = np.asarray(jaxik.ee_poses(chain, bad[2]))[0]     # ... at its exact pose
    unlimited = np.flatnonzero(~np.asarray(chain.limited, bool))
    assert unlimited.size
    bad[3, unlimited] += 2 * np.pi          # an unlimited joint a whole turn out: still fine
    chk = bp.strict_check(chain, bad, T, rep)
    assert list(chk["verified"][:4]) == [False, False, False, True]
    assert chk["pos_err"][0] > 1e-6 and not chk["pose_ok"][0]
    assert chk["pose_ok"][2] and not chk["in_range"][2]     # row 2 fails on the limit alone
    assert not chk["finite"][1] and np.isinf(chk["pos_err"][1])
    assert np.all(chk["verified"][4:])


def test_peer_model_and_ik_lm_round_trip(bp):
    rtb = pytest.importorskip("roboticstoolbox")
    chain = jaxik.load_robot("pa10")
    ets, robot, joints = bp.build_peer(rtb, chain)
    assert bp.check_peer_fk(chain, ets, robot, joints, n=10) <= 1e-9
    T = np.asarray(jaxik.ee_poses(chain, chain.random_q((5,), seed=3)))[:, 0]
    kw = dict(ilimit=30, slimit=100, tol=bp.DEFAULT_TOL, joint_limits=True, method="chan", k=1.0)
    q, ok, searches, iters, dt = bp.run_peer(ets.ik_LM, T, len(joints), joints, chain.dof, **kw)
    assert ok.all() and np.all(searches >= 1) and dt > 0
    np.testing.assert_array_equal(bp.strict_check(chain, q, T, ok)["verified"], ok)
