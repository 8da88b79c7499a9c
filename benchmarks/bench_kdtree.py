"""kd-tree benchmark: build time and exact k-NN query time vs brute force (and scipy's cKDTree
when scipy is installed), for both split rules, on 12-D pose features of a robot's RND bank.

    python benchmarks/bench_kdtree.py                       # N = 1e4, 1e5; k = 1, 5, 10
    python benchmarks/bench_kdtree.py --sizes 1000000 --brute-queries 200
    python benchmarks/bench_kdtree.py --sweep               # leaf size x lanes, N = 1e5

Times are per query, after ``block_until_ready``, the best of ``--reps`` runs; compile time
(first call minus a run) is reported separately. Every tree result is checked against brute
force (indices and distances bitwise equal) on the brute-force subset of the queries.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import benchkit
import jaxik
from jaxik import kdtree as kd


def _timed(fn, reps):
    """``(result, best of reps s, compile s = first call - best)``."""
    out, first, best = benchkit.first_and_best(fn, reps)
    return out, best, max(first - best, 0.0)


def _features(chain, n, seed, orientation, weight):
    T = benchkit.random_targets(chain, n, seed)
    return np.asarray(kd.pose_features(T, orientation, weight))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="puma")
    ap.add_argument("--sizes", default="10000,100000")
    ap.add_argument("--ks", default="1,5,10")
    ap.add_argument("--splits", default="cycle,widest")
    ap.add_argument("--queries", type=int, default=10_000)
    ap.add_argument("--brute-queries", type=int, default=2_000,
                    help="queries timed for brute force (a subset of --queries)")
    ap.add_argument("--leaf-size", type=int, default=32)
    ap.add_argument("--lanes", default=str(kd.DEFAULT_LANES),
                    help="query lanes (an int, or 'none' for one vmap over all queries)")
    ap.add_argument("--orientation", default="matrix", choices=kd.ORIENTATIONS)
    ap.add_argument("--weight", type=float, default=0.1)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--sweep", action="store_true",
                    help="time leaf sizes x lanes at the largest N, k = max(ks)")
    ap.add_argument("--csv", default=None, help="write the table to this CSV file")
    a = ap.parse_args(argv)

    sizes = [int(s) for s in a.sizes.split(",")]
    ks = [int(s) for s in a.ks.split(",")]
    splits = a.splits.split(",")
    lanes = None if a.lanes.lower() == "none" else int(a.lanes)
    chain = jaxik.load_robot(a.robot)
    try:
        from scipy.spatial import cKDTree
        import scipy
        scipy_version = scipy.__version__
    except ImportError:  # benchmark-only dependency
        cKDTree, scipy_version = None, "not installed"
    print(f"# jaxik kd-tree benchmark | robot {a.robot} ({chain.dof} dof) | features "
          f"{a.orientation} ({kd.feature_dim(a.orientation)}-D), weight {a.weight} m/rad")
    print(f"# {benchkit.machine_line()}, scipy {scipy_version}")
    print(f"# queries: {a.queries} tree / {a.brute_queries} brute force; leaf_size "
          f"{a.leaf_size}, lanes {lanes}, float "
          f"{'64' if jax.config.jax_enable_x64 else '32'}; times per query in microseconds")

    Q_all = _features(chain, a.queries, 12345, a.orientation, a.weight)
    nb = min(a.brute_queries, a.queries)
    rows = []
    for n in sizes:
        F = _features(chain, n, 1, a.orientation, a.weight)
        Qb = Q_all[:nb]
        brute = {}
        for k in ks:
            (bd, bi), t, c = _timed(lambda: kd.brute_force(F, Qb, k), a.reps)
            brute[k] = (np.asarray(bd), np.asarray(bi), t / nb)
        ck = {}
        if cKDTree is not None:
            t0 = time.perf_counter()
            st = cKDTree(F)
            sb = time.perf_counter() - t0
            for k in ks:
                best = np.inf
                for _ in range(a.reps):
                    t0 = time.perf_counter()
                    st.query(Q_all, k=k, workers=1)
                    best = min(best, time.perf_counter() - t0)
                ck[k] = best / len(Q_all)
            print(f"# N={n}: cKDTree build {sb * 1e3:.1f} ms")
        for split in splits:
            t0 = time.perf_counter()
            tree = kd.build(F, leaf_size=a.leaf_size, split=split)
            tb = time.perf_counter() - t0
            for k in ks:
                (d, i), t, c = _timed(lambda: kd.query(tree, Q_all, k, lanes=lanes), a.reps)
                bd, bi, tbf = brute[k]
                exact = (np.array_equal(np.asarray(i)[:nb], bi)
                         and np.array_equal(np.asarray(d)[:nb], bd))
                rows.append(dict(N=n, split=split, depth=tree.depth, build_ms=tb * 1e3, k=k,
                                 compile_s=c, tree_us=t / len(Q_all) * 1e6,
                                 brute_us=tbf * 1e6, speedup=tbf / (t / len(Q_all)),
                                 ckdtree_us=ck.get(k, np.nan) * 1e6, exact=exact))
    hdr = ("N", "split", "depth", "build_ms", "k", "compile_s", "tree_us", "brute_us",
           "speedup", "ckdtree_us", "exact")
    print(benchkit.markdown_table(hdr, [[_fmt(r[h]) for h in hdr] for r in rows]))
    if a.csv:
        benchkit.write_csv(a.csv, hdr, rows)
    if not all(r["exact"] for r in rows):
        raise SystemExit("kd-tree results differ from brute force")

    if a.sweep:
        n, k = max(sizes), max(ks)
        F = _features(chain, n, 1, a.orientation, a.weight)
        print(f"\n# sweep: N={n}, k={k}, split widest; tree us/query")
        bss = [None, 64, 256, 1024]
        print(benchkit.markdown_table(["leaf_size", "depth"] + [f"lanes {b}" for b in bss], []))
        for leaf in (8, 16, 32, 64, 128):
            tree = kd.build(F, leaf_size=leaf, split="widest")
            cells = []
            for b in bss:
                _, t, _ = _timed(lambda: kd.query(tree, Q_all, k, lanes=b), a.reps)
                cells.append(f"{t / len(Q_all) * 1e6:.1f}")
            print(benchkit.markdown_row([leaf, tree.depth] + cells), flush=True)


def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


if __name__ == "__main__":
    main()
