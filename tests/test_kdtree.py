"""Tests of jaxik.kdtree: exact k-NN vs brute force, jit/vmap, save/load, features, seed banks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik import kdtree as kd

query_mod = __import__("jaxik.kdtree.query", fromlist=["_query_flat"])
bank_mod = __import__("jaxik.kdtree.bank", fromlist=["fk"])


# ---------------------------------------------------------------------- references
def numpy_knn(P, X, k):
    """Independent reference: float64 distances, order by (distance, index)."""
    P = np.asarray(P, np.float64)
    X = np.asarray(X, np.float64).reshape(-1, P.shape[1])
    D = np.sqrt(((X[:, None, :] - P[None, :, :]) ** 2).sum(-1))
    idx = np.stack([np.lexsort((np.arange(P.shape[0]), d))[:k] for d in D])
    return np.take_along_axis(D, idx, 1), idx


def _chain3():
    rows = [dict(theta=0, d=0, a=300, alpha=90, lower=-160, upper=160),
            dict(theta=0, d=0, a=250, alpha=0, lower=-45, upper=225),
            dict(theta=0, d=50, a=100, alpha=-90, lower=-135, upper=135)]
    return jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg", length_unit="mm")


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _pose(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _quat_to_R(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# ---------------------------------------------------------------------- exactness
@pytest.mark.parametrize("n,dim,k,leaf", [(1, 3, 1, 16), (37, 3, 5, 4), (2000, 3, 10, 8),
                                          (1500, 6, 1, 16), (3000, 12, 10, 16),
                                          (800, 9, 40, 8)])
def test_query_equals_brute_force(n, dim, k, leaf, rng):
    P = rng.standard_normal((n, dim)) * rng.uniform(0.1, 3.0, dim)  # anisotropic
    X = np.concatenate([rng.standard_normal((59, dim)), P[:5] + 1e-3])
    bd, bi = kd.brute_force(P, X, k)
    rd, ri = numpy_knn(P, X, k)
    for split in kd.SPLIT_RULES:  # same shapes: one compilation for both trees
        tree = kd.build(P, leaf_size=leaf, split=split)
        d, i = kd.query(tree, X, k)
        np.testing.assert_array_equal(np.asarray(i), np.asarray(bi))
        # the same distances as brute force to the last bit or two (two compiled programs
        # may round the same sum differently, e.g. fused multiply-adds)
        np.testing.assert_allclose(np.asarray(d), np.asarray(bd), rtol=1e-15, atol=0)
        np.testing.assert_array_equal(np.asarray(i), ri)
        np.testing.assert_allclose(np.asarray(d), rd, rtol=1e-12, atol=1e-12)
        assert i.dtype == jnp.int32 and d.shape == (len(X), k)
        assert np.all(np.diff(np.asarray(d), axis=1) >= 0)  # nearest first
    if (n, k) == (800, 40):
        assert tree.leaf_capacity < k  # the k > leaf case is really exercised


def test_duplicates_and_ties_exact(rng):
    # integer coordinates: every distance is computed exactly, so ties are true ties and
    # the (distance, index) order is checked against the independent reference exactly
    P = rng.integers(0, 3, (600, 4)).astype(np.float64)
    X = np.concatenate([P[:20], rng.integers(0, 3, (44, 4)) + 0.5 * rng.integers(0, 2, (44, 4))])
    first = [int(np.flatnonzero((P == p).all(1))[0]) for p in P[:20]]
    for split in kd.SPLIT_RULES:
        tree = kd.build(P, leaf_size=8, split=split)
        for k in (1, 30):  # 30 > leaf size, and more than one tie class deep
            d, i = kd.query(tree, X, k)
            rd, ri = numpy_knn(P, X, k)
            np.testing.assert_array_equal(np.asarray(i), ri)
            np.testing.assert_array_equal(np.asarray(d), rd)
        # a data point finds its lowest-index copy, at distance 0
        np.testing.assert_array_equal(np.asarray(i)[:20, 0], first)
        assert np.all(np.asarray(d)[:20, 0] == 0)


def test_all_points_identical():
    P = np.ones((50, 5))
    tree = kd.build(P, leaf_size=4)
    d, i = kd.query(tree, np.zeros(5), 50)
    np.testing.assert_array_equal(np.asarray(i), np.arange(50))
    np.testing.assert_allclose(np.asarray(d), np.sqrt(5.0))


def test_float32_points(rng):
    P = rng.standard_normal((3000, 7)).astype(np.float32)
    X = rng.standard_normal((48, 7)).astype(np.float32)
    tree = kd.build(P, leaf_size=16)
    d, i = kd.query(tree, X, 5)
    bd, bi = kd.brute_force(P, X, 5)
    assert d.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(i), np.asarray(bi))
    np.testing.assert_array_equal(np.asarray(d), np.asarray(bd))
    np.testing.assert_allclose(np.asarray(d), numpy_knn(P, X, 5)[0], rtol=1e-5)


# ---------------------------------------------------------------------- structure
@pytest.mark.parametrize("split", kd.SPLIT_RULES)
def test_tree_is_balanced_median_split(split, rng):
    n, dim = 1001, 4
    P = rng.standard_normal((n, dim)) * np.array([1.0, 5.0, 0.2, 2.0])
    t = kd.build(P, leaf_size=10, split=split)
    assert t.depth == 7 and t.leaf_capacity == 8  # ceil(1001 / 128) = 8 <= 10 < 16
    idx = np.asarray(t.leaf_index)
    counts = (idx < n).sum(1)
    assert set(counts.tolist()) <= {n // 128, -(-n // 128)}
    np.testing.assert_array_equal(np.sort(idx[idx < n]), np.arange(n))  # each point once
    # per node: points of the subtree, box tight, split at the median of the chosen axis
    members = {t.n_internal + j: idx[j][idx[j] < n] for j in range(t.n_leaves)}
    for node in range(t.n_internal - 1, -1, -1):
        L, R = members[2 * node + 1], members[2 * node + 2]
        members[node] = np.concatenate([L, R])
        pts = P[members[node]]
        np.testing.assert_array_equal(t.lo[node], pts.min(0))
        np.testing.assert_array_equal(t.hi[node], pts.max(0))
        a = t.split_dim[node]
        if split == "cycle":
            level = int(np.floor(np.log2(node + 1)))
            assert a == level % dim
        else:
            assert a == np.argmax(pts.max(0) - pts.min(0))
        assert len(L) - len(R) in (0, 1)
        assert P[L, a].max() <= t.split_value[node] <= P[R, a].min()


def test_build_validation(rng):
    P = rng.standard_normal((10, 3))
    bad = P.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="points"):
        kd.build(bad)
    with pytest.raises(ValueError, match="points"):
        kd.build(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="points"):
        kd.build(np.zeros(5))
    with pytest.raises(ValueError, match="split"):
        kd.build(P, split="median")
    with pytest.raises(ValueError, match="leaf_size"):
        kd.build(P, leaf_size=0)
    t = kd.build(P)
    with pytest.raises(ValueError, match="k"):
        kd.query(t, P[0], 11)
    with pytest.raises(ValueError, match="k"):
        kd.query(t, P[0], 0)
    with pytest.raises(ValueError, match="x"):
        kd.query(t, np.zeros(4), 1)
    with pytest.raises(ValueError, match="x"):
        kd.query(t, np.array([0.0, np.inf, 0.0]), 1)
    with pytest.raises(ValueError, match="lanes"):
        kd.query(t, P, 1, lanes=0)
    with pytest.raises(ValueError, match="tree"):
        kd.query(P, P, 1)


# ---------------------------------------------------------------------- jax transformations
def test_batch_shapes_and_batch_size_agree(rng):
    P = rng.standard_normal((700, 5))
    t = kd.build(P, leaf_size=8)
    X = rng.standard_normal((3, 2, 5))
    d, i = kd.query(t, X, 4)
    assert d.shape == (3, 2, 4) and i.shape == (3, 2, 4)
    d1, i1 = kd.query(t, X[1, 0], 4)
    assert d1.shape == (4,)
    np.testing.assert_array_equal(np.asarray(i1), np.asarray(i)[1, 0])
    for lanes in (None, 1, 4):  # lanes < queries: lanes are refilled with new queries
        db, ib = kd.query(t, X.reshape(6, 5), 4, lanes=lanes)
        np.testing.assert_array_equal(np.asarray(ib), np.asarray(i).reshape(6, 4))
        np.testing.assert_array_equal(np.asarray(db), np.asarray(d).reshape(6, 4))
    d0, i0 = kd.query(t, np.zeros((0, 5)), 3)
    assert d0.shape == (0, 3) and i0.shape == (0, 3)


def test_jit_vmap_and_tree_as_argument(rng):
    P = rng.standard_normal((900, 6))
    t = kd.build(P, leaf_size=8)
    X = rng.standard_normal((16, 6))
    ref_d, ref_i = kd.brute_force(P, X, 3)

    @jax.jit
    def f(tree, xs):
        return kd.query(tree, xs * 1.0, 3)

    d, i = f(t, X)
    np.testing.assert_array_equal(np.asarray(i), np.asarray(ref_i))
    dv, iv = jax.jit(jax.vmap(lambda x: kd.query_one(t, x, 3)))(X)
    np.testing.assert_array_equal(np.asarray(iv), np.asarray(ref_i))
    np.testing.assert_array_equal(np.asarray(dv), np.asarray(ref_d))
    dq, iq = jax.vmap(lambda x: kd.query(t, x, 3))(X)  # vmap over the public entry point
    np.testing.assert_array_equal(np.asarray(iq), np.asarray(ref_i))
    np.testing.assert_array_equal(np.asarray(dq), np.asarray(ref_d))
    # gradient of the distances w.r.t. the query (the neighbours held fixed)
    g = jax.jit(jax.grad(lambda y: jnp.sum(kd.query(t, y, 2)[0])))(X[0])
    nb = P[np.asarray(ref_i)[0, :2]]
    expect = sum((X[0] - p) / np.linalg.norm(X[0] - p) for p in nb)
    np.testing.assert_allclose(np.asarray(g), expect, rtol=1e-10)


def test_no_recompile_on_new_queries_or_new_tree(rng):
    P = rng.standard_normal((500, 4))
    t = kd.build(P, leaf_size=8)
    kd.query(t, rng.standard_normal((32, 4)), 5)
    size = query_mod._query_flat._cache_size()
    kd.query(t, rng.standard_normal((32, 4)), 5)
    t2 = kd.build(rng.standard_normal((500, 4)), leaf_size=8)  # same shapes, new values
    d, i = kd.query(t2, rng.standard_normal((32, 4)), 5)
    assert query_mod._query_flat._cache_size() == size
    kd.query(t, rng.standard_normal((32, 4)), 6)  # a new static k does compile
    assert query_mod._query_flat._cache_size() == size + 1


# ---------------------------------------------------------------------- save / load
def test_save_load_round_trip(tmp_path, rng):
    P = rng.standard_normal((333, 5)).astype(np.float32)
    t = kd.build(P, leaf_size=8, split="cycle")
    path = tmp_path / "tree.npz"
    t.save(path)
    u = kd.load(path)
    assert (u.n_points, u.dim, u.depth, u.leaf_capacity, u.split_rule) == \
        (t.n_points, t.dim, t.depth, t.leaf_capacity, "cycle")
    for a, b in zip(jax.tree_util.tree_leaves(t), jax.tree_util.tree_leaves(u)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert np.asarray(a).dtype == np.asarray(b).dtype
    X = rng.standard_normal((20, 5))
    np.testing.assert_array_equal(np.asarray(kd.query(t, X, 4)[1]),
                                  np.asarray(kd.query(u, X, 4)[1]))
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a jaxik kd-tree"):
        kd.load(other)


# ---------------------------------------------------------------------- features
def test_feature_shapes_and_position(rng):
    T = np.stack([_pose(_rot(rng.standard_normal(3), rng.uniform(0, 3)), rng.standard_normal(3))
                  for _ in range(6)]).reshape(2, 3, 4, 4)
    for o, m in (("matrix", 12), ("quaternion", 7), ("none", 3)):
        f = kd.pose_features(T, o, 0.3)
        assert f.shape == (2, 3, m) and kd.feature_dim(o) == m
        np.testing.assert_array_equal(np.asarray(f)[..., :3], T[..., :3, 3])
    f = np.asarray(kd.pose_features(T[0, 0], "matrix", 0.3))
    np.testing.assert_allclose(f[3:], T[0, 0, :3, :3].T.reshape(9) * 0.3 / np.sqrt(2))
    with pytest.raises(ValueError, match="orientation"):
        kd.pose_features(T, "euler")
    with pytest.raises(ValueError, match="weight"):
        kd.pose_features(T, "matrix", -1.0)
    with pytest.raises(ValueError, match="T"):
        kd.pose_features(np.eye(3))


@pytest.mark.parametrize("theta", [1e-4, 0.3, 1.5, 3.0, math.pi])
def test_matrix_feature_distance_is_2w_sin_half_angle(theta, rng):
    w = 0.25
    R1 = _rot(rng.standard_normal(3), rng.uniform(0, math.pi))
    R2 = R1 @ _rot(rng.standard_normal(3), theta)
    f1 = np.asarray(kd.pose_features(_pose(R1, [0, 0, 0]), "matrix", w))
    f2 = np.asarray(kd.pose_features(_pose(R2, [0, 0, 0]), "matrix", w))
    np.testing.assert_allclose(np.linalg.norm(f1 - f2), 2 * w * math.sin(theta / 2), rtol=1e-9)
    # invariant under rotating both poses by the same rotation, from either side
    Q = _rot(rng.standard_normal(3), 2.0)
    for A, B in ((Q @ R1, Q @ R2), (R1 @ Q, R2 @ Q)):
        g1 = np.asarray(kd.pose_features(_pose(A, [0, 0, 0]), "matrix", w))
        g2 = np.asarray(kd.pose_features(_pose(B, [0, 0, 0]), "matrix", w))
        np.testing.assert_allclose(np.linalg.norm(g1 - g2), np.linalg.norm(f1 - f2),
                                   rtol=1e-9, atol=1e-15)


def test_canonical_quaternion(rng):
    qs = rng.standard_normal((200, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    # half-turns (w = 0) and a w = x = 0 case, where the sign rule looks further
    qs = np.concatenate([qs, [[0, 0, 0, 1], [0, 0, -1, 0], [0, -0.6, 0.8, 0], [1, 0, 0, 0]]])
    Rs = np.stack([_quat_to_R(q) for q in qs])
    c = np.asarray(kd.canonical_quaternion(Rs))
    c_neg = np.asarray(kd.canonical_quaternion(np.stack([_quat_to_R(-q) for q in qs])))
    np.testing.assert_array_equal(c, c_neg)  # q and -q give the same feature
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1, rtol=1e-12)
    for q, cq, R in zip(qs, c, Rs):
        first = cq[np.flatnonzero(np.abs(cq) > 1e-12)[0]]
        assert first > 0
        np.testing.assert_allclose(np.abs(cq @ q), 1, atol=1e-12)  # the same rotation, +/- q
        np.testing.assert_allclose(_quat_to_R(cq), R, atol=1e-12)
    np.testing.assert_allclose(c[-1], [1, 0, 0, 0])
    np.testing.assert_allclose(c[-2], [0, 0.6, -0.8, 0], atol=1e-12)


def test_quaternion_feature_small_angle_scale(rng):
    w, theta = 0.2, 1e-3
    R1 = _rot([0.3, -0.2, 0.9], 0.7)
    R2 = R1 @ _rot([1, 2, 3], theta)
    f1 = np.asarray(kd.pose_features(_pose(R1, [1, 2, 3]), "quaternion", w))
    f2 = np.asarray(kd.pose_features(_pose(R2, [1, 2, 3]), "quaternion", w))
    np.testing.assert_allclose(np.linalg.norm(f1 - f2), 4 * w * math.sin(theta / 4), rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(f1 - f2), w * theta, rtol=1e-6)


def test_features_jit_weight_is_not_static():
    f = jax.jit(kd.pose_features, static_argnames="orientation")
    T = np.eye(4)
    a = f(T, orientation="matrix", weight=0.1)
    size = f._cache_size()
    b = f(T, orientation="matrix", weight=0.5)
    assert f._cache_size() == size
    np.testing.assert_allclose(np.asarray(b)[3:], np.asarray(a)[3:] * 5)


# ---------------------------------------------------------------------- seed banks
def test_random_bank_in_limits_and_fk(tmp_path):
    ch = _chain3()
    bank = kd.seed_bank(ch, "random", n=500, seed=3, cache_path=tmp_path)
    assert bank.q.shape == (500, 3) and bank.poses.shape == (500, 4, 4) and len(bank) == 500
    assert np.all(bank.q >= ch.lower) and np.all(bank.q <= ch.upper)
    np.testing.assert_allclose(bank.poses, np.asarray(jaxik.fk(ch, bank.q)), atol=1e-12)
    np.testing.assert_array_equal(bank.q, kd.random_configurations(ch, 500, 3))
    assert not np.array_equal(bank.q, kd.random_configurations(ch, 500, 4))
    # the bank's stream differs from chain.random_q's for the same seed (no target leakage)
    targets = ch.random_q(500, seed=3)
    d = np.abs(bank.q[:, None, :] - targets[None, :, :]).max(-1)
    assert d.min() > 1e-6


def test_lattice_eq_3_30():
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 3.0, 2.5])
    N = 4
    L = kd.lattice_configurations((lo, hi), N)
    assert L.shape == (N ** 3, 3)
    a = (hi - lo) / N  # eq. 3.30
    for j in range(3):  # each joint takes exactly q_l + (k + 1/2) a, k = 0..N-1
        np.testing.assert_allclose(np.unique(L[:, j]), lo[j] + (np.arange(N) + 0.5) * a[j])
    assert len(np.unique(L, axis=0)) == N ** 3  # all N^n combinations, none repeated
    assert np.all(L > lo) and np.all(L < hi)  # strictly inside the limits
    np.testing.assert_allclose(L[1] - L[0], [0, 0, a[2]])  # C order: last joint fastest
    L0 = kd.lattice_configurations((lo, hi), N, offset=0.0)
    np.testing.assert_allclose(L0.min(0), lo)
    ch = _chain3()
    Lc = kd.lattice_configurations(ch, 5)
    assert Lc.shape == (125, 3)
    assert np.all(Lc > ch.lower) and np.all(Lc < ch.upper)
    with pytest.raises(ValueError, match="resolution"):
        kd.lattice_configurations(ch, 0)
    with pytest.raises(ValueError, match="resolution"):
        kd.lattice_configurations(ch, 1000)
    with pytest.raises(ValueError, match="chain_or_limits"):
        kd.lattice_configurations((hi, lo), 3)


def test_bank_cache_hit_miss(tmp_path, monkeypatch):
    ch = _chain3()
    b1 = kd.seed_bank(ch, "lattice", resolution=6, cache_path=tmp_path)
    assert b1.q.shape == (216, 3)
    assert len(list(tmp_path.glob("bank-*.npz"))) == 1

    def no_fk(*a, **k):
        raise AssertionError("fk called: the cache was not used")

    monkeypatch.setattr(bank_mod, "fk", no_fk)
    b2 = kd.seed_bank(ch, "lattice", resolution=6, cache_path=tmp_path)
    np.testing.assert_array_equal(b1.q, b2.q)
    np.testing.assert_array_equal(b1.poses, b2.poses)
    assert b1.key == b2.key
    with pytest.raises(AssertionError, match="cache"):  # other settings: a miss
        kd.seed_bank(ch, "lattice", resolution=5, cache_path=tmp_path)
    ch2 = ch.with_limits(ch.lower, ch.upper * 0.5)  # other robot parameters: a miss
    assert kd.chain_key(ch2) != kd.chain_key(ch)
    with pytest.raises(AssertionError, match="cache"):
        kd.seed_bank(ch2, "lattice", resolution=6, cache_path=tmp_path)
    monkeypatch.undo()
    monkeypatch.setenv("JAXIK_CACHE", str(tmp_path / "env"))
    assert kd.cache_dir() == tmp_path / "env"
    kd.seed_bank(ch, "random", n=50)
    assert len(list((tmp_path / "env").glob("bank-*.npz"))) == 1
    with pytest.raises(ValueError, match="kind"):
        kd.seed_bank(ch, "sobol")
    with pytest.raises(ValueError, match="n"):
        kd.seed_bank(ch, "random", n=0, cache=False)


def test_seed_index_lookup(tmp_path, rng):
    ch = _chain3()
    bank = kd.seed_bank(ch, "random", n=2000, seed=1, cache_path=tmp_path)
    index = kd.build_seed_index(bank, "matrix", 0.1, leaf_size=16, cache_path=tmp_path)
    assert len(list(tmp_path.glob("tree-*.npz"))) == 1
    again = kd.build_seed_index(bank, "matrix", 0.1, leaf_size=16, cache_path=tmp_path)
    np.testing.assert_array_equal(np.asarray(again.tree.lo), np.asarray(index.tree.lo))
    # a bank pose finds its own configuration at distance 0
    q, d, i = kd.lookup(index, bank.poses[:16], 5)
    assert q.shape == (16, 5, 3) and d.shape == (16, 5)
    np.testing.assert_array_equal(np.asarray(i)[:, 0], np.arange(16))
    np.testing.assert_allclose(np.asarray(d)[:, 0], 0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(q)[:, 0], bank.q[:16])
    # new targets: equal to brute force over the features, and under jit
    T = np.asarray(jaxik.fk(ch, ch.random_q(16, seed=9)))
    feats = np.asarray(kd.pose_features(bank.poses, "matrix", 0.1))
    _, bi = kd.brute_force(feats, kd.pose_features(T, "matrix", 0.1), 5)
    _, _, i = kd.lookup(index, T, 5)
    np.testing.assert_array_equal(np.asarray(i), np.asarray(bi))
    qj, _, ij = jax.jit(lambda idx, T: kd.lookup(idx, T, 5))(index, T)
    np.testing.assert_array_equal(np.asarray(ij), np.asarray(bi))
    np.testing.assert_array_equal(np.asarray(qj), bank.q[np.asarray(bi)])
    # position-only index: nearest in position alone
    pidx = kd.build_seed_index(bank, "none", cache=False)
    _, dp, ip = kd.lookup(pidx, T, 1)
    ref = np.linalg.norm(bank.poses[None, :, :3, 3] - T[:, None, :3, 3], axis=-1)
    np.testing.assert_array_equal(np.asarray(ip)[:, 0], ref.argmin(1))
    with pytest.raises(ValueError, match="T_target"):
        kd.lookup(index, np.eye(3), 1)
