"""benchmarks/benchkit.py, the helpers the benchmark scripts share: targets, the FK re-check
of claimed successes against poses perturbed by known amounts, the timing and compile
counting, memory and machine lines, and the table formatting (text, markdown, CSV)."""

import csv
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pandas as pd
import pytest

import jaxik

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bk():
    if str(_BENCH) not in sys.path:      # as the scripts find it (sys.path[0])
        sys.path.insert(0, str(_BENCH))
    import benchkit

    return benchkit


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------- targets
def test_random_targets_are_fk_of_random_q(bk):
    chain = jaxik.load_robot("pr2")           # a tree: ee selects the end effector
    for ee in (0, 1):
        q, T = bk.random_targets(chain, 5, 4, ee=ee, return_q=True)
        np.testing.assert_array_equal(q, chain.random_q((5,), seed=4))
        np.testing.assert_array_equal(T, np.asarray(jaxik.fk(chain, q, ee)))
        assert T.shape == (5, 4, 4) and T.flags.c_contiguous
    np.testing.assert_array_equal(bk.random_targets(chain, 5, 4),
                                  np.asarray(jaxik.ee_poses(chain, q))[:, 0])


# ---------------------------------------------------------------------- re-check
def test_recheck_against_known_perturbations(bk):
    chain = jaxik.load_robot("puma")
    q = chain.random_q((6,), seed=11)
    T = np.asarray(jaxik.fk(chain, q)).copy()
    # targets moved by known amounts from the exact pose of q
    T[1, :3, 3] += np.array([0.54e-6, 0.0, 0.72e-6])        # 0.9e-6 m: passes
    T[2, :3, 3] += np.array([0.0, 1.5e-6, 0.0])             # 1.5e-6 m: fails
    T[3, :3, :3] = T[3, :3, :3] @ _rot_z(2e-6)               # 2e-6 rad: fails at 1e-6 rad
    T[4, :3, :3] = T[4, :3, :3] @ _rot_z(0.5e-6)             # passes
    claimed = np.array([True, True, True, True, True, False])
    v = bk.recheck(chain, q, T, claimed)
    assert v["passes"].tolist() == [True, True, False, False, True, True]
    assert v["verified"].tolist() == (v["passes"] & claimed).tolist()
    assert not v["verified"][5]                              # not claimed: never verified
    assert v["false"] == int(np.sum(claimed & ~v["passes"])) == 2
    # the errors are the true pose errors: distance and rotation angle
    np.testing.assert_allclose(v["pos_err"][[0, 1, 2]], [0.0, 0.9e-6, 1.5e-6], atol=1e-12)
    np.testing.assert_allclose(v["rot_err"][[3, 4]], [2e-6, 0.5e-6], rtol=1e-6)
    # looser tolerances accept the 2e-6 rad and 1.5e-6 m targets
    loose = bk.recheck(chain, q, T, claimed, 5e-6, 5e-6)
    assert loose["passes"].all() and loose["false"] == 0
    # without claims every row counts as claimed
    np.testing.assert_array_equal(bk.recheck(chain, q, T)["verified"], v["passes"])
    # a limited joint outside its limits fails although the pose is exact
    lim = np.flatnonzero(np.asarray(chain.limited, bool))
    qo = q.copy()
    qo[0, lim[0]] = np.asarray(chain.upper)[lim[0]] + 0.1
    To = np.asarray(jaxik.fk(chain, qo))
    vo = bk.recheck(chain, qo, To, np.ones(6, bool))
    assert vo["passes"].tolist() == [False] + [True] * 5 and vo["false"] == 1
    assert vo["pose_ok"].all() and vo["false_range"] == 1 and not vo["in_range"][0]
    assert vo["range_excess"] == pytest.approx(0.1, abs=1e-12)
    assert v["false_range"] == 0 and v["range_excess"] == 0.0
    # ... unless the range is not required
    assert bk.recheck(chain, qo, To, require_in_range=False)["passes"].all()


def test_recheck_thesis_criterion_is_per_coordinate_and_axis(bk):
    chain = jaxik.load_robot("pa10")
    q = chain.random_q((3,), seed=5)
    T = np.asarray(jaxik.fk(chain, q)).copy()
    T[0, :3, 3] += [0.008, 0.008, 0.008]     # 13.9 mm away, 8 mm per coordinate
    T[1, :3, :3] = T[1, :3, :3] @ _rot_z(math.radians(0.9))
    T[2, :3, 3] += [0.011, 0.0, 0.0]
    v = bk.recheck(chain, q, T, None, 0.01, math.radians(1.0), criterion="thesis")
    assert v["passes"].tolist() == [True, True, False]
    assert v["pos_err"][0] == pytest.approx(0.008 * math.sqrt(3), rel=1e-9)
    g = bk.recheck(chain, q, T, None, 0.01, math.radians(1.0))     # geodesic: distance
    assert g["passes"].tolist() == [False, True, False]


def test_recheck_of_a_solver_result_and_wrong_answers(bk):
    chain = jaxik.load_robot("puma")
    q_true = chain.random_q((8,), seed=2)
    T = np.asarray(jaxik.fk(chain, q_true))
    res = jaxik.solve(chain, T, config=jaxik.RECOMMENDED_CONFIG + "-STRICT")
    success = np.asarray(res.success)
    assert success.sum() >= 4
    chk = bk.recheck(chain, res.q, T, res.success)
    np.testing.assert_array_equal(chk["verified"], success)
    assert np.all(chk["pos_err"][success] <= 1e-6) and np.all(chk["rot_err"][success] <= 1e-6)
    np.testing.assert_allclose(chk["pos_err"], np.asarray(res.pos_err), atol=1e-12)
    np.testing.assert_allclose(chk["rot_err"], np.asarray(res.rot_err), atol=1e-9)

    rep = np.ones(8, bool)
    assert bk.recheck(chain, q_true, T, rep)["verified"].all()
    bad = q_true.copy()
    T = T.copy()
    bad[0, 0] += 1e-4                       # pose off by far more than 1e-6
    bad[1] = np.nan                         # non-finite answer: a failure, not an exception
    lim = np.flatnonzero(np.asarray(chain.limited, bool))[0]
    bad[2, lim] = chain.upper[lim] + 1e-9   # a limited joint just out of range ...
    T[2] = np.asarray(jaxik.fk(chain, bad[2]))     # ... at its exact pose
    unlimited = np.flatnonzero(~np.asarray(chain.limited, bool))
    assert unlimited.size
    bad[3, unlimited] += 2 * np.pi          # an unlimited joint a whole turn out: still fine
    chk = bk.recheck(chain, bad, T, rep)
    assert list(chk["verified"][:4]) == [False, False, False, True]
    assert chk["pos_err"][0] > 1e-6 and not chk["pose_ok"][0]
    assert chk["pose_ok"][2] and not chk["in_range"][2]     # row 2 fails on the limit alone
    assert not chk["finite"][1] and np.isinf(chk["pos_err"][1]) and not chk["passes"][1]
    assert np.all(chk["verified"][4:]) and chk["false"] == 3
    # a range tolerance wider than the excess accepts row 2
    assert bk.recheck(chain, bad, T, rep, range_tol=1e-8)["verified"][2]


def test_recheck_judges_float32_answers_in_float64(bk):
    chain = jaxik.load_robot("pa10")
    q = chain.random_q((4,), seed=9)
    T = np.asarray(jaxik.fk(chain, q))
    r = SimpleNamespace(q=q.astype(np.float32), success=np.ones(4, bool))
    v = bk.recheck(chain, r.q, T, r.success)
    assert v["pos_err"].dtype == np.float64
    # float32 rounding of q (~1e-7 rad) moves the pose by more than 1e-9 m and less than 1e-4
    assert np.all(v["pos_err"] > 1e-9) and np.all(v["pos_err"] < 1e-4)
    assert bk.recheck(chain, r.q, T, r.success, 1e-4, 1e-4)["verified"].all()


# ---------------------------------------------------------------------- timing
def test_count_compiles_sees_the_first_call_only(bk):
    f = jax.jit(lambda x: jnp_sin_plus(x))
    x = np.arange(7.0)
    with bk.count_compiles() as first:
        jax.block_until_ready(f(x))
    with bk.count_compiles() as second:
        jax.block_until_ready(f(x + 1.0))
    assert first.count >= 1 and first.seconds > 0
    assert second.count == 0 and second.seconds == 0.0


def jnp_sin_plus(x):
    return jax.numpy.sin(x) + 1.25


def test_first_and_best_calls_once_plus_repeat(bk):
    calls = []

    def fn():
        calls.append(len(calls))
        return jax.numpy.asarray(len(calls))

    out, first, best = bk.first_and_best(fn, 3)
    assert len(calls) == 4 and int(out) == 4 and first >= 0 and 0 <= best < math.inf
    out, first, best = bk.first_and_best(fn, 0)
    assert len(calls) == 5 and best == math.inf
    out, t = bk.timed_call(lambda: (1, np.zeros(2)))
    assert out[0] == 1 and t >= 0


# ---------------------------------------------------------------------- memory, machine
def test_memory_readings(bk):
    if not Path("/proc/self/status").exists():
        pytest.skip("no /proc")
    rss, peak = bk.rss_mib(), bk.peak_rss_mib()
    assert 10 < rss <= peak < 1e6
    assert math.isnan(bk.proc_status_mib("NoSuchField"))
    bk.release_host_memory()


def test_machine_info_and_line(bk):
    info = bk.machine_info("pandas")
    for key in ("date", "platform", "processor", "cpu_count", "load_avg", "python", "jax",
                "jaxlib", "numpy", "pandas", "jaxik", "device", "x64", "peak_rss_mb"):
        assert key in info, key
    assert info["jax"] == jax.__version__ and info["pandas"] == pd.__version__
    assert info["x64"] == bool(jax.config.jax_enable_x64) and len(info["load_avg"]) == 3
    line = bk.machine_line(info)
    assert f"{info['cpu_count']} cores" in line and info["processor"] in line
    assert f"jax {jax.__version__}" in line and f"numpy {np.__version__}" in line
    assert ("x64 on" if info["x64"] else "x64 off") in line and "load average" in line
    assert len(bk.load_average()) == 3 and bk.cpu_model()


def test_importing_benchkit_imports_no_jax():
    """make_results.py uses the table helpers where only pandas is installed."""
    code = (f"import sys; sys.path.insert(0, {str(_BENCH)!r}); import benchkit; "
            "assert 'jax' not in sys.modules and 'jaxik' not in sys.modules, sorted(sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]


# ---------------------------------------------------------------------- tables
def test_format_table_aligns_columns(bk):
    cols = [("robot", ""), ("n", "d"), ("solves/s", ",.0f"), ("load", ".2f")]
    text = bk.format_table(cols, [("puma", 5, 12345.6, 1.5), ("pr2_right_arm", 10000, 7.0,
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


def test_format_rows_of_dicts_keys_none_and_functions(bk):
    cols = [("robot", ""), ("ok %", ".1f", "ok"), ("x", lambda v: f"{v:.1f}x", "ratio")]
    rows = [dict(robot="puma", ok=99.25, ratio=3.0), dict(robot="pa10", ok=None)]
    assert bk.format_rows(cols, rows) == [["puma", "99.2", "3.0x"], ["pa10", "", ""]]
    assert bk.format_rows(cols, [("exo", float("nan"), 0.5)]) == [["exo", "nan", "0.5x"]]


def test_markdown_tables(bk):
    md = bk.markdown_table(["a", "b|c"], [[1, "x|y"], [2.5, None]]).splitlines()
    assert md == ["| a | b\\|c |", "|---|---|", "| 1 | x\\|y |", "| 2.5 | None |"]
    assert bk.markdown_table(["a"], []) == "| a |\n|---|"
    assert bk.markdown_row([3, "z"]) == "| 3 | z |"
    cols = [("robot", ""), ("ok %", ".1f", "ok")]
    assert bk.format_markdown(cols, [dict(robot="puma", ok=99.25)]) == \
        "| robot | ok % |\n|---|---|\n| puma | 99.2 |"
    df = pd.DataFrame(dict(key=["A", "B"], n=[100.0, 7.0], t=[0.123456, 12345.678],
                           r=[float("nan"), 42.4242]))
    md = bk.frame_markdown(df, ["key", "t", "missing", "r"]).splitlines()
    assert md[0] == "| key | t | r |"
    assert md[2:] == ["| A | 0.1235 |  |", "| B | 12345.7 | 42.424 |"]
    assert [bk.format_cell(v) for v in (None, 3.0, float("inf"), 0.5, 99.5, 1e3 + 0.25, "s",
                                        7)] == ["", "3", "", "0.5000", "99.500", "1000.2",
                                                "s", "7"]


def test_write_csv_rows_and_dicts(bk, tmp_path):
    path = bk.write_csv(tmp_path / "sub" / "t.csv", ["a", "b"],
                        [(1, 2.5), dict(a="x", b=None, extra=0)])
    with open(path) as f:
        assert list(csv.reader(f)) == [["a", "b"], ["1", "2.5"], ["x", ""]]
