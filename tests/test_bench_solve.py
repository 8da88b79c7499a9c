"""benchmarks/bench_solve.py: its statistics, argument handling, the start-up child's
environment, the table runners by name, the printed / CSV table output, and one tiny
end-to-end run of the defaults table (no timing is asserted). Its helpers (targets, re-check,
timing, tables) are benchmarks/benchkit.py's, tested in test_benchkit.py."""

import csv
import importlib.util
import os
from pathlib import Path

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


def test_every_table_has_a_runner(bs):
    assert set(bs.RUNNERS) == set(bs.TABLES)
    assert set(bs.DEFAULT_TABLES) <= set(bs.TABLES)


def test_emit_prints_the_table_and_writes_its_csv_rows(bs, tmp_path, capsys):
    args = bs.parse_args(["--csv", str(tmp_path / "run")])
    cols = [("robot", ""), ("success %", ".1f"), ("speedup", lambda v: f"{v:.1f}x")]
    bs.emit(args, "baseline", "baseline table", cols, ["robot", "success", "speedup"],
            [("puma", 97.5, 12.25)], csv_rows=[("puma", 0.975, 12.25)])
    out = capsys.readouterr().out.splitlines()
    assert out[1] == "baseline table"
    assert out[2].split() == ["robot", "success", "%", "speedup"]
    assert out[4].split() == ["puma", "97.5", "12.2x"]
    with open(tmp_path / "run_baseline.csv") as f:
        assert list(csv.reader(f)) == [["robot", "success", "speedup"],
                                       ["puma", "0.975", "12.25"]]
    assert out[-1] == f"(written {tmp_path / 'run_baseline.csv'})"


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
