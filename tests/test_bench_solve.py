"""benchmarks/bench_solve.py: its statistics, table layout, argument handling, the start-up
child's environment, the re-check of claimed successes against poses perturbed by known
amounts, and one tiny end-to-end run of the defaults table (no timing is asserted)."""

import csv
import importlib.util
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import jaxik

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_solve.py"


@pytest.fixture(scope="module")
def bs():
    spec = importlib.util.spec_from_file_location("bench_solve", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_latency_stats_match_sorted_order_statistics(bs):
    times = np.random.default_rng(3).permutation(np.arange(1, 101)) * 1e-3   # 1..100 ms
    s = bs.latency_stats(times)
    # linear interpolation between order statistics x_(k): rank p/100 * (n - 1)
    assert s["median_ms"] == pytest.approx(50.5)
    assert s["p90_ms"] == pytest.approx(90.1)
    assert s["p99_ms"] == pytest.approx(99.01)
    assert s["max_ms"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="times_s"):
        bs.latency_stats([])


def test_scaling_sizes(bs):
    assert bs.scaling_sizes(1000) == [1000]
    assert bs.scaling_sizes(99999) == [1000, 10000]
    assert bs.scaling_sizes(1000000) == [1000, 10000, 100000, 1000000]
    with pytest.raises(ValueError, match="scaling_max"):
        bs.scaling_sizes(999)


def test_format_table_aligns_columns(bs):
    cols = [("robot", ""), ("n", "d"), ("solves/s", ",.0f"), ("load", ".2f")]
    text = bs.format_table(cols, [("puma", 5, 12345.6, 1.5), ("pr2_right_arm", 10000, 7.0,
                                                               float("nan"))])
    lines = text.splitlines()
    assert lines[0].split() == ["robot", "n", "solves/s", "load"]
    assert set(lines[1]) == {"-"} and len(lines[1]) == len(lines[0])
    assert lines[2].split() == ["puma", "5", "12,346", "1.50"]
    assert lines[3].split() == ["pr2_right_arm", "10000", "7", "nan"]
    # text left-aligned, numbers right-aligned: every column ends at the same offset
    assert lines[2].index("5 ") + 1 == lines[3].index("10000 ") + len("10000")
    assert lines[2].endswith("1.50") and lines[3].endswith(" nan")
    assert lines[2].startswith("puma ") and lines[3].startswith("pr2_right_arm ")


def test_csv_path(bs):
    assert bs.csv_path("out/run", "defaults") == "out/run_defaults.csv"
    assert bs.csv_path("out/run.csv", "float32") == "out/run_float32.csv"


def test_arguments_and_table_selection(bs):
    a = bs.parse_args([])
    assert a.n == 10000 and a.seed == 0
    assert bs.selected_tables(a) == ("defaults", "latency", "startup", "float32")
    assert a.robots.split(",") == ["puma", "pa10", "pr2_right_arm", "exo", "panda", "ur5",
                                   "iiwa14"]
    q = bs.parse_args(["--quick", "--scaling", "--seed", "7"])
    assert q.n == 500 and q.seed == 7
    assert bs.selected_tables(q)[-1] == "scaling"
    assert bs.parse_args(["--quick", "--n", "64"]).n == 64
    for t in bs.TABLES:
        assert bs.selected_tables(bs.parse_args(["--only", t])) == (t,)
    with pytest.raises(SystemExit):
        bs.parse_args(["--only", "nonsense"])
    with pytest.raises(SystemExit):
        bs.parse_args(["--scaling-max", "10"])


def test_startup_env_has_no_caches_and_this_checkout_first(bs, tmp_path):
    base = {"JAX_COMPILATION_CACHE_DIR": "/somewhere", "PYTHONPATH": "/other",
            "JAX_ENABLE_COMPILATION_CACHE": "true", "HOME": "/home/x"}
    env = bs.startup_env(str(tmp_path), base)
    assert "JAX_COMPILATION_CACHE_DIR" not in env
    assert env["JAX_ENABLE_COMPILATION_CACHE"] == "false"
    assert env["JAXIK_CACHE"] == str(tmp_path)
    assert env["PYTHONPATH"].split(os.pathsep) == [str(_PATH.parents[1]), "/other"]
    assert env["HOME"] == "/home/x"
    assert base["JAX_COMPILATION_CACHE_DIR"] == "/somewhere"       # the input is left alone
    compile(bs.STARTUP_CHILD, "<startup child>", "exec")


def test_verify_against_known_perturbations(bs):
    chain = jaxik.load_robot("puma")
    q = chain.random_q((6,), seed=11)
    T = np.asarray(jaxik.fk(chain, q)).copy()
    # targets moved by known amounts from the exact pose of q
    T[1, :3, 3] += np.array([0.54e-6, 0.0, 0.72e-6])        # 0.9e-6 m: passes
    T[2, :3, 3] += np.array([0.0, 1.5e-6, 0.0])             # 1.5e-6 m: fails
    T[3, :3, :3] = T[3, :3, :3] @ _rot_z(2e-6)               # 2e-6 rad: fails at 1e-6 rad
    T[4, :3, :3] = T[4, :3, :3] @ _rot_z(0.5e-6)             # passes
    claimed = np.array([True, True, True, True, True, False])
    v = bs.verify(chain, T, SimpleNamespace(q=q, success=claimed))
    assert v["passes"].tolist() == [True, True, False, False, True, True]
    assert v["verified"].tolist() == (v["passes"] & claimed).tolist()
    assert not v["verified"][5]                              # not claimed: never verified
    assert v["false"] == int(np.sum(claimed & ~v["passes"]))
    assert v["false"] == 2
    # looser tolerances accept the 2e-6 rad and 1.5e-6 m targets
    loose = bs.verify(chain, T, SimpleNamespace(q=q, success=claimed), 5e-6, 5e-6)
    assert loose["passes"].all() and loose["false"] == 0
    # a limited joint outside its limits fails although the pose is exact
    lim = np.flatnonzero(np.asarray(chain.limited, bool))
    qo = q.copy()
    qo[0, lim[0]] = np.asarray(chain.upper)[lim[0]] + 0.1
    To = np.asarray(jaxik.fk(chain, qo))
    vo = bs.verify(chain, To, SimpleNamespace(q=qo, success=np.ones(6, bool)))
    assert vo["passes"].tolist() == [False] + [True] * 5 and vo["false"] == 1
    assert vo["pose_ok"].all() and vo["false_range"] == 1
    assert vo["range_excess"] == pytest.approx(0.1, abs=1e-12)
    assert v["false_range"] == 0 and v["range_excess"] == 0.0


def test_defaults_table_end_to_end(bs, tmp_path, capsys):
    args = bs.parse_args(["--n", "8", "--robots", "puma", "--seed", "3",
                          "--csv", str(tmp_path / "run")])
    cache = {}
    rows = bs.defaults_table(args, cache)
    assert len(rows) == 1
    name, dof, n, succ, ver, false, rate, cold, mean_it, mean_trials, load = rows[0]
    assert (name, dof, n) == ("puma", 6, 8)
    assert 0 <= ver <= succ <= 100 and false == 0
    assert rate > 0 and cold > 0 and mean_it > 0 and mean_trials >= 1
    # the cached targets are the documented ones
    chain = jaxik.load_robot("puma")
    np.testing.assert_array_equal(cache["puma"]["T"],
                                  np.asarray(jaxik.fk(chain, chain.random_q((8,), seed=3))))
    with open(tmp_path / "run_defaults.csv") as f:
        got = list(csv.reader(f))
    assert got[0][:3] == ["robot", "dof", "n"] and got[1][:3] == ["puma", "6", "8"]
    out = capsys.readouterr().out
    assert "defaults table" in out and "verified %" in out
