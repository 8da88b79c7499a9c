"""Batched trajectory projection: many random smooth paths tracked in one call.

For each robot (PR2 left arm, Panda), ``--n`` random S-figures (eq. 6.2 with random size, a
random board orientation, from random start configurations in the middle of the joint ranges,
projected relatively) of ``--samples`` samples each are tracked by ONE call of
:func:`jaxik.control.track` (one ``lax.scan`` over time, ``vmap`` over the paths). Reported:
compile (first call) and warm wall time, trajectories/s, sample-steps/s, and the share of
trajectories whose every sample is within 10 mm / 1 deg.

Baseline: the same paths with a Python loop over samples calling ``jaxik.solve`` (its
defaults) for one target at a time, warm-started from the previous sample's answer
(``q0 = previous``). The loop is timed on ``--loop-subset`` trajectories (after one warm-up
call) and its rate extrapolated: the table says so.

    PYTHONPATH=. python benchmarks/bench_control.py            # 1000 paths x 839 samples
    PYTHONPATH=. python benchmarks/bench_control.py --n 64 --samples 200 --loop-subset 1
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import benchkit  # noqa: E402
import jaxik  # noqa: E402
from jaxik import control  # noqa: E402


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.asarray(jaxik.rotations.matrix_from_quat(q))


def random_paths(chain, n, samples, seed=0):
    """``n`` random S-figures ``(n, samples, 4, 4)`` (relative) and start configurations."""
    rng = np.random.default_rng(seed)
    lo, hi = chain.nominal_limits()
    q0 = lo + (hi - lo) * rng.uniform(0.3, 0.7, size=(n, chain.dof))
    t = np.linspace(0.0, control.paths.S_FIGURE_DURATION, samples)
    ab = rng.uniform(0.02, 0.05, size=(n, 2))
    R = random_rotations(rng, n)
    P = np.broadcast_to(np.eye(4), (n, samples, 4, 4)).copy()
    for i in range(n):
        p = control.s_figure(t, ab[i, 0], ab[i, 1])
        P[i, :, :3, 3] = (p - p[:1]) @ R[i].T
    dt = float(t[1] - t[0])
    return P, q0, dt


def bench_batch(chain, P, q0, dt, qdot_max):
    """``(trajectories, first call s, second call s)`` of one ``control.track`` call."""
    return benchkit.first_and_best(lambda: control.track(chain, P, q0, dt=dt, relative=True,
                                                         qdot_max=qdot_max))


def bench_loop(chain, P, q0, subset):
    """Python loop over samples: jaxik.solve per target, q0 = previous sample's answer."""
    T0 = np.asarray(jaxik.fk(chain, q0[:subset]))
    targets = P[:subset].copy()
    targets[:, :, :3, :3] = np.einsum("bsij,bjk->bsik", P[:subset, :, :3, :3], T0[:, :3, :3])
    targets[:, :, :3, 3] += T0[:, None, :3, 3]
    jaxik.solve(chain, targets[0, 0], q0=q0[0]).q.block_until_ready()  # warm-up / compile
    ok = 0
    t0 = time.perf_counter()
    for b in range(subset):
        q = q0[b]
        good = True
        for s in range(targets.shape[1]):
            res = jaxik.solve(chain, targets[b, s], q0=q)
            q = np.asarray(res.q)
            good &= bool(res.success)
        ok += good
    return time.perf_counter() - t0, ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="paths per robot")
    ap.add_argument("--samples", type=int, default=839, help="samples per path")
    ap.add_argument("--loop-subset", type=int, default=3, help="paths timed in the loop")
    ap.add_argument("--robots", default="pr2_left_arm,panda")
    ap.add_argument("--qdot-max", type=float, default=2.0, help="joint speed limit (rad/s)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random paths")
    args = ap.parse_args(argv)
    print(f"# bench_control: {args.n} random S-figure paths x {args.samples} samples per robot, "
          f"one track() call, seed {args.seed}; {benchkit.machine_line()}")
    print(f"{'robot':<14} {'compile+1st (s)':>15} {'warm (s)':>9} {'traj/s':>9} "
          f"{'sample-steps/s':>15} {'all samples ok':>15} | {'loop traj/s':>11} "
          f"{'loop steps/s':>12} {'loop ok':>8} {'speed-up':>9}")
    for name in args.robots.split(","):
        chain = jaxik.load_robot(name)
        P, q0, dt = random_paths(chain, args.n, args.samples, seed=args.seed)
        tr, first, warm = bench_batch(chain, P, q0, dt, args.qdot_max)
        steps = args.n * (args.samples - 1)
        ok = float(np.mean(np.asarray(tr.success)))
        sub = max(1, min(args.loop_subset, args.n))
        loop_s, loop_ok = bench_loop(chain, P, q0, sub)
        loop_rate = sub / loop_s
        print(f"{name:<14} {first:>15.2f} {warm:>9.2f} {args.n / warm:>9.1f} "
              f"{steps / warm:>15.3g} {100 * ok:>14.1f}% | {loop_rate:>11.3f} "
              f"{loop_rate * (args.samples - 1):>12.3g} {loop_ok:>4}/{sub:<3} "
              f"{(args.n / warm) / loop_rate:>8.0f}x")
    print(f"# loop: a Python loop over the samples of {args.loop_subset} path(s) per robot "
          f"calling jaxik.solve (defaults) per sample with q0 = previous answer; its rate is "
          f"extrapolated from that subset. 'ok': every sample within 10 mm / 1 deg (track: "
          f"Trajectory.success; loop: every solve succeeded, at the solver's own tolerance).")
    print(f"# load average at the end: {benchkit.load1():.2f}")


if __name__ == "__main__":
    main()
