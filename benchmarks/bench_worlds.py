"""Benchmark: one world per target against one world for all, the same targets.

    python benchmarks/bench_worlds.py --seed S [--n 1000] [--repeat 2]

The PUMA with two spheres (forearm and wrist) over a floor: ``one world`` puts the floor
0.2 m under the base for every target; ``per-target worlds`` gives each target its own floor,
uniform in [-0.3, -0.1] m (``jaxik.solve_batch(chain, T, collision=model, world=W)`` with a
world of batch shape ``(n,)``, :mod:`jaxik.multistart.worlds`). Targets: FK of uniform random
in-limit configurations drawn with ``--seed`` (some lie under their floor: not reachable
clear). Prints the first call's time (compilation included), the best warm rate of
``--repeat`` passes and the verified success: every claim re-checked by FK at 1e-6 m / 1e-6
rad and on the spheres' clearance of its own floor, written out in numpy."""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchkit  # noqa: E402

SPHERES = (("link3", (0.0, 0.0, 0.0, 0.08)), ("link6", (0.0, 0.0, 0.05, 0.05)))
MARGIN = 0.01


def _verified(jaxik, puma, T, res, floors):
    """Claims re-checked: the pose by :func:`benchkit.recheck` (FK at 1e-6 m / 1e-6 rad,
    joints in range), the spheres' clearance of each target's own floor in numpy."""
    q = np.asarray(res.q)
    chk = benchkit.recheck(puma, q, T, np.asarray(res.success))
    L = np.asarray(jaxik.link_poses(puma, q))
    d = np.full(len(q), np.inf)
    for link, (x, y, z, r) in SPHERES:
        Fl = L[:, puma.link_names.index(link)]
        ctr = Fl[:, :3, :3] @ np.array([x, y, z]) + Fl[:, :3, 3]
        d = np.minimum(d, ctr[:, 2] - floors - r)
    good = chk["verified"] & (d >= MARGIN - 1e-12)
    return good, int(np.sum(chk["claimed"] & ~good))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--repeat", type=int, default=2)
    args = p.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    import jaxik
    import jaxik.collision as col

    print(f"{os.cpu_count()} cores, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
          f"; jax {jax.__version__}, seed {args.seed}, {args.n} targets, margin {MARGIN} m")
    puma = jaxik.load_robot("puma")
    model = col.CollisionModel.from_links({f"s{i}": (link, [list(s)])
                                           for i, (link, s) in enumerate(SPHERES)})
    rng = np.random.default_rng(args.seed)
    h = rng.uniform(-0.3, -0.1, args.n)
    T = np.asarray(jaxik.fk(puma, puma.random_q(args.n, seed=args.seed)))
    cases = (("one world", col.World(planes=([[0.0, 0.0, 1.0]], [-0.2])),
              np.full(args.n, -0.2)),
             ("per-target worlds", col.World(planes=(np.tile([[0.0, 0.0, 1.0]], (args.n, 1, 1)),
                                                     h[:, None])), h))
    for name, world, floors in cases:
        times = []
        for _ in range(1 + args.repeat):
            t = time.perf_counter()
            res = jaxik.solve_batch(puma, T, collision=model, world=world, margin=MARGIN)
            jax.block_until_ready(res.q)
            times.append(time.perf_counter() - t)
        good, false = _verified(jaxik, puma, T, res, floors)
        print(f"{name:18s} first call {times[0]:5.1f} s, warm {args.n / min(times[1:]):8,.0f} "
              f"solves/s, verified {100 * good.mean():.1f} %, false claims {false}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
