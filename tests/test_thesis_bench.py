"""The thesis experiments of benchmarks/thesis (run.py, make_results.py) on their quick sizes.

One subprocess runs ``run.py --quick --test 1,11,12`` (Test 1: PA10, JT and JPI, GPM*,
AxInPr(ijk), MNI1000, 100 mm / 10 deg, 64 targets; Tests 11-12: the S-figure and the praying ->
writing motion); the tests then check
the CSV's columns and numbers, and that make_results.py joins it with a published table. The
runner's re-check (``common.verify``) is tested directly on a result with a false claim.
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import pandas as pd
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "thesis"

EXPECTED = ["test", "key", "thesis_key", "robot", "setting", "n_targets", "success_pct",
            "recheck_failed", "in_range_pct", "reached_pct", "avg_iter_time_ms", "it_min", "it_max", "it_mean",
            "it_median", "it_sd", "it_mse", "time_mean_ms", "time_median_ms", "time_mse",
            "amortised_ms_per_target", "wall_s", "first_call_s"]


@pytest.fixture(scope="module")
def quick_test1(tmp_path_factory):
    out = tmp_path_factory.mktemp("thesis_out")
    cache = tmp_path_factory.mktemp("jaxik_cache")
    env = dict(__import__("os").environ, JAXIK_CACHE=str(cache))
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), "--quick", "--test",
                           "1,11,12", "--out", str(out), "--no-figures"], capture_output=True,
                          text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_quick_run_writes_tables(quick_test1):
    out, proc = quick_test1
    for name in ("test01.csv", "test01.md", "test01.json", "run_info_quick.json"):
        assert (out / name).is_file(), name
    df = pd.read_csv(out / "test01.csv")
    assert list(df.columns) == EXPECTED
    assert list(df.key) == ["PA10-JT", "PA10-JPI"]
    assert (df.test == 1).all() and (df.n_targets == 64).all()
    # progress lines on stderr
    assert "test 1: PA10 JPI-GPM*-AxInPr(ijk)-MNI1000" in proc.stderr
    meta = json.loads((out / "test01.json").read_text())
    assert meta["quick"] is True and meta["test"] == 1
    md = (out / "test01.md").read_text()
    assert "| PA10-JPI |" in md and "amortised" in md


def test_quick_numbers_are_sane(quick_test1):
    out, _ = quick_test1
    df = pd.read_csv(out / "test01.csv").set_index("key")
    for col in ("success_pct", "in_range_pct", "reached_pct"):
        assert df[col].between(0, 100).all(), col
    # every claimed success passed the forward-kinematics re-check (success_pct counts only
    # re-checked claims)
    assert (df.recheck_failed == 0).all()
    # GPM*: success is "pose reached", joint limits not required
    assert (df.success_pct == df.reached_pct).all()
    assert (df.in_range_pct <= df.reached_pct).all()
    assert (df.it_min >= 1).all() and (df.it_max <= 1000).all()
    assert ((df.it_min <= df.it_median) & (df.it_median <= df.it_max)).all()
    assert ((df.it_min <= df.it_mean) & (df.it_mean <= df.it_max)).all()
    assert (df.wall_s > 0).all() and (df.first_call_s >= df.wall_s * 0.5).all()
    # the per-target time estimates add up to the batch wall time
    n = df.n_targets
    assert ((df.time_mean_ms - df.amortised_ms_per_target).abs()
            <= 1e-9 * df.amortised_ms_per_target.abs() + 1e-12).all()
    assert ((df.time_mean_ms * n / 1e3 - df.wall_s).abs() <= 1e-9 + 1e-9 * df.wall_s).all()
    assert (abs(df.it_mse - df.it_sd / n.map(math.sqrt)) < 1e-9).all()
    # measured on the quick set (64 targets of seed 6): JPI solves all of them within
    # ~130 iterations at 100 mm / 10 deg, JT needs several times as many iterations
    jpi, jt = df.loc["PA10-JPI"], df.loc["PA10-JT"]
    assert jpi.success_pct >= 95.0
    assert jt.it_mean > 3 * jpi.it_mean
    assert jt.it_median > 3 * jpi.it_median
    assert jt.success_pct <= jpi.success_pct


def test_make_results_joins_published(quick_test1, tmp_path):
    out, _ = quick_test1
    pub = tmp_path / "published"
    pub.mkdir()
    pd.DataFrame(dict(test=[1, 1], key=["PA10-JT", "PA10-JPI"], robot=["pa10", "pa10"],
                      setting=["JT", "JPI"], success_pct=[49.0, 100.0],
                      it_mean=[832.3, 99.45])).to_csv(pub / "test01.csv", index=False)
    (tmp_path / "commentary.md").write_text("# c\n\n## Test 1\n\nJT is slow.\n\n## Test 2\n\nx\n")
    results = tmp_path / "RESULTS.md"
    proc = subprocess.run([sys.executable, str(BENCH / "make_results.py"), "--out", str(out),
                           "--published", str(pub), "--commentary",
                           str(tmp_path / "commentary.md"), "--results", str(results)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = results.read_text()
    assert "## Test 1:" in text and "JT is slow." in text
    jpi = next(line for line in text.splitlines() if line.startswith("| PA10-JPI |"))
    assert "100 / " in jpi and "99.45 / " in jpi
    assert "## Test 10" in text and "missing" in text


def test_runner_recheck_counts_a_false_claim_as_failure():
    """common.verify re-checks claims from q by FK: a claim whose q misses the target (here a
    result doctored to claim every target) is counted as a failure and reported."""
    sys.path.insert(0, str(BENCH))
    import numpy as np

    import common
    import jaxik

    ch = common.chain("PUMA")
    T = common.targets("PUMA", 6)
    cfg = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"
    res = jaxik.solve(ch, T, config=cfg)
    q = np.asarray(res.q).copy()
    q[:3] += 0.5                                          # three answers now miss by far
    fake = res._replace(q=q, success=np.ones(6, bool))
    ok = common.verify(ch, T, fake, cfg)
    real = np.asarray(res.success, bool)
    np.testing.assert_array_equal(ok, np.r_[np.zeros(3, bool), real[3:]])
    stats = common.summarize(fake, 1.0, 1.0, ok)
    assert stats["recheck_failed"] == 6 - int(real[3:].sum())
    assert stats["success_pct"] == 100.0 * real[3:].sum() / 6
    # with the real result nothing fails the re-check
    np.testing.assert_array_equal(common.verify(ch, T, res, cfg), real)


def test_quick_runs_of_the_trajectory_and_orr_experiments(quick_test1, tmp_path):
    """``run.py --quick --test 11,12`` (S-figure, praying -> writing; the same run as Test 1's)
    runs in CI: the S-figure
    within the thesis criterion and 1e-6 m, the generated motion within its speed limit and
    reaching the goal; Test 13's Table 6.5 and free-base sections (its speed and ORR-against-
    GPM sections are timing tables of APIs the suite tests elsewhere) run in this process:
    Table 6.5's phi iterates within 0.05 deg."""
    import pandas as pd

    out, _ = quick_test1
    for n in (11, 12):
        assert (out / f"test{n}_report.md").stat().st_size > 0
    t11 = pd.read_csv(out / "test11.csv")
    jpi = t11[t11["key"] == "JPI"].iloc[0]
    # the position error is each step's second-order remainder (test_control.test_s_figure
    # checks that identity); its peak, ~1e-6 m, moves with the last bits of rounding (9.0e-7 m
    # in this build, 1.2e-6 m in an unoptimised one), hence 2e-6 here
    assert jpi["thesis_ok_pct"] == 100.0 and jpi["pos_err_max_m"] <= 2e-6 and jpi["in_limits"]
    t12 = pd.read_csv(out / "test12.csv")
    assert t12["reached"].all() and (t12["max_speed"] <= 1.0 + 1e-9).all()
    sys.path.insert(0, str(BENCH))
    import common
    import t13_orr

    ctx = common.Context(out=tmp_path, quick=True, figures=False)
    rows, report = [], []
    t13_orr._table(ctx, rows, report)
    t13_orr._free(ctx, rows, report)
    assert any(line.startswith("### Table 6.5") for line in report)
    t13 = pd.DataFrame(rows)
    phi = t13[t13["key"].str.startswith("phi_deg")]
    assert len(phi) == 4
    assert (abs(phi["jaxik"].astype(float) - phi["published"].astype(float)) <= 0.05).all()
