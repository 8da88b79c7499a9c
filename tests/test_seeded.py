"""Multi-start strategies inside the traced solver (``jaxik.solve(..., seeds=...)``,
:mod:`jaxik.seeded`): the same answers as the host scheduler of :mod:`jaxik.multistart`
(itself tested against single starts in test_multistart.py), under ``jit`` with the chain
closed over or traced, no recompiles for new targets, and input errors.

Hard set as in test_multistart.py: reachable PA10 targets (FK of random in-limit q, seed 7)
from the thesis's q0 with DLS(ADF)-VJM(TM)-AxInPr(ijk) at MNI 15 (single start 87.5 % on the first 48)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik import multistart as ms
from jaxik.kdtree import build_seed_index, seed_bank
from jaxik.solvers import api

CFG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI15"
CFG45 = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI45"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    chain = jaxik.load_robot("pa10")
    q = chain.random_q((48,), seed=7)
    T = np.asarray(jaxik.fk(chain, q))
    cache = tmp_path_factory.mktemp("jaxik_cache")
    bank = seed_bank(chain, "random", n=4000, seed=0, cache_path=cache)
    index = build_seed_index(bank, cache_path=cache)
    return dict(chain=chain, T=T, index=index)


@pytest.mark.parametrize("strategy,config", [
    ("parallel:4", CFG),
    ("serial:3", CFG45),
    ("kdtree:3", CFG45),
    ("stepwise:1", CFG),
    ("race:DLS(ADF)-VJM(TM)-AxInPr(ijk)|JPI-VJM(TM)-AxInPr(ijk)", CFG),
])
def test_traced_strategy_matches_host_scheduler(setup, strategy, config):
    chain, T = setup["chain"], setup["T"]
    bank = setup["index"] if strategy.startswith("kdtree") else None
    a = jaxik.solve(chain, T, config=config, seeds=strategy, bank=bank)
    b = ms.multistart_solve(chain, T, strategy, config=config, bank=bank)
    sa, ta = np.asarray(a.success), np.asarray(a.trial)
    assert sa.shape == (48,) and np.asarray(a.q).shape == (48, chain.dof)
    # the same schedule: outcomes agree except where a chaotic, non-converging lane
    # amplifies last-bit differences of XLA code for other batch sizes (measured: all agree)
    assert np.mean(sa == b.success) >= 0.95
    same = (ta == b.trial) & sa
    assert same.mean() >= 0.9 * sa.mean()
    np.testing.assert_allclose(np.asarray(a.q)[same], b.q[same], atol=1e-8)
    np.testing.assert_array_equal(np.asarray(a.n_trials)[same], b.n_trials[same])
    # a reported success is a real one
    Tq = np.asarray(jaxik.fk(chain, np.asarray(a.q)))
    assert np.abs(Tq[sa, :3, 3] - T[sa, :3, 3]).max() <= 0.01
    assert np.all(np.asarray(a.trial)[~sa] == -1)


def test_parallel_beats_single_start(setup):
    chain, T = setup["chain"], setup["T"]
    single = jaxik.solve(chain, T, config=CFG)
    par = jaxik.solve(chain, T, config=CFG, seeds="parallel:4")
    # measured 0.875 -> 0.958 on these 48 targets
    assert np.mean(par.success) >= np.mean(single.success) + 0.06
    assert np.mean(par.success) >= 0.95


def test_under_jit_and_no_recompile(setup):
    chain, T = setup["chain"], setup["T"]
    index = setup["index"]

    @jax.jit
    def f(T):
        r = jaxik.solve(chain, T, config=CFG, seeds="kdtree:2:parallel", bank=index)
        return r.q, r.success, r.trial

    q1, s1, t1 = f(jnp.asarray(T))
    eager = jaxik.solve(chain, T, config=CFG, seeds="kdtree:2:parallel", bank=index)
    np.testing.assert_array_equal(np.asarray(s1), np.asarray(eager.success))
    ok = np.asarray(s1)
    np.testing.assert_allclose(np.asarray(q1)[ok], np.asarray(eager.q)[ok], atol=1e-9)
    # new targets, same shape: no new trace of the seeded core
    before = api.TRACE_COUNT["seeded"]
    T2 = np.asarray(jaxik.fk(chain, chain.random_q((48,), seed=8)))
    jaxik.solve(chain, T2, config=CFG, seeds="kdtree:2:parallel", bank=index)
    jaxik.solve(chain, T2, config=CFG.replace("MNI15", "MNI16"), seeds="kdtree:2:parallel",
                bank=index)
    assert api.TRACE_COUNT["seeded"] == before


def test_traced_chain(setup):
    chain, T = setup["chain"], setup["T"][:8]

    @jax.jit
    def f(chain, T):
        return jaxik.solve(chain, T, config=CFG, seeds="parallel:3").success

    ref = jaxik.solve(chain, T, config=CFG, seeds="parallel:3").success
    np.testing.assert_array_equal(np.asarray(f(chain, T)), np.asarray(ref))

    @jax.jit
    def g(chain, T):
        return jaxik.solve(chain, T, config=CFG, seeds="kdtree:2").success

    with pytest.raises(ValueError, match="bank"):
        g(chain, T)


def test_random_starts_equal_chain_random_q(setup):
    from jaxik.seeded import _random_starts

    chain = setup["chain"]
    np.testing.assert_allclose(np.asarray(_random_starts(chain, 5, 3, jnp.float64)),
                               chain.random_q((5,), seed=3), atol=1e-15)


def test_bad_seed_arguments(setup):
    chain, T = setup["chain"], setup["T"][:4]
    with pytest.raises(ValueError, match="strategy"):
        jaxik.solve(chain, T, seeds="bogus:3")
    with pytest.raises(ValueError, match="bank"):
        jaxik.solve(chain, T, seeds="parallel:2", bank=setup["index"])
    with pytest.raises(ValueError, match="bank"):
        jaxik.solve(chain, T, seeds="kdtree:2", bank="not a bank")
    with pytest.raises(ValueError, match="seed"):
        jaxik.solve(chain, T, seeds="parallel:2", seed=-1)
    with pytest.raises(ValueError, match="seed"):
        jaxik.solve(chain, T, seeds="parallel:2", seed=1.5)  # not silently truncated
    with pytest.raises(ValueError, match="round_iters"):
        jaxik.solve(chain, T, seeds="parallel:2", round_iters=0)


def test_cascade_traced_and_host(setup):
    chain, T = setup["chain"], setup["T"]
    index = setup["index"]
    strategy = "single,kdtree:2:parallel"
    a = jaxik.solve(chain, T, config=CFG, seeds=strategy, bank=index)
    b = ms.multistart_solve(chain, T, strategy, config=CFG, bank=index)
    single = jaxik.solve(chain, T, config=CFG)
    sa, st = np.asarray(a.success), np.asarray(a.stage)
    np.testing.assert_array_equal(sa, b.success)
    np.testing.assert_array_equal(st, b.stage)
    # stage 0 is the single start: same answers; the rest went on to the kd-tree stage
    s0 = np.asarray(single.success)
    np.testing.assert_array_equal(st == 0, s0)
    assert np.all(st[~s0 & sa] == 1) and np.all(st[~sa] == -1)
    assert sa.mean() > s0.mean()
    it = np.asarray(a.iterations)
    np.testing.assert_array_equal(it[s0], np.asarray(single.iterations)[s0])
    assert np.all(it[~s0] > np.asarray(single.iterations)[~s0])  # both stages' work counted
    np.testing.assert_array_equal(np.asarray(a.n_trials), np.where(s0, 1, 3))
    with pytest.raises(ValueError, match="cascade"):
        ms.parse_strategy("single,,parallel:2")


def test_solve_batch_seeds_chunks_and_progress(setup):
    chain, T = setup["chain"], setup["T"]
    calls = []
    a = jaxik.solve_batch(chain, T, config=CFG, seeds="parallel:3", chunk_size=20,
                          progress=calls.append)
    b = ms.multistart_solve(chain, T, "parallel:3", config=CFG)
    assert [c["done"] for c in calls] == [20, 40, 48]
    assert calls[-1]["solved"] == int(np.sum(a.success))
    # per-target answers do not depend on the chunking (shared random starts)
    assert np.mean(a.success == b.success) >= 0.95
    same = (a.trial == b.trial) & a.success
    np.testing.assert_allclose(a.q[same], b.q[same], atol=1e-8)
    with pytest.raises(ValueError, match="chunk_size"):
        jaxik.solve_batch(chain, T, seeds="parallel:3", chunk_size=0)


def test_thesis_token_sets_thesis_tolerances():
    from jaxik.solvers import parse_config

    c = parse_config("DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI60-STRICT-THESIS")
    assert c.criterion == "thesis"
    assert float(c.pos_tol) == 0.01 and abs(float(c.rot_tol) - np.radians(1.0)) < 1e-15


def test_compaction_ladder_is_data_independent():
    from jaxik.solvers.batch import ladder_size

    # C / 4^j, never below the floor, always holding the running lanes
    assert ladder_size(4096, 5, 64) == 64
    assert ladder_size(4096, 300, 64) == 1024
    assert ladder_size(4096, 1025, 64) == 4096
    assert ladder_size(4096, 1024, 64) == 1024
    assert ladder_size(8192, 100, 64) == 128
    for n in range(0, 4097, 37):
        s = ladder_size(4096, n, 64)
        assert s >= n and s >= 64 and s in (4096, 1024, 256, 64)
