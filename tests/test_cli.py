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
