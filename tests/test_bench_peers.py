"""benchmarks/bench_peers.py: the parts that need no roboticstoolbox (constraints file, the
elementary-transform decomposition of a chain, the result table, the install failure
message), and, where roboticstoolbox is installed, the peer model and one ik_LM round trip.
The strict re-check is benchkit.recheck (test_benchkit.py)."""

import importlib.metadata
import importlib.util
import subprocess
import time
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


def test_strict_check_allows_no_range_slack(bp):
    """The re-check of both libraries' answers wants every limited joint within its limits
    exactly (benchkit.recheck's default allows 1e-12)."""
    chain = jaxik.load_robot("puma")
    q = chain.random_q((2,), seed=2)
    lim = np.flatnonzero(np.asarray(chain.limited, bool))[0]
    q[0, lim] = chain.upper[lim] + 1e-13
    T = np.asarray(jaxik.fk(chain, q))
    chk = bp.recheck(chain, q, T, np.ones(2, bool), **bp.STRICT_CHECK)
    assert chk["verified"].tolist() == [False, True] and chk["pose_ok"].all()
    assert bp.recheck(chain, q, T)["verified"].all()


def test_peer_model_and_ik_lm_round_trip(bp):
    rtb = pytest.importorskip("roboticstoolbox")
    chain = jaxik.load_robot("pa10")
    ets, robot, joints = bp.build_peer(rtb, chain)
    assert bp.check_peer_fk(chain, ets, robot, joints, n=10) <= 1e-9
    T = np.asarray(jaxik.ee_poses(chain, chain.random_q((5,), seed=3)))[:, 0]
    kw = dict(ilimit=30, slimit=100, tol=bp.DEFAULT_TOL, joint_limits=True, method="chan", k=1.0)
    q, ok, searches, iters, dt = bp.run_peer(ets.ik_LM, T, len(joints), joints, chain.dof, **kw)
    assert ok.all() and np.all(searches >= 1) and dt > 0
    np.testing.assert_array_equal(bp.recheck(chain, q, T, ok, **bp.STRICT_CHECK)["verified"], ok)


# ---------------------------------------------------------------------- parallel peer helpers
@pytest.mark.parametrize("n,parts", [(10, 3), (10000, 2), (7, 7), (3, 5), (1, 1), (200, 16)])
def test_split_chunks_contiguous_balanced_cover(bp, n, parts):
    ranges = bp.split_chunks(n, parts)
    assert len(ranges) == min(n, parts)
    assert ranges[0][0] == 0 and ranges[-1][1] == n
    for (a, b), (c, _) in zip(ranges, ranges[1:]):
        assert b == c                                   # contiguous, in order
    sizes = [b - a for a, b in ranges]
    assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
    assert sorted(sizes, reverse=True) == sizes        # the longer chunks come first
    assert sum(sizes) == n


def test_split_chunks_edge_cases_and_bad_input(bp):
    assert bp.split_chunks(0, 4) == []
    assert bp.split_chunks(5, 2) == [(0, 3), (3, 5)]
    for bad_n in (-1, 2.5, True):
        with pytest.raises(ValueError, match="n must"):
            bp.split_chunks(bad_n, 2)
    for bad_parts in (0, -3, 1.0, False):
        with pytest.raises(ValueError, match="parts must"):
            bp.split_chunks(4, bad_parts)


class _FakeSolution:
    def __init__(self, q, success, searches, iterations):
        self.q, self.success, self.searches, self.iterations = q, success, searches, iterations


def _fake_solver(T, shift=0.0):
    """A deterministic stand-in for ik_LM: q from the target's translation, success when the
    x coordinate is positive."""
    x, y, z = T[:3, 3]
    return _FakeSolution(np.array([x, y, z + shift]), x > 0, 1 + int(abs(y) * 10) % 3,
                         int(abs(z) * 100) % 7)


def _targets(n, seed=0):
    rng = np.random.default_rng(seed)
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def test_solve_each_collects_every_answer(bp):
    T = _targets(9)
    q, ok, searches, iters = bp.solve_each(_fake_solver, T, shift=0.5)
    np.testing.assert_array_equal(q, T[:, :3, 3] + [0, 0, 0.5])
    np.testing.assert_array_equal(ok, T[:, 0, 3] > 0)
    assert searches.dtype.kind == "i" and iters.dtype.kind == "i"
    for i in range(9):
        s = _fake_solver(T[i])
        assert (searches[i], iters[i]) == (s.searches, s.iterations)


def test_chunked_answers_merge_back_in_target_order(bp):
    T = _targets(23, seed=3)
    whole = bp.solve_each(_fake_solver, T)
    ranges = bp.split_chunks(len(T), 4)
    parts = [bp.solve_each(_fake_solver, T[a:b]) for a, b in ranges]
    merged = bp.merge_chunks(parts, ranges, len(T))
    for m, w in zip(merged, whole):
        np.testing.assert_array_equal(m, w)
    # order of the chunk results matters: swapped chunks are put where their ranges say
    rev = bp.merge_chunks(parts[::-1], ranges[::-1], len(T))
    np.testing.assert_array_equal(rev[0], whole[0])


def test_merge_chunks_refuses_bad_coverage(bp):
    T = _targets(6)
    ranges = [(0, 3), (3, 6)]
    parts = [bp.solve_each(_fake_solver, T[a:b]) for a, b in ranges]
    with pytest.raises(ValueError, match="exactly once"):
        bp.merge_chunks(parts, [(0, 3), (2, 5)], 6)
    with pytest.raises(ValueError, match="chunks"):
        bp.merge_chunks(parts[:1], ranges, 6)
    with pytest.raises(ValueError, match="rows"):
        bp.merge_chunks([parts[0], parts[0]], [(0, 3), (3, 5)], 5)


def test_run_peer_puts_path_joints_in_place(bp):
    T = _targets(5, seed=1)
    q, ok, searches, iters, dt = bp.run_peer(_fake_solver, T, 3, [4, 0, 2], 6, repeat=2)
    assert q.shape == (5, 6) and dt > 0
    np.testing.assert_array_equal(q[:, [4, 0, 2]], T[:, :3, 3])
    np.testing.assert_array_equal(q[:, [1, 3, 5]], 0)


class _FakeRTB:
    """Just enough of roboticstoolbox's ET / ETS / Robot to check that the peer model is the
    product of the segment items in order (fkine computed here with numpy)."""

    class ET:
        @staticmethod
        def SE3(T):
            return ("SE3", np.array(T))

        @staticmethod
        def Rz():
            return ("Rz", None)

        @staticmethod
        def tz():
            return ("tz", None)

    class ETS:
        def __init__(self, items):
            self.items = list(items)
            self.n = sum(k != "SE3" for k, _ in self.items)
            self.qlim = None

        def fkine(self, q):
            T, j = np.eye(4), 0
            for kind, v in self.items:
                if kind == "SE3":
                    T = T @ v
                    continue
                M = np.eye(4)
                if kind == "Rz":
                    c, s = np.cos(q[j]), np.sin(q[j])
                    M[:2, :2] = [[c, -s], [s, c]]
                else:
                    M[2, 3] = q[j]
                T, j = T @ M, j + 1

            class _SE3:
                A = T
            return _SE3()

    class Robot:
        def __init__(self, ets, name):
            self.ets, self.name, self.qlim = ets, name, None

        def fkine(self, q):
            return self.ets.fkine(q)


@pytest.mark.parametrize("name", ["puma", "exo"])
def test_build_peer_with_a_fake_toolbox_matches_jaxik_fk(bp, name):
    chain = jaxik.load_robot(name)
    ets, robot, joints = bp.build_peer(_FakeRTB, chain)
    assert ets.n == chain.dof and robot.name == f"{chain.name}_rtb"
    lo, hi = chain.nominal_limits()
    np.testing.assert_allclose(ets.qlim, np.stack([lo, hi]))
    np.testing.assert_allclose(robot.qlim, np.stack([lo, hi]))
    assert bp.check_peer_fk(chain, ets, robot, joints, n=12) <= 1e-9
    # a model with one joint's axis wrong is refused before anything is timed
    k = next(i for i, (kind, _) in enumerate(ets.items) if kind == "Rz")
    ets.items[k] = ("tz", None)
    with pytest.raises(RuntimeError, match="disagrees"):
        bp.check_peer_fk(chain, ets, robot, joints, n=12)


# ---------------------------------------------------------------------- jaxik rows, tables
def test_jaxik_kwargs_and_label(bp):
    assert bp.jaxik_kwargs() == {} and bp.jaxik_kwargs("", "") == {}
    assert bp.jaxik_label({}) == "jaxik solve_batch(chain, T)"
    kw = bp.jaxik_kwargs("DLS-STRICT", "kdtree:10")
    assert kw == {"config": "DLS-STRICT", "seeds": "kdtree:10"}
    assert bp.jaxik_label(kw) == \
        "jaxik solve_batch(chain, T, config='DLS-STRICT', seeds='kdtree:10')"


def _row(robot, library, sps, workers=None, **kw):
    r = dict(robot=robot, solver=f"{library} x", library=library, api="ets", workers=workers,
             reported=100.0, verified=99.5, false_successes=1, solves_per_s=sps,
             verified_per_s=sps * 0.995, seconds=200 / sps, first_call_s=None, startup_s=None,
             x_parallel=None, x_single=None, notes="")
    r.update(kw)
    return r


def test_add_ratios_divides_by_the_same_robots_peer_rows(bp):
    rows = [_row("puma", "jaxik", 30000.0, first_call_s=4.2),
            _row("puma", "rtb", 6000.0, workers=1), _row("puma", "rtb", 10000.0, workers=2),
            _row("pa10", "jaxik", 5000.0), _row("pa10", "rtb", 2500.0, workers=2),
            _row("pa10", "rtb", 99.0, workers=1, api="robot")]
    bp.add_ratios(rows, 2)
    assert rows[0]["x_parallel"] == pytest.approx(3.0)
    assert rows[0]["x_single"] == pytest.approx(5.0)
    assert rows[3]["x_parallel"] == pytest.approx(2.0)
    assert rows[3]["x_single"] is None           # no 1-worker ETS row for pa10
    assert all(r["x_parallel"] is None for r in rows if r["library"] == "rtb")


def test_tables_show_every_row_and_blank_missing_values(bp):
    rows = bp.add_ratios([_row("puma", "jaxik", 30000.0, first_call_s=4.234),
                          _row("puma", "rtb", 10000.0, workers=2, startup_s=2.5)], 2)
    cols = bp.table_columns(2)
    names = [c[0] for c in cols]
    for want in ("success %", "verified %", "solves/s warm", "cold 1st call s",
                 "pool start-up s", "jaxik/ik_LM (2 workers)", "workers"):
        assert want in names
    # as main() writes peers.md and prints the table
    md = bp.benchkit.format_markdown(cols, rows).splitlines()
    assert len(md) == 4 and md[1].count("---") == len(cols)
    cells = [c.strip() for c in md[2].strip("|").split("|")]
    got = dict(zip(names, cells))
    assert got["solves/s warm"] == "30000" and got["cold 1st call s"] == "4.23"
    assert got["jaxik/ik_LM (2 workers)"] == "3.00" and got["workers"] == ""
    assert got["pool start-up s"] == "" and got["jaxik/ik_LM (1 worker)"] == ""
    assert got["false ok"] == "1" and got["robot"] == "puma"
    peer = dict(zip(names, [c.strip() for c in md[3].strip("|").split("|")]))
    assert peer["workers"] == "2" and peer["pool start-up s"] == "2.50"
    assert peer["cold 1st call s"] == ""
    text = bp.benchkit.format_table(cols, rows).splitlines()
    assert len(text) == 4 and text[0].startswith("robot") and set(text[1]) == {"-"}
    assert "30000" in text[2] and "3.00" in text[2] and "2.50" in text[3]


def test_parallel_ik_lm_pool_round_trip(monkeypatch):
    pytest.importorskip("roboticstoolbox")
    # the spawned workers import this module by name, so load it the way they will
    monkeypatch.syspath_prepend(str(_PATH.parent))
    monkeypatch.delitem(__import__("sys").modules, "bench_peers", raising=False)
    mod = importlib.import_module("bench_peers")
    chain = jaxik.load_robot("puma")
    items, joints = mod.serial_segments(chain)
    T = np.asarray(jaxik.ee_poses(chain, chain.random_q((6,), seed=5)))[:, 0]
    kw = dict(ilimit=30, slimit=100, tol=mod.DEFAULT_TOL, joint_limits=True, method="chan",
              k=1.0)
    out = mod.run_peer_pool(items, T, 2, kw)
    assert out["workers"] == 2 and len(out["pids"]) == 2 and out["startup_s"] > 0
    assert out["seconds"] > 0 and out["q"].shape == (6, len(joints))
    q = np.zeros((6, chain.dof))
    q[:, joints] = out["q"]
    chk = mod.recheck(chain, q, T, out["success"], **mod.STRICT_CHECK)
    assert out["success"].all() and chk["verified"].all()


# ---------------------------------------------------------------------- batch sizes
def test_parse_sizes_in_order(bp):
    assert bp.parse_sizes("100,1000,10000") == [100, 1000, 10000]
    assert bp.parse_sizes(" 300 , 100") == [300, 100]
    assert bp.parse_sizes("10_000") == [10000]
    assert bp.parse_sizes("7") == [7]


@pytest.mark.parametrize("text,match", [("", "at least one"), (",", "at least one"),
                                        ("100,,200", "empty"), ("100,abc", "positive"),
                                        ("1e4", "positive"), ("0", "positive"),
                                        ("-5,10", "positive"), ("100,200,100", "twice")])
def test_parse_sizes_refuses_bad_lists(bp, text, match):
    with pytest.raises(ValueError, match=match):
        bp.parse_sizes(text)


def test_batch_sizes_sizes_win_over_n_and_quick(bp):
    assert bp.batch_sizes("100,300", 10000, quick=True) == [100, 300]
    assert bp.batch_sizes("", 10000) == [10000]
    assert bp.batch_sizes(None, 10000, quick=True) == [200]
    assert bp.batch_sizes("", 42) == [42]
    with pytest.raises(ValueError, match="--n"):
        bp.batch_sizes("", 0)


def test_main_refuses_bad_sizes_before_any_work(bp):
    with pytest.raises(SystemExit, match="twice"):
        bp.main(["--sizes", "100,100", "--no-install"])
    with pytest.raises(SystemExit, match="--n must be positive"):
        bp.main(["--n", "0", "--no-install"])
    with pytest.raises(SystemExit, match="latency"):
        bp.main(["--latency-calls", "-1", "--no-install"])


def test_add_ratios_pairs_rows_of_the_same_robot_and_size(bp):
    rows = [_row("puma", "jaxik", 3000.0, n=100), _row("puma", "jaxik", 40000.0, n=1000),
            _row("puma", "rtb", 1000.0, workers=2, n=100),
            _row("puma", "rtb", 8000.0, workers=2, n=1000),
            _row("puma", "rtb", 600.0, workers=1, n=100),
            _row("puma", "rtb", 5000.0, workers=1, n=1000),
            _row("pa10", "jaxik", 9999.0, n=100),
            _row("pa10", "rtb", 100.0, workers=2, n=1000)]   # another size: no pair
    bp.add_ratios(rows, 2)
    assert rows[0]["x_parallel"] == pytest.approx(3.0)
    assert rows[0]["x_single"] == pytest.approx(5.0)
    assert rows[1]["x_parallel"] == pytest.approx(5.0)
    assert rows[1]["x_single"] == pytest.approx(8.0)
    assert rows[6]["x_parallel"] is None and rows[6]["x_single"] is None


def test_order_rows_by_robot_then_size_keeping_run_order(bp):
    rows = [_row("puma", "jaxik", 1.0, n=100), _row("puma", "jaxik", 2.0, n=300),
            _row("pa10", "jaxik", 3.0, n=300), _row("puma", "rtb", 4.0, workers=1, n=100),
            _row("puma", "rtb", 5.0, workers=1, n=300), _row("pa10", "rtb", 6.0, n=300),
            _row("puma", "rtb", 7.0, workers=2, n=100)]
    got = bp.order_rows(rows, ["puma", "pa10"], [100, 300])
    assert [r["solves_per_s"] for r in got] == [1.0, 4.0, 7.0, 2.0, 5.0, 3.0, 6.0]


def test_table_has_an_n_column(bp):
    cols = bp.table_columns(2)
    assert [c[0] for c in cols][:3] == ["robot", "n", "solver"]
    md = bp.benchkit.format_markdown(cols, [_row("puma", "jaxik", 30000.0, n=300)])
    cells = [c.strip() for c in md.splitlines()[2].strip("|").split("|")]
    assert cells[:2] == ["puma", "300"]


# ---------------------------------------------------------------------- latency
def test_time_each_times_every_call_and_finishes_it(bp):
    seen, finished = [], []

    def call(t):
        seen.append(t)
        return 10 * t

    outs, secs = bp.time_each(call, [1, 2, 3], finished.append)
    assert seen == [1, 2, 3] and outs == [10, 20, 30] and finished == [10, 20, 30]
    assert secs.shape == (3,) and np.all(secs >= 0)
    outs, secs = bp.time_each(call, [])
    assert outs == [] and secs.shape == (0,)


def test_latency_stats_percentiles_in_ms(bp):
    st = bp.latency_stats(np.arange(1, 101) * 1e-3)       # 1 .. 100 ms
    assert st["calls"] == 100
    assert st["median_ms"] == pytest.approx(50.5)
    assert st["p90_ms"] == pytest.approx(90.1)
    assert st["p99_ms"] == pytest.approx(99.01)
    one = bp.latency_stats([0.002])
    assert one == dict(calls=1, median_ms=pytest.approx(2.0), p90_ms=pytest.approx(2.0),
                       p99_ms=pytest.approx(2.0))
    empty = bp.latency_stats([])
    assert empty["calls"] == 0 and np.isnan(empty["median_ms"]) and np.isnan(empty["p99_ms"])


def test_latency_row_ratio_of_medians(bp):
    jx = dict(bp.latency_stats([0.001, 0.002, 0.003]), reported=100.0, verified=100.0)
    pr = dict(bp.latency_stats([0.004, 0.004, 0.005]), reported=100.0, verified=98.0)
    row = bp.latency_row("puma", jx, pr, notes="x")
    assert row["robot"] == "puma" and row["calls"] == 3 and row["notes"] == "x"
    assert row["jaxik_median_ms"] == pytest.approx(2.0)
    assert row["rtb_median_ms"] == pytest.approx(4.0)
    assert row["x_median"] == pytest.approx(0.5)
    assert row["rtb_verified"] == 98.0
    assert set(bp.LATENCY_FIELDS) <= set(row)
    alone = bp.latency_row("pa10", jx)
    assert alone["x_median"] is None and alone["rtb_median_ms"] is None
    md = bp.benchkit.format_markdown(bp.latency_columns(), [row, alone]).splitlines()
    names = [c[0] for c in bp.latency_columns()]
    got = dict(zip(names, [c.strip() for c in md[2].strip("|").split("|")]))
    assert got["jaxik median ms"] == "2.000" and got["ik_LM median ms"] == "4.000"
    assert got["jaxik/ik_LM median"] == "0.50" and got["ik_LM verified %"] == "98.00"
    got = dict(zip(names, [c.strip() for c in md[3].strip("|").split("|")]))
    assert got["ik_LM median ms"] == "" and got["jaxik/ik_LM median"] == ""


def test_run_peer_latency_warms_up_then_times_each_target(bp):
    T, T_warm = _targets(4, seed=2), _targets(3, seed=9)
    calls = []

    def solver(t, shift=0.0):
        calls.append(t[:3, 3].copy())
        return _fake_solver(t, shift)

    q, ok, secs = bp.run_peer_latency(solver, T, T_warm, [2, 0, 5], 6, shift=0.25)
    assert len(calls) == 7                                  # 3 warm-up + 4 timed
    np.testing.assert_array_equal(np.array(calls[:3]), T_warm[:, :3, 3])
    assert q.shape == (4, 6) and secs.shape == (4,)
    np.testing.assert_array_equal(q[:, [2, 0, 5]], T[:, :3, 3] + [0, 0, 0.25])
    np.testing.assert_array_equal(q[:, [1, 3, 4]], 0)
    np.testing.assert_array_equal(ok, T[:, 0, 3] > 0)


def test_main_writes_sizes_and_latency_tables(bp, monkeypatch, tmp_path, capsys):
    """main's wiring with jaxik's solves faked (no compilation, no roboticstoolbox): one row
    per size with its n, the latency table and file, the sizes in the markdown header."""
    sizes_seen, lat_seen = [], []

    class _Res:
        iterations = np.zeros(1)

    def fake_run_jaxik(chain, T, T_warmup, kwargs=None, repeat=1, min_seconds=0.0):
        assert T.shape == T_warmup.shape and not np.allclose(T, T_warmup)
        assert min_seconds == 1.0   # --min-seconds' default
        sizes_seen.append((len(T), repeat))
        return _Res(), np.zeros((len(T), chain.dof)), np.zeros(len(T), bool), 1.5, 0.01

    def fake_latency(chain, T, T_warmup, kwargs=None):
        lat_seen.append((len(T), len(T_warmup)))
        return (np.zeros((len(T), chain.dof)), np.zeros(len(T), bool),
                np.full(len(T), 1e-3), 0)

    monkeypatch.setattr(bp, "ensure_peer", lambda install=True: None)
    monkeypatch.setattr(bp, "run_jaxik", fake_run_jaxik)
    monkeypatch.setattr(bp, "run_jaxik_latency", fake_latency)
    # few distinct batch shapes: the re-check compiles once per shape
    bp.main(["--sizes", "3,2", "--robots", "puma", "--repeat", "2", "--latency-calls", "2",
             "--out", str(tmp_path)])
    assert sizes_seen == [(3, 2), (2, 2)] and lat_seen == [(2, 20)]
    import csv
    with open(tmp_path / "peers.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["robot"], r["n"]) for r in rows] == [("puma", "3"), ("puma", "2")]
    with open(tmp_path / "peers_latency.csv") as f:
        lat = list(csv.DictReader(f))
    assert len(lat) == 1 and lat[0]["calls"] == "2"
    assert float(lat[0]["jaxik_median_ms"]) == pytest.approx(1.0) and lat[0]["x_median"] == ""
    md = (tmp_path / "peers.md").read_text()
    assert md.startswith("# jaxik vs roboticstoolbox-python ik_LM (n = 3, 2 per robot)")
    assert "## Single-target latency" in md and "| robot | n | solver |" in md
    out = capsys.readouterr().out
    assert "jaxik median ms" in out and "batch sizes n = 3, 2" in out
    # --latency-calls 0: no latency rows, no latency file
    lat_seen.clear()
    bp.main(["--n", "3", "--robots", "puma", "--latency-calls", "0", "--out",
             str(tmp_path / "b")])
    assert sizes_seen[-1] == (3, 1) and lat_seen == []
    assert not (tmp_path / "b" / "peers_latency.csv").exists()
    assert "Single-target latency" not in (tmp_path / "b" / "peers.md").read_text()


def test_jaxik_latency_compiles_nothing_once_warm(bp):
    chain = jaxik.load_robot("puma")
    T = bp.random_targets(chain, 3, 1)
    q, ok, secs, compiles = bp.run_jaxik_latency(chain, T, bp.random_targets(chain, 2, 2))
    assert q.shape == (3, chain.dof) and ok.shape == (3,) and secs.shape == (3,)
    assert compiles == 0 and np.all(secs > 0)
    chk = bp.recheck(chain, q, T, ok, **bp.STRICT_CHECK)
    assert chk["false"] == 0


def test_best_of_passes_fills_min_seconds(bp):
    """``repeat`` passes, then more until they add up to ``min_seconds`` (at most
    MAX_PASSES); the first pass's result and the fastest pass's time come back."""
    calls = []

    def call():
        calls.append(len(calls))
        if len(calls) == 2:
            time.sleep(0.002)
        return len(calls)

    first, best = bp.best_of_passes(call, repeat=3, min_seconds=0.0)
    assert first == 1 and len(calls) == 3 and best < 0.002
    calls.clear()
    first, best = bp.best_of_passes(call, repeat=1, min_seconds=0.01)
    assert first == 1 and 5 <= len(calls) <= bp.MAX_PASSES
    calls.clear()
    bp.best_of_passes(call, repeat=2, min_seconds=1e9)
    assert len(calls) == bp.MAX_PASSES
