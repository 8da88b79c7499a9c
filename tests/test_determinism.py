"""One answer per target: the default solver's answer does not depend on how a batch is split
(workers, chunk size), on the order of the targets or on the other targets of the call.

Discrete fields (success, status, trial, iterations, n_trials) must be identical; ``q``
bitwise where the same compiled program runs (a permuted batch of the same size), else
within 1e-12 (pieces of other sizes run the programs of other padded sizes)."""

import jax
import numpy as np
import pytest

import jaxik

DISCRETE = ("success", "status", "reached", "in_range", "trial", "iterations", "n_trials",
            "stage")


def _host(res):
    return jax.tree_util.tree_map(np.asarray, res)


def _same(a, b, bitwise, rows=None):
    for name in DISCRETE:
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x if rows is None else x[rows], y, err_msg=name)
    qa = a.q if rows is None else a.q[rows]
    if bitwise:
        np.testing.assert_array_equal(qa, b.q, err_msg="q")
    else:
        np.testing.assert_allclose(qa, b.q, rtol=0, atol=1e-12, err_msg="q")


@pytest.fixture(scope="module")
def puma_batch():
    chain = jaxik.load_robot("puma")
    N = 520
    T = np.array(jaxik.fk(chain, chain.random_q((N,), seed=2024)))
    T[::65, :3, 3] += 3.0        # 8 unreachable targets: every trial runs, the best one kept
    base = _host(jaxik.solve_batch(chain, T, seed=3, workers=1))
    return chain, T, base


def test_the_batch_has_hard_targets_that_the_split_could_change(puma_batch):
    """The batch is a real test: some targets need several trials (where a shared schedule
    used to decide the winner) and the unreachable ones run all of theirs."""
    _, T, base = puma_batch
    assert np.sum(base.trial > 0) >= 20
    assert np.all(~base.success[::65]) and np.all(base.n_trials[::65] == 128)
    assert base.success.sum() == len(T) - 8


@pytest.mark.parametrize("kw", [dict(workers=2), dict(workers=3),
                                dict(workers=1, chunk_size=100),
                                dict(workers=2, chunk_size=300),
                                dict(workers=3, chunk_size=64)])
def test_workers_and_chunk_size_do_not_change_the_answer(puma_batch, kw):
    chain, T, base = puma_batch
    _same(base, _host(jaxik.solve_batch(chain, T, seed=3, **kw)), bitwise=False)


def test_a_permuted_batch_gives_each_target_its_answer(puma_batch):
    chain, T, base = puma_batch
    perm = np.random.default_rng(5).permutation(len(T))
    res = _host(jaxik.solve_batch(chain, T[perm], seed=3, workers=1))
    _same(base, res, bitwise=True, rows=perm)        # same padded size: the same program


def test_a_target_alone_gets_its_answer_in_the_batch(puma_batch):
    chain, T, base = puma_batch
    rows = [int(i) for i in np.flatnonzero(base.trial > 0)[:6]] + [0, 65]
    for i in rows:
        one = _host(jaxik.solve(chain, T[i], seed=3))
        _same(base, jax.tree_util.tree_map(lambda x: x[None], one), bitwise=False, rows=[i])


def test_other_targets_beside_it_do_not_change_a_target(puma_batch):
    """A target among copies of a hard target (lanes crowded with other trials) or among easy
    ones: the same answer."""
    chain, T, base = puma_batch
    hard = int(np.argmax(np.where(base.success, base.trial, -1)))
    mix = np.concatenate([T[[hard]], np.repeat(T[[65]], 40, axis=0), T[:23]])
    res = _host(jaxik.solve_batch(chain, mix, seed=3, workers=1))
    _same(base, jax.tree_util.tree_map(lambda x: x[:1], res), bitwise=False, rows=[hard])
    _same(base, jax.tree_util.tree_map(lambda x: x[41:], res), bitwise=False,
          rows=np.arange(23))
