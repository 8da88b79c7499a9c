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
        "nan.csv": ("\n".join([",".join(["1"] * 16), ",".join(["nan"] * 16)]),
                    r"pose 1 \(0-based\) has non-finite"),
        "row.csv": (",".join(f"{v}" for v in T.reshape(16)[:12]) + ",0,0,1,1", "last row of a 4x4 pose"),
        "hdr.csv": ("a,b,c\n", "no target rows"),
        "ragged.csv": ("1,2,3,4,5,6,7\n" + ",".join(["0"] * 16), r"different numbers of columns \[7, 16\]"),
        "text.csv": (",".join(["1"] * 16) + "\n1,2,oops",
                     r"line 2, row 1 \(0-based\), is not a row of numbers"),
        "zq.csv": ("1,2,3,0,0,0,0", r"row 0 \(0-based\): the quaternion has zero"),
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


# ---------------------------------------------------------------------- usage errors
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 5-sample path of PR2-arm poses, the same path with sample 3 scaled x3, one with
    sample 2 reflected (det -1), and a target file whose row 1 is scaled."""
    d = tmp_path_factory.mktemp("usage")
    arm = jaxik.load_robot("pr2_left_arm")
    T = np.asarray(jaxik.fk(arm, arm.midrange()))
    P = np.broadcast_to(T, (5, 4, 4)).copy()
    out = {"dir": d}
    for name, k, M in (("path", None, None), ("scaled", 3, 3 * np.eye(3)),
                       ("reflected", 2, np.diag([1.0, 1.0, -1.0]))):
        Q = P.copy()
        if k is not None:
            Q[k, :3, :3] = Q[k, :3, :3] @ M
        np.savetxt(d / f"{name}.csv", Q.reshape(5, 16), delimiter=",", fmt="%.17g")
        out[name] = str(d / f"{name}.csv")
    S = T.copy()
    S[:3, :3] *= 3
    np.savetxt(d / "targets.csv", np.stack([T, S]).reshape(2, 16), delimiter=",")
    out["targets"] = str(d / "targets.csv")
    return out


@pytest.mark.parametrize("argv, message", [
    (["track", "{path}", "--dt", "0"], "argument --dt: must be > 0, got '0'"),
    (["track", "{path}", "--dt", "0.01", "--qdot-max", "-1"],
     "argument --qdot-max: must be > 0, got '-1'"),
    (["track", "{path}", "--dt", "0.01", "--chunk", "0"],
     "argument --chunk: must be an integer >= 1, got '0'"),
    (["track", "{path}", "--dt", "0.01", "--damping", "-0.1"],
     "argument --damping: must be >= 0, got '-0.1'"),
    (["track", "{path}", "--dt", "0.01", "--inverse", "magic"], "--inverse must be one of"),
    (["track", "{path}", "--dt", "0.01", "--metric", "Nope"], "--metric: unknown metric key"),
    (["track", "{path}", "--dt", "0.01", "--q0", "1 2"],
     "--q0 has 2 values, robot 'pr2_left_arm' has 7 joints"),
    (["track", "{path}", "--dt", "0.01", "--q0", "10 0 0 0 0 0 0"],
     "--q0 is outside the joint limits of chain 'pr2_left_arm': joint 'shoulder_pan'"),
    (["track", "{path}", "--dt", "0.01", "--ee", "hand"],
     "--ee: unknown end-effector 'hand' for chain 'pr2_left_arm'; known: ['ee']"),
    (["track", "--poses", "{scaled}", "--dt", "0.01"],
     "--poses must hold homogeneous transforms"),
    (["track", "--poses", "{scaled}", "--dt", "0.01"],
     "in row 3 (0-based) is not (|R^T R - I| = 8, det = 27"),
    (["track", "--poses", "{reflected}", "--dt", "0.01"], "in row 2 (0-based) is not"),
    (["track", "--poses", "{dir}", "--dt", "0.01"], "--poses: {dir}: is a directory"),
    (["track", "{path}", "--dt", "0.01", "--out", "{dir}/x.xlsx"],
     "--out {dir}/x.xlsx: unknown file type (use a .csv or .npz file name)"),
    (["generate", "--target", "0 0 0 1 0 0 0", "--dt", "0.01", "--qdot-max", "1"],
     "the following arguments are required: --qddot-max"),
    (["generate", "--target", "1 2 3", "--dt", "0.01", "--qdot-max", "1", "--qddot-max", "9"],
     "--target must be 7 or 16 numbers, got 3"),
    (["generate", "--target", "0 0 0 0 0 0 0", "--dt", "0.01", "--qdot-max", "1",
      "--qddot-max", "9"], "--target must hold a position and a unit quaternion"),
    (["generate", "--target", "2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1", "--dt", "0.01",
      "--qdot-max", "1", "--qddot-max", "9"], "--target must hold homogeneous transforms"),
    (["generate", "--targets", "{targets}", "--dt", "0.01", "--qdot-max", "1",
      "--qddot-max", "9"], "--targets must hold homogeneous transforms"),
    (["fk", "--robot", "nope"], "--robot: unknown robot 'nope'"),
    (["fk", "--urdf", "{dir}"], "--urdf: URDF path '{dir}' is a directory"),
    (["fk", "--robot", "pa10", "--q", "1 2"], "--q has 2 values"),
    (["solve", "--robot", "pr2_left_arm", "--targets", "{targets}", "--quiet"],
     "--targets must hold homogeneous transforms"),
    (["solve", "--robot", "pr2_left_arm", "--targets", "{targets}", "--quiet"],
     "in row 1 (0-based) is not"),
    (["solve", "--robot", "puma", "--random", "2", "--config", "NOPE", "--quiet"],
     "--config NOPE: "),
])
def test_usage_errors_name_the_flag(files, argv, message, capsys):
    """Every refused input is argparse's usage error (exit status 2, the usage line and
    ``jaxik <command>: error: ...`` on stderr) and names its flag; rows count from 0."""
    if argv[0] in ("track", "generate"):
        argv = argv[:1] + ["--robot", "pr2_left_arm", "--out", "{dir}/o.csv"] + argv[1:]
    argv = [a for arg in argv for a in
            (["--poses", "{path}"] if arg == "{path}" else [arg])]
    argv = [a.format(**files) for a in argv]
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert e.value.code == 2 and err.startswith("usage: jaxik " + argv[0])
    assert last.startswith(f"jaxik {argv[0]}: error: ") and message.format(**files) in last, err


def test_track_help_describes_each_flag(capsys):
    with pytest.raises(SystemExit) as e:
        main(["track", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "module help" not in text
    for needle in ("--poses FILE the end-effector path: a .csv/.txt file with one pose per line",
                   "(B, S, 4, 4)", "--dt DT sample time (s), > 0",
                   "--qdot-max QDOT_MAX joint speed limit", "--out FILE output file, .csv or .npz",
                   "path files (--poses FILE)", "<joint>_dot speeds", "x,y,z,qw,qx,qy,qz",
                   "--ee EE the end-effector that follows the poses"):
        assert needle in text, needle


def test_strict_is_deprecated_and_changes_nothing_with_the_default_config(capsys):
    from jaxik.cli import build_parser
    from jaxik.cli.solve import _solve_options

    def options(*extra):
        return _solve_options(build_parser().parse_args(
            ["solve", "--robot", "puma", "--random", "2", *extra]))

    assert options("--strict")[0] == options()[0] == jaxik.DEFAULT_CONFIG
    assert options("--strict", "--float32")[0] == options("--float32")[0]
    strict = options("--config", "THESIS", "--strict")[0]
    assert strict.criterion == "geodesic" and float(strict.pos_tol) == 1e-6
    assert float(options("--config", "THESIS")[0].pos_tol) == 0.01
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--strict deprecated, changes nothing with the default config" in text


def test_solve_with_a_collision_model_and_a_world(tmp_path, capsys):
    """``--collision MODEL.json --world SCENE.json --margin M``: every success is clear of
    the world by the margin, re-checked here in numpy from the link frames (sphere centres
    placed by hand, plane distances written out); bad combinations name their flag."""
    import pandas as pd

    import jaxik.collision as col

    puma = jaxik.load_robot("puma")
    model = col.CollisionModel.from_links({"forearm": ("link3", [[0.0, 0.0, 0.0, 0.08]]),
                                           "wrist": ("link6", [[0.0, 0.0, 0.05, 0.05]])})
    world = col.World(planes=([[0.0, 0.0, 1.0]], [-0.2]))      # the floor 0.2 m below
    m, w = tmp_path / "m.json", tmp_path / "w.json"
    model.save(m)
    world.save(w)
    out = tmp_path / "c.csv"
    assert main(["solve", "--robot", "puma", "--random", "24", "--seed", "5", "--collision",
                 str(m), "--world", str(w), "--margin", "0.01", "--no-warm", "--quiet",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "collision: CollisionModel(" in text and "margin 0.01 m" in text
    df = pd.read_csv(out)
    ok = df["success"].to_numpy()
    assert ok.sum() >= 12
    q = df[[f"q_{n}" for n in puma.active_joint_names]].to_numpy()
    L = np.asarray(jaxik.link_poses(puma, q))                  # (N, links, 4, 4)
    for link, (x, y, z, r) in (("link3", (0, 0, 0, 0.08)), ("link6", (0, 0, 0.05, 0.05))):
        F = L[:, puma.link_names.index(link)]
        c = F[:, :3, :3] @ np.array([x, y, z]) + F[:, :3, 3]
        assert np.all(c[ok, 2] - (-0.2) - r >= 0.01 - 1e-12)    # n . c - offset - r
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "jaxik-world", "box": {}}')
    for argv, match in (
            (["--world", str(w)], "--world needs the robot's sphere model"),
            (["--collision", str(m), "--srdf", "x.srdf"], "--collision: a saved model"),
            (["--collision", str(m), "--world", str(bad)], "--world .*unknown key"),
            (["--collision", str(m), "--margin", "-1"], "--margin must be"),
            (["--collision", str(tmp_path / "none.json")], "--collision cannot read")):
        with pytest.raises(SystemExit, match=match):
            main(["solve", "--robot", "puma", "--random", "2", "--quiet", *argv])


def test_a_stream_with_a_collision_model_resumes_only_with_the_same_one(tmp_path, capsys):
    """``--targets --out X.parquet`` with ``--collision --world --margin``: the successes of
    the stream are the margin clear of the floor (re-checked in numpy as above), and a resume
    with another margin or another world is refused with the field named."""
    import pandas as pd

    import jaxik.collision as col

    puma = jaxik.load_robot("puma")
    model = col.CollisionModel.from_links({"forearm": ("link3", [[0.0, 0.0, 0.0, 0.08]]),
                                           "wrist": ("link6", [[0.0, 0.0, 0.05, 0.05]])})
    m, w, w2 = tmp_path / "m.json", tmp_path / "w.json", tmp_path / "w2.json"
    model.save(m)
    col.World(planes=([[0.0, 0.0, 1.0]], [-0.2])).save(w)
    col.World(planes=([[0.0, 0.0, 1.0]], [-0.3])).save(w2)
    T = np.asarray(jaxik.fk(puma, puma.random_q(48, seed=5)))
    np.savez(tmp_path / "t.npz", T=T)
    out = tmp_path / "s.parquet"

    def cmd(world, margin, *more):
        return ["solve", "--robot", "puma", "--targets", str(tmp_path / "t.npz"), "--out",
                str(out), "--chunk", "24", "--collision", str(m), "--world", str(world),
                "--margin", margin, "--quiet", *more]

    assert main(cmd(w, "0.01")) == 0
    assert "margin 0.01 m" in capsys.readouterr().out
    df = pd.read_parquet(out)
    assert len(df) == 48
    ok = df["success"].to_numpy()
    assert ok.sum() >= 24
    q = df[[f"q_{n}" for n in puma.active_joint_names]].to_numpy()
    L = np.asarray(jaxik.link_poses(puma, q))
    for link, (x, y, z, r) in (("link3", (0, 0, 0, 0.08)), ("link6", (0, 0, 0.05, 0.05))):
        F = L[:, puma.link_names.index(link)]
        c = F[:, :3, :3] @ np.array([x, y, z]) + F[:, :3, 3]
        assert np.all(c[ok, 2] - (-0.2) - r >= 0.01 - 1e-12)
    for argv, field in ((cmd(w, "0.02", "--resume"), r"solve\.margin differ"),
                        (cmd(w2, "0.01", "--resume"), r"solve\.world differ")):
        with pytest.raises(SystemExit, match=field):
            main(argv)
