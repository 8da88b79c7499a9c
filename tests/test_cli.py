import json
import subprocess
import sys

import numpy as np
import pytest

import jaxik
from jaxik.cli import main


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
])
def test_fk_command_errors(args, match):
    with pytest.raises(SystemExit, match=match):
        main(args)


def test_console_script_entry_point():
    r = subprocess.run([sys.executable, "-m", "jaxik.cli", "fk", "--robot", "puma"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "pose (4x4" in r.stdout


def test_solve_command_round_trip_through_files(tmp_path, capsys):
    import pandas as pd

    chain = jaxik.load_robot("puma")
    q = chain.random_q(24, seed=3)
    T = np.asarray(jaxik.fk(chain, q)).reshape(24, 16)
    src = tmp_path / "targets.csv"
    np.savetxt(src, T, delimiter=",")
    out = tmp_path / "solutions.csv"
    assert main(["solve", "--robot", "puma", "--targets", str(src), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "success" in printed and "solves/s" in printed
    df = pd.read_csv(out)
    assert len(df) == 24 and list(df.columns[:6]) == list(chain.active_joint_names)
    ok = df["success"].to_numpy() == 1
    assert ok.mean() >= 0.8
    # every reported success is a real one: FK of the returned joints reaches the target
    Tq = np.asarray(jaxik.fk(chain, df.iloc[:, :6].to_numpy()))
    good = jaxik.metrics.thesis_success(Tq[ok], T.reshape(24, 4, 4)[ok])
    assert np.all(np.asarray(good))


def test_solve_command_rejects_malformed_files(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n4,5,6\n")
    with pytest.raises(SystemExit, match="bad.csv"):
        main(["solve", "--robot", "puma", "--targets", str(bad), "--quiet"])
