"""Benchmark: the UR5 reachability map against an analytic ground truth, the strategy trade,
and base placement against random bases (issue 25).

    python benchmarks/bench_reach.py [--resolution 0.05] [--directions 50] [--seeds restart:16]
        [--compare restart:8,restart:16,restart:32,restart:128] [--compare-voxels 200]
        [--bases 1000] [--grasps 50] [--skip-map] [--skip-placement] [--out DIR]

1. Strategy trade (``--compare``): the poses of ``--compare-voxels`` random voxels of the map
   (all their directions) solved with each strategy by ``jaxik.solve_batch``; warm time
   (a first call compiles), success, false negatives against the ground truth.
2. The map: ``jaxik.reach.reachability_map`` of the UR5 (float64, the stream engine, default
   chunks) at ``--resolution`` x ``--directions``; voxels, poses, time, peak RSS.
   False positives: reachable poses whose solution fails an FK re-check done here
   (``benchkit.recheck``, jaxik's FK and criterion at 1e-6 m / 1e-6 rad, joints in range),
   plus the solve's own claims the map's re-check refused (``false_claims``).
   False negatives: poses the map calls unreachable that the ground truth reaches.
3. Ground truth: EAIK (``pip install EAIK``, the analytic IK of 6R arms by subproblem
   decomposition) on the UR5's DH table; a pose is truly reachable iff EAIK returns a
   non-least-squares solution within the joint limits whose pose by jaxik's FK is within
   1e-6 m / 1e-6 rad. Poses the map reaches (FK-verified) that EAIK does not are counted
   apart as ``eaik_missed``: they are reachable, the analytic solver lost them (singular
   configurations), so they are no false positives.
4. Base placement: ``--grasps`` grasp poses on a table (top-down approach, tilted up to 30
   deg, random yaw); ``jaxik.reach.base_placement`` on the map, then the same grasps solved
   (the same solver, ``seeds=None``: jaxik's default) from each of ``--bases`` random floor
   bases around the table; the issue's acceptance: the placement solves at least as many as
   the best random base.

Results: a table on stdout, ``bench_reach.csv`` and ``bench_reach.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

import benchkit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

UR5_DH = dict(alpha=np.deg2rad([90, 0, 0, 90, -90, 0]),
              a=np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]),
              d=np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]))


def ground_truth(chain, T, block: int = 50000) -> np.ndarray:
    """Whether EAIK reaches each pose ``T (N, 4, 4)`` (module docstring, point 3)."""
    import jaxik
    from eaik.IK_DH import DhRobot

    robot = DhRobot(UR5_DH["alpha"], UR5_DH["a"], UR5_DH["d"])
    lo, hi = np.asarray(chain.lower), np.asarray(chain.upper)
    out = np.zeros(len(T), bool)
    for a in range(0, len(T), block):
        sols = robot.IK_batched(list(T[a:a + block]))
        qs, owner = [], []
        for i, s in enumerate(sols):
            if s.num_solutions():
                Q = np.asarray(s.Q)[~np.asarray(s.is_LS, bool)]
                Q = Q[np.all((Q >= lo) & (Q <= hi), axis=1)]
                qs.append(Q)
                owner.append(np.full(len(Q), a + i))
        if not qs:
            continue
        Q, owner = np.concatenate(qs), np.concatenate(owner)
        n = len(Q)
        pad = -n % (1 << 16)     # a few shapes, not one compiled re-check per block
        Q = np.concatenate([Q, np.zeros((pad, Q.shape[1]))])
        Tq = np.concatenate([T[owner], np.broadcast_to(np.eye(4), (pad, 4, 4))])
        chk = benchkit.recheck(chain, Q, Tq)
        out[owner[chk["passes"][:n]]] = True
    return out


def compare_strategies(chain, rmap_centers, rotations, strategies, voxels, seed=0):
    import jaxik
    from jaxik.reach.directions import sample_poses

    rng = np.random.default_rng(seed)
    sel = rmap_centers[rng.choice(len(rmap_centers), min(voxels, len(rmap_centers)),
                                  replace=False)]
    T = sample_poses(sel, rotations)
    truth = ground_truth(chain, T)
    rows = []
    for s in strategies:
        jaxik.solve_batch(chain, T, seeds=s)                    # compiles
        t0 = time.perf_counter()
        r = jaxik.solve_batch(chain, T, seeds=s)
        dt = time.perf_counter() - t0
        ok = np.asarray(r.success) & benchkit.recheck(chain, r.q, T)["passes"]
        fn = int(np.sum(truth & ~ok))
        rows.append(dict(strategy=s, poses=len(T), seconds=round(dt, 3),
                         poses_per_s=round(len(T) / dt), success_pct=round(100 * ok.mean(), 3),
                         false_neg=fn, false_neg_pct=round(100 * fn / max(truth.sum(), 1), 3),
                         load1=round(benchkit.load1(), 2)))
        print(f"  {s:<12} {dt:7.2f} s  {len(T) / dt:9,.0f} poses/s  success "
              f"{100 * ok.mean():6.2f} %  FN {fn} ({rows[-1]['false_neg_pct']} %)  "
              f"load {benchkit.load1():.2f}", flush=True)
    return rows, float(truth.mean())


def table_grasps(n, seed=1):
    """``n`` grasps on a 0.6 x 0.4 m table top at z 0.4 m centred at (0.9, 0.3): approach
    axis down, tilted up to 30 deg, random yaw."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = 0.9 + rng.uniform(-0.3, 0.3, n)
    T[:, 1, 3] = 0.3 + rng.uniform(-0.2, 0.2, n)
    T[:, 2, 3] = 0.4 + 0.05
    down = Rotation.from_euler("x", np.pi)
    axis = rng.normal(size=(n, 2))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    tilt = Rotation.from_rotvec(np.c_[axis, np.zeros(n)] * rng.uniform(0, np.radians(30), (n, 1)))
    yaw = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (n, 1)))
    T[:, :3, :3] = (yaw * tilt * down).as_matrix()
    return T


def placement_check(chain, rmap, n_grasps, n_bases, seed=2):
    import jaxik
    from jaxik.reach.placement import floor_pose

    grasps = table_grasps(n_grasps)
    t0 = time.perf_counter()
    bp = jaxik.reach.base_placement(rmap, grasps, chain)
    t_place = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    reach = rmap.reach
    xy = np.c_[rng.uniform(0.9 - 0.3 - reach, 0.9 + 0.3 + reach, n_bases),
               rng.uniform(0.3 - 0.2 - reach, 0.3 + 0.2 + reach, n_bases)]
    yaw = rng.uniform(-np.pi, np.pi, n_bases)
    counts = np.zeros(n_bases, int)
    t0 = time.perf_counter()
    for i in range(n_bases):
        placed = chain.with_base(floor_pose(xy[i, 0], xy[i, 1], yaw[i]) @ np.asarray(chain.base))
        r = jaxik.solve_batch(placed, grasps)
        counts[i] = int(np.sum(benchkit.recheck(placed, r.q, grasps, r.success)["verified"]))
    t_random = time.perf_counter() - t0
    chk = benchkit.recheck(bp.chain, np.nan_to_num(bp.q), grasps, bp.success)
    return dict(grasps=n_grasps, bases=n_bases, placement_solved=bp.n_solved,
                placement_verified=int(chk["verified"].sum()), placement_false=chk["false"],
                placement_x=round(bp.x, 3), placement_y=round(bp.y, 3),
                placement_yaw_deg=round(float(np.degrees(bp.yaw)), 1),
                placement_seconds=round(t_place, 2), random_best=int(counts.max()),
                random_median=float(np.median(counts)),
                random_seconds=round(t_random, 1), accepted=bool(bp.n_solved >= counts.max()),
                load1=round(benchkit.load1(), 2)), bp


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="ur5", choices=["ur5"])
    ap.add_argument("--resolution", type=float, default=0.05)
    ap.add_argument("--directions", type=int, default=50)
    ap.add_argument("--seeds", default=None, help="the map's strategy (default the library's)")
    ap.add_argument("--compare", default="restart:8,restart:16,restart:32,restart:128")
    ap.add_argument("--compare-voxels", type=int, default=200)
    ap.add_argument("--grasps", type=int, default=50)
    ap.add_argument("--bases", type=int, default=1000)
    ap.add_argument("--skip-map", action="store_true", help="the strategy trade only")
    ap.add_argument("--skip-placement", action="store_true")
    ap.add_argument("--out", default="benchmarks/results/reach")
    args = ap.parse_args()

    import jax
    jax.config.update("jax_enable_x64", True)
    import jaxik
    from jaxik import reach

    info = benchkit.machine_info("EAIK", "h5py")
    print(benchkit.machine_line(info), flush=True)
    chain = jaxik.load_robot(args.robot)
    strategy = args.seeds or reach.DEFAULT_STRATEGY
    result = dict(machine=info, resolution=args.resolution, directions=args.directions,
                  strategy=strategy)
    center, radius = reach.estimate_reach(chain)
    centers = reach.voxel_centers(args.resolution, center, radius)
    rotations = reach.sample_rotations(args.directions)
    if args.compare:
        print(f"strategy trade on {args.compare_voxels} random voxels x {args.directions} "
              f"directions:", flush=True)
        rows, frac = compare_strategies(chain, centers, rotations, args.compare.split(","),
                                        args.compare_voxels)
        result["compare"], result["compare_truth_reachable"] = rows, frac
        benchkit.write_csv(os.path.join(args.out, "bench_reach_strategies.csv"),
                           list(rows[0]), rows)
    if not args.skip_map:
        load0 = benchkit.load1()
        m = reach.reachability_map(chain, args.resolution, args.directions, strategy=strategy,
                                   progress=True)
        peak = benchkit.peak_rss_mib()
        P = m.poses
        ok = np.nonzero(m.reachable)[0]
        fp = benchkit.recheck(chain, m.q[ok], P[ok])["false"] + m.false_claims
        t0 = time.perf_counter()
        truth = ground_truth(chain, P)
        t_truth = time.perf_counter() - t0
        fn = int(np.sum(truth & ~m.reachable))
        missed = int(np.sum(m.reachable & ~truth))
        row = dict(robot=chain.name, resolution=args.resolution, directions=args.directions,
                   strategy=strategy, voxels=m.n_voxels, poses=m.n_poses,
                   reachable=int(m.reachable.sum()), reach_m=round(m.reach, 3),
                   seconds=round(m.seconds, 1), poses_per_s=round(m.n_poses / m.seconds),
                   peak_rss_mib=round(peak), false_pos=int(fp), false_claims=m.false_claims,
                   truth_reachable=int(truth.sum()), false_neg=fn,
                   false_neg_pct=round(100 * fn / max(truth.sum(), 1), 4),
                   eaik_missed=missed, truth_seconds=round(t_truth, 1),
                   load1_start=round(load0, 2), load1_end=round(benchkit.load1(), 2))
        result["map"] = row
        print(benchkit.format_table([(k, "") for k in row], [list(row.values())]), flush=True)
        benchkit.write_csv(os.path.join(args.out, "bench_reach.csv"), list(row), [row])
        m.to_npz(os.path.join(args.out, f"{chain.name}_map.npz"))
        if not args.skip_placement:
            prow, bp = placement_check(chain, m, args.grasps, args.bases)
            result["placement"] = prow
            print(benchkit.format_table([(k, "") for k in prow], [list(prow.values())]))
            try:
                bp.plot(os.path.join(args.out, "placement.png"))
                m.plot(os.path.join(args.out, f"{chain.name}_reach.png"))
            except ImportError as exc:
                print(f"(no pictures: {exc})")
    with open(os.path.join(args.out, "bench_reach.json"), "w") as f:
        json.dump(result, f, indent=1, default=str)
    print(f"wrote {args.out}/bench_reach.json")


if __name__ == "__main__":
    main()
