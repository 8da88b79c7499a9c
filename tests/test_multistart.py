"""Multi-start strategies (jaxik.multistart): success gains over a single start on a fixed hard
set, batch independence, shapes, determinism and input errors.

The hard set: 128 reachable PA10 targets (FK of random in-limit q, seed 7), solved from the
thesis's q0 with DLS(ADF)-VJM(TM)-AxInPr(ijk) at MNI 15, where a single start fails ~19%.
Rates measured when the tests were written are quoted next to each assertion."""

import jax
import numpy as np
import pytest

import jaxik
from jaxik import multistart as ms
from jaxik.kdtree import build_seed_index, seed_bank

CFG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI15"
CFG45 = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI45"  # 3 serial trials of 15 iterations


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    chain = jaxik.load_robot("pa10")
    q = chain.random_q((128,), seed=7)
    T = np.asarray(jaxik.fk(chain, q))
    cache = tmp_path_factory.mktemp("jaxik_cache")
    bank = seed_bank(chain, "random", n=4000, seed=0, cache_path=cache)
    index = build_seed_index(bank, cache_path=cache)
    single = ms.multistart_solve(chain, T, "single", config=CFG)
    return dict(chain=chain, T=T, index=index, single=single, cache=cache, results={})


def _run(setup, strategy, **kw):
    key = (strategy, tuple(sorted(kw.items())))
    if key not in setup["results"]:
        kw.setdefault("config", CFG)
        if strategy.startswith("kdtree"):
            kw.setdefault("bank", setup["index"])
        setup["results"][key] = ms.multistart_solve(setup["chain"], setup["T"], strategy, **kw)
    return setup["results"][key]


def test_single_start_is_hard_and_matches_solve(setup):
    r = setup["single"]
    rate = r.success.mean()
    assert 0.70 <= rate <= 0.90, rate  # measured 0.8125
    ref = jaxik.solve(setup["chain"], setup["T"], config=CFG)
    np.testing.assert_array_equal(r.success, np.asarray(ref.success))
    ok = r.success
    np.testing.assert_allclose(r.q[ok], np.asarray(ref.q)[ok], atol=1e-9)
    assert np.all(r.trial[ok] == 0) and np.all(r.trial[~ok] == -1)
    assert np.all(r.n_trials == 1)


@pytest.mark.parametrize("strategy,kw,min_gain,min_rate", [
    ("parallel:4", {}, 0.12, 0.96),            # measured 0.984
    ("kdtree:4:parallel", {}, 0.12, 0.97),     # measured 1.0 (RND4000 bank)
    ("stepwise:2", {}, 0.08, 0.92),            # measured 0.953
    ("serial:3", {"config": CFG45}, 0.05, 0.88),   # 3 x 15 iterations
    ("kdtree:3", {"config": CFG45}, 0.12, 0.97),   # 3 x 15 iterations, nearest first
    ("race:DLS(ADF)-VJM(TM)-AxInPr(ijk)|DLS(ADF)-VJM(LM)-AxInPr(ijk)|JPI-VJM(TM)-AxInPr(ijk)",
     {}, 0.08, 0.92),
])
def test_strategy_beats_single_start(setup, strategy, kw, min_gain, min_rate):
    base = setup["single"].success.mean()
    r = _run(setup, strategy, **kw)
    rate = r.success.mean()
    assert rate >= base + min_gain and rate >= min_rate, (strategy, rate, base)
    # bookkeeping: the reported winner is consistent with the fields
    assert np.all((r.trial >= 0) == r.success)
    assert np.all(r.n_trials >= 1)
    # success is the true pose criterion at the returned q (thesis 6.1.10: every coordinate
    # within 10 mm and every frame axis within 1 degree)
    Tq = np.asarray(jaxik.fk(setup["chain"], r.q))
    ok = np.asarray(jaxik.metrics.thesis_success(Tq[r.success], setup["T"][r.success]))
    assert ok.all()
    pos = np.linalg.norm(Tq[:, :3, 3] - setup["T"][:, :3, 3], axis=-1)
    np.testing.assert_allclose(pos, r.pos_err, atol=1e-9)


def test_parallel_stops_siblings_and_picks_first(setup):
    r = _run(setup, "parallel:4")
    # targets solved by trial 0 alone in the single run: mostly won by trial 0 (a random start
    # wins only by succeeding in an earlier round), and then with exactly the single-start q
    s = setup["single"].success
    w0 = s & (r.trial == 0)
    assert w0.sum() >= 0.5 * s.sum()
    np.testing.assert_allclose(r.q[w0], setup["single"].q[w0], atol=1e-9)
    # iterations spent: at most K * MNI, and the stopped siblings spent no more than the
    # winner rounded up to a whole round (5 iterations)
    assert np.all(r.iterations <= 4 * 15)
    win_it = setup["single"].iterations[s]
    assert np.all(r.iterations[s] <= 4 * (np.ceil(win_it / 5) * 5))
    assert set(np.unique(r.trial[r.success])) <= {0, 1, 2, 3}
    assert len(set(np.unique(r.trial[r.success]))) >= 3  # random starts do win


def test_serial_trials_budget(setup):
    r = _run(setup, "serial:3", config=CFG45)
    assert np.all(r.iterations <= 45)
    # trial k runs only where trials < k failed: n_trials = winner + 1 where solved
    ok = r.success
    np.testing.assert_array_equal(r.n_trials[ok], r.trial[ok] + 1)
    assert np.all(r.n_trials[~ok] == 3)


@pytest.mark.parametrize("strategy,kw", [("parallel:4", {}), ("serial:3", {"config": CFG45}),
                                         ("kdtree:4:parallel", {}), ("stepwise:2", {})])
def test_alone_equals_batch(setup, strategy, kw):
    batch = _run(setup, strategy, **kw)
    # a target won by a later trial, one won by trial 0 and (if any) an unsolved one
    picks = [int(np.flatnonzero(batch.trial == batch.trial.max())[0]),
             int(np.flatnonzero(batch.trial == 0)[0])]
    if (~batch.success).any():
        picks.append(int(np.flatnonzero(~batch.success)[0]))
    kw = dict(kw)
    kw.setdefault("config", CFG)
    if strategy.startswith("kdtree"):
        kw["bank"] = setup["index"]
    for i in picks:
        alone = ms.multistart_solve(setup["chain"], setup["T"][i], strategy, **kw)
        assert alone.q.shape == (7,)
        assert bool(alone.success) == bool(batch.success[i])
        assert int(alone.trial) == int(batch.trial[i])
        assert int(alone.iterations) == int(batch.iterations[i])
        if batch.success[i]:
            np.testing.assert_allclose(alone.q, batch.q[i], atol=1e-9)


def test_shapes_and_determinism(setup):
    chain = setup["chain"]
    T = setup["T"][:2].reshape(2, 1, 4, 4)
    r = ms.multistart_solve(chain, T, "parallel:4", config=CFG, seed=3)
    assert r.q.shape == (2, 1, 7)
    for f in ("success", "reached", "in_range", "iterations", "pos_err", "rot_err",
              "residual_norm", "status", "trial", "n_trials"):
        assert np.shape(getattr(r, f)) == (2, 1), f
    assert r.trial.dtype == np.int32 and r.success.dtype == bool
    r2 = ms.multistart_solve(chain, T, "parallel:4", config=CFG, seed=3)
    for a, b in zip(r, r2):
        np.testing.assert_array_equal(a, b)


def test_random_starts_depend_on_seed(setup):
    a = np.asarray(ms.random_starts(setup["chain"], 3, 0, 0, np.float64))
    b = np.asarray(ms.random_starts(setup["chain"], 3, 1, 0, np.float64))
    c = np.asarray(ms.random_starts(setup["chain"], 3, 0, 1, np.float64))   # another stage
    a2 = np.asarray(ms.random_starts(setup["chain"], 3, 0, 0, np.float64))
    assert a.shape == (3, 7) and not np.allclose(a, b) and not np.allclose(a, c)
    np.testing.assert_array_equal(a, a2)
    lo, hi = setup["chain"].nominal_limits()
    assert np.all((a >= lo) & (a <= hi))


def test_midpose():
    from jaxik.rotations import angle_between, matrix_from_angle_axis

    Ra = np.asarray(matrix_from_angle_axis(0.3, np.array([0.0, 0.0, 1.0])))
    Rb = np.asarray(matrix_from_angle_axis(2.1, np.array([1.0, 2.0, -1.0]) / np.sqrt(6)))
    Ta, Tb = np.eye(4), np.eye(4)
    Ta[:3, :3], Tb[:3, :3] = Ra, Rb
    Ta[:3, 3], Tb[:3, 3] = [0.1, 0.2, 0.3], [0.5, -0.2, 0.1]
    Tm = np.asarray(ms.midpose(Ta, Tb))
    np.testing.assert_allclose(Tm[:3, 3], [0.3, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(Tm[3], [0, 0, 0, 1], atol=0)
    d_ab = float(angle_between(Ra, Rb))
    np.testing.assert_allclose(float(angle_between(Ra, Tm[:3, :3])), d_ab / 2, atol=1e-10)
    np.testing.assert_allclose(float(angle_between(Tm[:3, :3], Rb)), d_ab / 2, atol=1e-10)
    np.testing.assert_allclose(np.asarray(ms.midpose(Ta, Ta)), Ta, atol=1e-12)
    with pytest.raises(ValueError, match="T_b"):
        ms.midpose(Ta, np.ones((3, 3)))


@pytest.mark.parametrize("bad", ["foo:3", "serial", "serial:x", "serial:0", "parallel:2:3",
                                 "kdtree:3:sideways", "race:", "race:A||B", "stepwise:99",
                                 "single:2", "", 5])
def test_unknown_strategy_raises(setup, bad):
    with pytest.raises(ValueError, match="seeds"):
        ms.multistart_solve(setup["chain"], setup["T"][:1], bad, config=CFG)


def test_bad_inputs_raise(setup):
    chain, T = setup["chain"], setup["T"][:2]
    with pytest.raises(ValueError, match="T_target"):
        ms.multistart_solve(chain, T[:, :3], "parallel:2", config=CFG)
    bad = T.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="T_target"):
        ms.multistart_solve(chain, bad, "serial:2", config=CFG)
    with pytest.raises(ValueError, match="bank"):
        ms.multistart_solve(chain, T, "kdtree:2", config=CFG, bank="nope")
    with pytest.raises(ValueError, match="q0"):
        ms.multistart_solve(chain, T, "kdtree:2", config=CFG, bank=setup["index"],
                            q0=np.zeros(7))
    with pytest.raises(TypeError, match="chain"):
        ms.multistart_solve("pa10", T, "single", config=CFG)
    with pytest.raises(ValueError, match="seed"):
        ms.multistart_solve(chain, T, "parallel:2", config=CFG, seed=-1)
    with pytest.raises(ValueError, match="round_iters"):
        ms.multistart_solve(chain, T, "parallel:2", config=CFG, round_iters=0)
    with pytest.raises(ValueError, match="k must be at most"):
        ms.multistart_solve(chain, T, "kdtree:5000", config=CFG, bank=setup["index"])
    with pytest.raises(ValueError, match="jit"):
        jax.jit(lambda t: ms.multistart_solve(chain, t, "single", config=CFG).q)(T)


def test_solve_batch_and_cli_accept_seeds(setup, tmp_path, monkeypatch, capsys):
    from jaxik.cli import main

    chain, T = setup["chain"], setup["T"][:32]
    base = jaxik.solve_batch(chain, T, config=CFG)
    r = jaxik.solve_batch(chain, T, config=CFG, seeds="parallel:4")
    assert r.trial.shape == (32,) and np.all(np.asarray(r.n_trials) >= 1)
    assert r.success.mean() >= base.success.mean()
    ref = ms.multistart_solve(chain, T, "parallel:4", config=CFG)
    np.testing.assert_array_equal(r.success, ref.success)
    np.testing.assert_array_equal(r.trial, ref.trial)
    with pytest.raises(ValueError, match="seeds"):
        jaxik.solve_batch(chain, T, seeds="bogus:3")
    monkeypatch.setenv("JAXIK_CACHE", str(tmp_path))
    assert main(["solve", "--robot", "pa10", "--random", "16", "--seed", "5", "--mni", "15",
                 "--seeds", "parallel:4", "--quiet"]) == 0
    assert "seeds parallel:4" in capsys.readouterr().out
