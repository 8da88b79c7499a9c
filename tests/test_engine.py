"""The one multi-start engine: plan parsing, the traced and host runners giving the same bits,
a target's answer independent of its batch, no hidden recompiles, one lane per target, empty
batches, invalid targets under jit, wrapped continuous joints, and the pick / merge rules."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.memo import trace_counts
from jaxik import multistart as ms
from jaxik.kdtree import build_seed_index, seed_bank
from jaxik.multistart.pick import merge_stage, pick
from jaxik.solvers import Status
from jaxik.solvers.result import IKResult

CFG = "DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI20"


@pytest.fixture(scope="module")
def puma(tmp_path_factory):
    chain = jaxik.load_robot("puma")
    T = np.asarray(jaxik.fk(chain, chain.random_q((24,), seed=21)))
    cache = tmp_path_factory.mktemp("jaxik_cache")
    index = build_seed_index(seed_bank(chain, "random", n=2000, seed=0, cache_path=cache),
                             cache_path=cache)
    return chain, T, index


DISCRETE = ("success", "reached", "in_range", "iterations", "status", "trial", "n_trials",
            "stage")


def _assert_same(a: IKResult, b: IKResult, rows=None, atol=0.0):
    """Every field equal; with ``atol`` the float fields (q, errors) may differ by that much
    (different compiled programs round the same expression in different last bits)."""
    for f, x, y in zip(a._fields, a, b):
        x = np.asarray(x)
        y = np.asarray(y) if rows is None else np.asarray(y)[rows]
        if atol and f not in DISCRETE:
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=f)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f)


# ---------------------------------------------------------------------- plan
def test_plan_parse_and_render():
    p = ms.parse_plan("kdtree:1, parallel:8,kdtree:10:parallel")
    assert [s.kind for s in p.stages] == ["kdtree", "parallel", "kdtree"]
    assert [s.k for s in p.stages] == [1, 8, 10]
    assert [s.parallel for s in p.stages] == [False, True, True]
    assert str(p) == "kdtree:1,parallel:8,kdtree:10:parallel"
    assert ms.parse_plan(str(p)) == p and hash(ms.parse_plan(str(p))) == hash(p)
    assert ms.parse_plan(None) == ms.parse_plan("single")
    assert ms.parse_plan("stepwise:3").stages[0].depth == 3
    assert ms.parse_plan("race:JPI|DLS(ADF)").stages[0].configs == ("JPI", "DLS(ADF)")
    with pytest.raises(ValueError, match="did you mean 'serial'"):
        ms.parse_plan("serail:3")
    for bad in ["", "serial", "serial:0", "parallel:2:3", "stepwise:9", "a,,b", "race:",
                "kdtree:2:fast"]:
        with pytest.raises(ValueError, match="seeds"):
            ms.parse_plan(bad)


# ---------------------------------------------------------------------- one answer
@pytest.mark.parametrize("seeds", ["kdtree:2,stepwise:1",
                                   "race:DLS(ADF)-VJM(TM)-ReOrVe(IDTY)|JPI-VJM(TM)-ReOrVe(IDTY)"])
def test_traced_equals_host(puma, seeds):
    """solve (traced runner, fixed shapes) and solve_batch (host runner: only active lanes,
    compaction, chunks for the race) give the same answer: identical success, status, iterations, trial,
    stage and trial counts; q and the errors equal up to the last-bit rounding of separately
    compiled programs, which the iterations can carry to the solve tolerance (1e-6 here).
    Within a runner a target's answer does not depend on its batch in the same way: the
    traced runner's batch of the same size with other targets around rows 5-8 (the same
    compiled program), the host runner's batch of those three targets alone."""
    chain, T, index = puma
    bank = index if "kdtree" in seeds else None
    cfg = CFG + "-STRICT"
    a = jaxik.solve(chain, T, config=cfg, seeds=seeds, bank=bank, seed=3)
    # chunks of 16 for the race; the stepwise cascade in one chunk (each chunk's working sets
    # are new host programs: 107 s against 84 s alone; test_determinism splits batches)
    chunk = 24 if "stepwise" in seeds else 16
    b = jaxik.solve_batch(chain, T, config=cfg, seeds=seeds, bank=bank, seed=3,
                          chunk_size=chunk)
    _assert_same(a, b, atol=1e-6)
    others = np.asarray(jaxik.fk(chain, chain.random_q((24,), seed=22)))
    mixed = np.concatenate([others[:5], T[5:8], others[8:]])[::-1].copy()
    d = jaxik.solve(chain, mixed, config=cfg, seeds=seeds, bank=bank, seed=3)
    _assert_same(jax.tree_util.tree_map(lambda x: np.asarray(x)[::-1][5:8], d), a,
                 rows=slice(5, 8), atol=1e-6)
    if "stepwise" not in seeds:  # new working-set shapes of the stepwise cascade: ~30 s
        c = jaxik.solve_batch(chain, T[5:8], config=cfg, seeds=seeds, bank=bank, seed=3)
        _assert_same(c, b, rows=slice(5, 8), atol=1e-6)
    assert isinstance(a, IKResult) and isinstance(b, IKResult)
    # every claimed success re-checked by FK at the criterion's tolerance
    ok = np.asarray(a.success)
    assert ok.mean() >= 0.75
    Tq = np.asarray(jaxik.fk(chain, a.q))
    assert np.linalg.norm(Tq[ok, :3, 3] - T[ok, :3, 3], axis=-1).max() <= 1e-6


def test_stage_and_trial_fields(puma):
    chain, T, index = puma
    r = jaxik.solve_batch(chain, T, config="DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI8",
                          seeds="single,parallel:4", seed=1)
    st, tr, nt = (np.asarray(x) for x in (r.stage, r.trial, r.n_trials))
    ok = np.asarray(r.success)
    assert set(np.unique(st[ok])) <= {0, 1} and np.all(st[~ok] == -1) and np.all(tr[~ok] == -1)
    assert np.all(nt[st == 0] == 1) and np.all(nt[st == 1] == 5)   # 1 + 4 trials
    assert np.all(tr[st == 0] == 0) and np.all((tr[st == 1] >= 0) & (tr[st == 1] < 4))
    single = jaxik.solve(chain, T, config="DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI8")
    assert np.array_equal(np.asarray(single.success), st == 0)
    assert np.all(np.asarray(single.n_trials) == 1)
    assert np.array_equal(np.asarray(single.trial), np.where(np.asarray(single.success), 0, -1))


# ---------------------------------------------------------------------- recompiles, lanes
def test_no_recompile_for_seed_round_iters_iters_per_trial_targets(puma):
    chain, T, _ = puma
    Tj = jnp.asarray(T)
    r1 = jaxik.solve(chain, Tj, config=CFG, seeds="parallel:3", seed=0)
    before = trace_counts("multistart.solve")
    r2 = jaxik.solve(chain, Tj[::-1], config=CFG, seeds="parallel:3", seed=7, round_iters=3,
                     iters_per_trial=11)
    jaxik.solve(chain, Tj, config=CFG, seeds="parallel:3", seed=np.int64(2), round_iters=9)
    assert trace_counts("multistart.solve") == before
    assert int(np.max(np.asarray(r2.iterations) // np.asarray(r2.n_trials))) <= 11
    assert not np.array_equal(np.asarray(r1.q), np.asarray(r2.q)[::-1])  # new random starts
    # the host runner: a new target set of a size already seen compiles nothing
    jaxik.solve_batch(chain, T, config=CFG, seeds="parallel:3", chunk_size=8)
    host_before = trace_counts("multistart.host")
    T2 = np.asarray(jaxik.fk(chain, chain.random_q((24,), seed=99)))
    jaxik.solve_batch(chain, T2, config=CFG, seeds="parallel:3", chunk_size=8, seed=4)
    assert trace_counts("multistart.host") == host_before
    with pytest.raises(ValueError, match="seed"):
        jaxik.solve(chain, Tj, seeds="parallel:3", seed=1.5)
    # the seed can itself be a traced value (a caller's jit): same answer as a concrete seed
    rj = jax.jit(lambda s: jaxik.solve(chain, Tj, config=CFG, seeds="parallel:3", seed=s))(7)
    rc = jaxik.solve(chain, Tj, config=CFG, seeds="parallel:3", seed=7)
    for f in DISCRETE:
        np.testing.assert_array_equal(np.asarray(getattr(rj, f)), np.asarray(getattr(rc, f)))
    assert rj.q.shape == (24, 6) and bool(jnp.all(jnp.isfinite(rj.q)))
    with pytest.raises(ValueError, match="round_iters"):
        jaxik.solve(chain, Tj, seeds="parallel:3", round_iters=0)
    with pytest.raises(ValueError, match="iters_per_trial"):
        jaxik.solve_batch(chain, T, seeds="parallel:3", iters_per_trial=2.0)


def _while_loops(jaxpr):
    """Every while-loop equation in a jaxpr, nested ones (jit, cond, while bodies) included."""
    out = []
    for e in jaxpr.eqns:
        if e.primitive.name == "while":
            out.append(e)
        for v in e.params.values():
            for sub in (v if isinstance(v, (tuple, list)) else (v,)):
                inner = getattr(sub, "jaxpr", None)
                if inner is not None and hasattr(inner, "eqns"):
                    out.extend(_while_loops(inner))
                elif hasattr(sub, "eqns"):
                    out.extend(_while_loops(sub))
    return out


def test_one_target_computes_one_lane(puma):
    """The solve loop carries one lane per target: its int32 state (iteration counter,
    status) has shape (N,), with no padding of small batches."""
    chain, T, _ = puma
    for Tn, lanes in ((T[0], 1), (T[:1], 1), (T[:3], 3)):
        jaxpr = jax.make_jaxpr(lambda t: jaxik.solve(chain, t, config=CFG))(jnp.asarray(Tn))
        loops = _while_loops(jaxpr.jaxpr)
        assert len(loops) == 1, "a single start runs one while loop"
        ints = {v.aval.shape for v in loops[0].outvars if v.aval.dtype == jnp.int32}
        assert ints == {(lanes,)}, ints
        assert all(v.aval.shape[:1] == (lanes,) for v in loops[0].outvars)


def test_kdtree_under_jit_builds_the_default_bank():
    chain = jaxik.load_robot("puma")
    T = jnp.asarray(jaxik.fk(chain, chain.random_q((4,), seed=2)))
    r = jax.jit(lambda t: jaxik.solve(chain, t, config=CFG, seeds="kdtree:1"))(T)
    assert r.q.shape == (4, 6) and bool(jnp.all(jnp.isfinite(r.q)))


# ---------------------------------------------------------------------- inputs
@pytest.mark.parametrize("fn", ["solve", "solve_batch", "multistart"])
def test_empty_batches(puma, fn):
    chain, _, index = puma
    T = np.zeros((0, 4, 4))
    if fn == "multistart":
        r = jaxik.multistart_solve(chain, T, "kdtree:2", bank=index)
    else:
        r = getattr(jaxik, fn)(chain, T, seeds="parallel:2")
    assert isinstance(r, IKResult)
    assert r.q.shape == (0, 6) and r.success.shape == (0,) and r.stage.shape == (0,)
    assert len(r.to_dataframe()) == 0


def test_invalid_targets_under_jit_and_near_rotations(puma):
    chain, T, _ = puma
    Tb = np.array(T[:4])
    Tb[1, :3, :3] *= 1.01           # not a rotation
    Tb[2, 0, 0] = np.nan
    Tb[3, :3, :3] += 1e-6           # a pose written with 6 decimals: accepted
    r = jax.jit(lambda t: jaxik.solve(chain, t, config=CFG))(jnp.asarray(Tb))
    st = np.asarray(r.status)
    assert st[1] == Status.INVALID_TARGET and st[2] == Status.INVALID_TARGET
    assert not np.asarray(r.success)[1:3].any()
    for f in ("q", "pos_err", "rot_err", "residual_norm"):
        assert np.all(np.isfinite(np.asarray(getattr(r, f)))), f
    ref = jaxik.solve(chain, T[:4], config=CFG)
    assert st[3] != Status.INVALID_TARGET
    assert bool(np.asarray(r.success)[3]) == bool(np.asarray(ref.success)[3])
    with pytest.raises(ValueError, match=r"T_target.*index \(1,\)"):
        jaxik.solve(chain, Tb[:2])
    near = jaxik.solve(chain, np.concatenate([T[:3], Tb[3:4]]), config=CFG)  # concrete: accepted
    assert bool(near.success[3]) == bool(np.asarray(ref.success)[3])


def test_continuous_joints_come_back_wrapped():
    chain = jaxik.load_robot("pr2_right_arm")
    free = ~np.asarray(chain.limited)
    assert free.any()
    q = chain.random_q((16,), seed=4)
    q[:, free] += 2 * np.pi * np.array([3, -5])[np.arange(16) % 2][:, None]
    T = np.asarray(jaxik.fk(chain, q))
    q0 = q + 0.05                      # start next to the unwrapped answer
    r = jaxik.solve(chain, T, q0=q0, config=CFG)
    qf = np.asarray(r.q)[:, free]
    assert np.all((qf > -np.pi) & (qf <= np.pi))
    assert np.asarray(r.success).mean() >= 0.9
    # the wrapped answer is the same pose
    ok = np.asarray(r.success)
    Tq = np.asarray(jaxik.fk(chain, r.q))
    assert np.abs(Tq[ok, :3, 3] - T[ok, :3, 3]).max() <= 0.01


# ---------------------------------------------------------------------- pick and merge
def _res(pos, succ, it):
    pos = jnp.asarray(pos, float)
    z = jnp.zeros_like(pos)
    i = jnp.asarray(it, jnp.int32)
    return IKResult(q=pos[..., None], success=jnp.asarray(succ), reached=jnp.asarray(succ),
                    in_range=jnp.ones(pos.shape, bool), iterations=i, pos_err=pos, rot_err=z,
                    residual_norm=pos, status=jnp.zeros(pos.shape, jnp.int32),
                    trial=jnp.zeros(pos.shape, jnp.int32), n_trials=jnp.ones(pos.shape, jnp.int32),
                    stage=jnp.zeros(pos.shape, jnp.int32))


def test_pick_and_merge_rules():
    # target 0: trials 1 and 2 succeed -> the lower index wins; target 1: none succeeds ->
    # the smallest error; target 2: trial 0 succeeded but was not started -> ignored
    res = _res([[0.5, 0.001, 0.002], [0.3, 0.2, 0.4], [0.0, 0.1, 0.05]],
               [[False, True, True], [False, False, False], [True, False, False]],
               [[5, 3, 4], [6, 6, 6], [1, 2, 3]])
    started = jnp.asarray([[True, True, True], [True, True, True], [False, True, True]])
    w = pick(res, started, 0.01, 0.01)
    assert np.asarray(w.trial).tolist() == [1, -1, -1]
    assert np.asarray(w.success).tolist() == [True, False, False]
    np.testing.assert_allclose(np.asarray(w.pos_err), [0.001, 0.2, 0.05])
    assert np.asarray(w.iterations).tolist() == [12, 18, 5]
    assert np.asarray(w.n_trials).tolist() == [3, 3, 2]
    # merging a second stage run on the unsolved targets 1 and 2
    r2 = _res([0.9, 0.001, 0.5], [True, True, False], [7, 8, 9])._replace(
        trial=jnp.asarray([0, 4, -1], jnp.int32))
    active = jnp.asarray([False, True, True])
    m = merge_stage(merge_stage(None, w, jnp.ones(3, bool), 0, 0.01, 0.01), r2, active, 1,
                    0.01, 0.01)
    assert np.asarray(m.stage).tolist() == [0, 1, -1]
    assert np.asarray(m.trial).tolist() == [1, 4, -1]
    np.testing.assert_allclose(np.asarray(m.pos_err), [0.001, 0.001, 0.05])  # 0.5 is worse
    assert np.asarray(m.iterations).tolist() == [12, 26, 14]


def test_to_dataframe(puma):
    chain, T, _ = puma
    r = jaxik.solve(chain, T[:4].reshape(2, 2, 4, 4), config=CFG)
    df = r.to_dataframe(joint_names=chain.active_joint_names)
    assert len(df) == 4 and df.index.name == "target"
    assert set(df["status"]) <= set(Status.names.values())
    np.testing.assert_array_equal(df["success"].to_numpy(), np.asarray(r.success).reshape(4))
    qcols = [c for c in df.columns if c.startswith("q_")]
    np.testing.assert_array_equal(df[qcols].to_numpy(), np.asarray(r.q).reshape(4, 6))
    with pytest.raises(ValueError, match="joint_names"):
        r.to_dataframe(joint_names=["a"])


def test_no_recompile_for_weights_and_chain_names(puma):
    import dataclasses

    chain, T, _ = puma
    metric = lambda w: jaxik.metrics.Weighted(jaxik.metrics.get("DiCaCo+ReOrVe(IDTY)"),  # noqa: E731
                                              np.asarray(w, float))
    r1 = jaxik.solve(chain, T, config=CFG, metric=metric([1, 1, 1, .1, .1, .1]))
    before = trace_counts("multistart.solve")
    r2 = jaxik.solve(chain, T, config=CFG, metric=metric([1, 1, 1, .5, .5, .5]))
    r3 = jaxik.solve(dataclasses.replace(chain, name="renamed"), T, config=CFG,
                     metric=metric([1, 1, 1, .1, .1, .1]))
    assert trace_counts("multistart.solve") == before
    _assert_same(r3, r1)   # the same compiled program: bitwise
    assert not np.array_equal(np.asarray(r1.q), np.asarray(r2.q))


def test_near_orthonormal_tool_is_accepted():
    chain = jaxik.load_robot("puma")
    tool = np.eye(4)
    tool[:3, 3] = [0, 0, 0.1]
    tool[:3, :3] = np.round(np.asarray(jaxik.rotations.exp(np.array([0.1, 0.2, 0.3]))), 6)
    c = chain.with_tool(tool)
    R = np.asarray(c.tools[0])[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R, tool[:3, :3], atol=2e-6)
    bad = tool.copy()
    bad[:3, :3] *= 1.01
    with pytest.raises(ValueError, match="tool"):
        chain.with_tool(bad)


def test_race_configs_solve_for_the_callers_end_effector():
    """A race key names a solver, not an end-effector: every racing config takes the base
    config's ``ee`` (``seeds="race:..."`` with ``ee=1`` solves for end-effector 1)."""
    from jaxik.multistart.engine import race_configs
    chain = jaxik.load_robot("pr2")
    assert chain.n_ee >= 2
    base = jaxik.solvers.make_config("JPI-MNI40", ee=1)
    cfgs = race_configs(chain, ("JPI", "DLS(ADF)-MNI60"), base, jnp.float64)
    assert [c.ee for c in cfgs] == [1, 1]
    assert int(cfgs[0].max_iters) == 40 and int(cfgs[1].max_iters) == 60
    assert [c.method for c in cfgs] == ["jpi", "dls"]
