import json
import subprocess
import sys

import numpy as np
import pytest

import jaxik
from jaxik.cli import main
from jaxik.cli.targets import load_targets


def test_robots_lists_every_bundled_robot(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in jaxik.robot_names():
        assert name in out
    assert main(["robots", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} == set(jaxik.robot_names())


def test_fk_command_matches_library(capsys):
    q = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7]
    assert main(["fk", "--robot", "pa10", "--q", ",".join(map(str, q)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["pose"], np.asarray(jaxik.fk(jaxik.load_robot("pa10"), np.asarray(q))),
                               atol=1e-12)
    assert main(["fk", "--robot", "pa10", "--q", " ".join(str(np.rad2deg(v)) for v in q), "--deg",
                 "--json"]) == 0
    out2 = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out2["pose"], out["pose"], atol=1e-12)


@pytest.mark.parametrize("args, match", [
    (["fk", "--robot", "nope"], "unknown robot 'nope'"),
    (["fk", "--robot", "pa10", "--q", "1 2"], "has 2 values but robot 'pa10' has 7 joints"),
    (["fk", "--robot", "pa10", "--q", "a b"], "must be 7 numbers"),
    (["fk", "--robot", "pa10", "--q", "0 0 0 nan 0 0 0"], "must be finite"),
])
def test_fk_command_errors(args, match):
    with pytest.raises(SystemExit, match=match):
        main(args)


def test_console_script_entry_point():
    r = subprocess.run([sys.executable, "-m", "jaxik.cli", "fk", "--robot", "puma"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "pose (4x4" in r.stdout


def _fk_check(chain, df, T):
    """Every reported success is a real one: FK of the returned joints reaches the target
    (default criterion: 1 cm and 1 degree per frame axis, so the rotation angle is < 2 degrees)."""
    q = df[[f"q_{n}" for n in chain.active_joint_names]].to_numpy()
    ok = df["success"].to_numpy()
    Tq = np.asarray(jaxik.fk(chain, q))
    dp = np.linalg.norm(Tq[:, :3, 3] - T[:, :3, 3], axis=1)
    R = np.einsum("nji,njk->nik", Tq[:, :3, :3], T[:, :3, :3])
    ang = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.all(dp[ok] <= 0.01) and np.all(ang[ok] < np.deg2rad(2.0))
    return ok


def test_solve_command_round_trip_through_files(tmp_path, capsys):
    import pandas as pd

    chain = jaxik.load_robot("puma")
    q = chain.random_q(24, seed=3)
    T = np.asarray(jaxik.fk(chain, q))
    src = tmp_path / "targets.csv"
    np.savetxt(src, T.reshape(24, 16), delimiter=",")
    out = tmp_path / "solutions.csv"
    assert main(["solve", "--robot", "puma", "--targets", str(src), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "success" in printed and "solves/s" in printed
    df = pd.read_csv(out, index_col="target")
    assert len(df) == 24
    assert [c for c in df.columns if c.startswith("q_")] == [f"q_{n}" for n in chain.active_joint_names]
    assert set(df["status"]) <= {"success", "max_iterations", "out_of_range", "numerical_failure",
                                 "invalid_target"}
    assert ((df["status"] == "success") == df["success"]).all()
    ok = _fk_check(chain, df, T)
    assert ok.mean() >= 0.6  # default config, single start, MNI 60 (library rate: test_solvers)


def test_solve_npz_output_and_quaternion_rows(tmp_path, capsys):
    chain = jaxik.load_robot("pa10")
    T = np.asarray(jaxik.fk(chain, chain.random_q(6, seed=1)))
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # scalar last
    rows = np.column_stack([T[:, :3, 3], xyzw[:, 3], xyzw[:, :3]])
    src = tmp_path / "t.csv"
    src.write_text("x,y,z,qw,qx,qy,qz\n" + "\n".join(",".join(f"{v:.17g}" for v in r) for r in rows))
    out = tmp_path / "s.npz"
    assert main(["solve", "--robot", "pa10", "--targets", str(src), "--out", str(out), "--quiet",
                 "--mni", "60"]) == 0
    with np.load(out, allow_pickle=False) as z:
        np.testing.assert_allclose(z["T"], T, atol=1e-12)
        assert list(z["joint_names"]) == list(chain.active_joint_names)
        assert z["q"].shape == (6, 7) and z["status"].dtype.kind == "U"
        assert set(z["status"]) <= {"success", "max_iterations", "out_of_range"}
        np.testing.assert_array_equal(z["success"], z["status"] == "success")
        Tq = np.asarray(jaxik.fk(chain, z["q"]))
        ok = z["success"]
        np.testing.assert_allclose(Tq[ok, :3, 3], T[ok, :3, 3], atol=1e-3)


def test_six_decimal_pose_csv_is_accepted(tmp_path, capsys):
    """Poses printed with 6 decimals are |R^T R - I| ~ 1e-6 off orthonormal: still targets."""
    chain = jaxik.load_robot("puma")
    T = np.asarray(jaxik.fk(chain, chain.random_q(8, seed=11)))
    src = tmp_path / "six.csv"
    np.savetxt(src, T.reshape(8, 16), delimiter=",", fmt="%.6f")
    loaded = load_targets(str(src))
    R = loaded[:, :3, :3]
    assert np.max(np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3))) > 1e-7  # really perturbed
    np.testing.assert_allclose(loaded, T, atol=1e-6)
    out = tmp_path / "six_out.csv"
    assert main(["solve", "--robot", "puma", "--targets", str(src), "--out", str(out),
                 "--quiet"]) == 0
    import pandas as pd

    df = pd.read_csv(out, index_col="target")
    assert (df["status"] != "invalid_target").all()
    assert _fk_check(chain, df, T).mean() >= 0.75


def test_help_documents_the_file_layouts(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = capsys.readouterr().out
    for needle in ("16 columns", "row-major 4x4", "x,y,z,qw,qx,qy,qz", ".npz", "T, poses or targets",
                   "(N, 4, 4)", "--urdf", "--base-link", "--tip-link", "q_<joint>", "status (a name"):
        assert needle in text, needle


@pytest.mark.parametrize("args, match", [
    (["--chunk", "0"], "--chunk: must be an integer >= 1, got '0'"),
    (["--chunk", "-3"], "--chunk: must be an integer >= 1"),
    (["--chunk", "12.5"], "--chunk: must be an integer >= 1, got '12.5'"),
    (["--mni", "0"], "--mni: must be an integer >= 1"),
    (["--restarts", "x"], "--restarts: must be an integer >= 0"),
])
def test_bad_numbers_are_refused_by_the_parser(args, match, capsys):
    with pytest.raises(SystemExit) as e:
        main(["solve", "--robot", "puma", "--random", "4"] + args)
    assert e.value.code == 2 and match in capsys.readouterr().err


@pytest.mark.parametrize("out, match", [
    ("{tmp}/missing_dir/out.csv", "does not exist"),
    ("{tmp}/out.xlsx", "unknown file type"),
    ("{tmp}", "is a directory"),
])
def test_bad_out_is_refused_before_any_work(tmp_path, monkeypatch, out, match):
    def boom(*a, **k):
        raise AssertionError("the solve ran before --out was checked")

    monkeypatch.setattr(jaxik, "solve_batch", boom)
    with pytest.raises(SystemExit, match=match):
        main(["solve", "--robot", "puma", "--random", "4", "--quiet", "--out",
              out.format(tmp=tmp_path)])


def test_unwritable_out_directory(tmp_path, monkeypatch):
    from jaxik.cli.solve import check_out_path

    ro = tmp_path / "ro"
    ro.mkdir()

    def deny(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("tempfile.NamedTemporaryFile", deny)
    with pytest.raises(ValueError, match="cannot write there"):
        check_out_path(str(ro / "x.csv"))


def test_urdf_model_for_fk_and_solve(tmp_path, capsys):
    from test_urdf import pa10_urdf

    f = tmp_path / "pa10.urdf"
    f.write_text(pa10_urdf())
    q = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7]
    assert main(["fk", "--urdf", str(f), "--q", ",".join(map(str, q)), "--json"]) == 0
    pose = json.loads(capsys.readouterr().out)["pose"]
    # the URDF describes the PA10 of the bundled DH table
    np.testing.assert_allclose(pose, np.asarray(jaxik.fk(jaxik.load_robot("pa10"), np.asarray(q))),
                               atol=1e-12)
    assert main(["fk", "--urdf", str(f), "--base-link", "link2", "--tip-link", "link4", "--json",
                 "--q", "0 0"]) == 0
    assert len(json.loads(capsys.readouterr().out)["q"]) == 2
    out = tmp_path / "u.csv"
    assert main(["solve", "--urdf", str(f), "--tip-link", "flange", "--random", "5", "--quiet",
                 "--out", str(out)]) == 0
    import pandas as pd

    assert [c for c in pd.read_csv(out).columns if c.startswith("q_")] == [f"q_j{i}" for i in range(1, 8)]
    with pytest.raises(SystemExit, match="--base-link and --tip-link need --urdf"):
        main(["fk", "--robot", "pa10", "--tip-link", "flange"])
    with pytest.raises(SystemExit, match="unknown tip_link 'hand'"):
        main(["fk", "--urdf", str(f), "--tip-link", "hand"])
    with pytest.raises(SystemExit, match="does not exist"):
        main(["solve", "--urdf", str(tmp_path / "none.urdf"), "--random", "2"])
    with pytest.raises(SystemExit) as e:
        main(["fk", "--robot", "pa10", "--urdf", str(f)])
    assert e.value.code == 2


def test_solve_command_rejects_malformed_files(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n4,5,6\n")
    with pytest.raises(SystemExit, match="bad.csv"):
        main(["solve", "--robot", "puma", "--targets", str(bad), "--quiet"])


def test_load_targets_errors(tmp_path):
    T = np.asarray(jaxik.fk(jaxik.load_robot("puma"), np.zeros(6)))[None]
    cases = {
        "nan.csv": ("\n".join([",".join(["1"] * 16), ",".join(["nan"] * 16)]), "pose 2 has non-finite"),
        "row.csv": (",".join(f"{v}" for v in T.reshape(16)[:12]) + ",0,0,1,1", "last row of a 4x4 pose"),
        "hdr.csv": ("a,b,c\n", "no target rows"),
        "ragged.csv": ("1,2,3,4,5,6,7\n" + ",".join(["0"] * 16), r"different numbers of columns \[7, 16\]"),
        "text.csv": (",".join(["1"] * 16) + "\n1,2,oops", "line 2 is not a row of numbers"),
        "zq.csv": ("1,2,3,0,0,0,0", "row 1: the quaternion has zero"),
        "junk.npy": ("not numpy", "not a readable numpy file"),
        "junk.npz": ("not a zip", "not a readable numpy file"),
        "t.xlsx": ("", "unknown file type"),
    }
    for name, (text, match) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ValueError, match=match):
            load_targets(str(tmp_path / name))
    np.save(tmp_path / "s.npy", np.array(["a", "b"]))
    with pytest.raises(ValueError, match="expected numbers"):
        load_targets(str(tmp_path / "s.npy"))
    np.save(tmp_path / "e.npy", np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="no target poses"):
        load_targets(str(tmp_path / "e.npy"))
    np.savez(tmp_path / "two.npz", a=T, b=T)
    with pytest.raises(ValueError, match="npz must hold an array named T"):
        load_targets(str(tmp_path / "two.npz"))
    np.save(tmp_path / "renamed.npy", T)
    (tmp_path / "renamed.npy").rename(tmp_path / "renamed.npz")
    with pytest.raises(ValueError, match="not an npz archive"):
        load_targets(str(tmp_path / "renamed.npz"))
    with pytest.raises(ValueError, match="cannot read"):
        load_targets(str(tmp_path / "absent.csv"))
    np.savez(tmp_path / "p.npz", poses=T.reshape(1, 16))
    np.testing.assert_array_equal(load_targets(str(tmp_path / "p.npz")), T)
