"""Multi-start strategies (jaxik.multistart): success % at the thesis criterion (10 mm / 1 deg,
per coordinate / axis, 6.1.10) and at the strict one (1e-6 m / 1e-6 rad, geodesic), and solves
per second, for a single start vs serial / kd-tree / parallel trials on PUMA, PA10, the PR2
right arm and EXO.

    python benchmarks/bench_multistart.py --n 10000
    python benchmarks/bench_multistart.py --quick          # n=200, two robots

Targets: FK of uniform random in-limit configurations (seed 1). Config
DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60 (STRICT appended for the strict rows). Timings: wall time of
a second call (compiled), so compile time is reported separately. float64.
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import benchkit  # noqa: E402
import jaxik  # noqa: E402
from jaxik import multistart as ms  # noqa: E402

BASE = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--robots", default="puma,pa10,pr2_right_arm,exo")
    ap.add_argument("--strategies", default="single,serial:3,kdtree:3,kdtree:10:parallel,parallel:8")
    ap.add_argument("--no-compile-run", action="store_true",
                    help="time the first call only (includes compilation)")
    a = ap.parse_args()
    n = 200 if a.quick else a.n
    robots = ["puma", "pa10"] if a.quick else a.robots.split(",")
    print(f"n={n}, config {BASE}; {benchkit.machine_line()}")
    print(f"{'robot':15s} {'strategy':20s} {'thesis %':>9s} {'strict %':>9s} "
          f"{'solves/s':>9s} {'strict/s':>9s} {'mean it':>8s} {'1st call s':>10s}")
    for name in robots:
        chain = jaxik.load_robot(name)
        T = benchkit.random_targets(chain, n, seed=1)
        for strat in a.strategies.split(","):
            row = []
            first = 0.0
            for cfg in (BASE, BASE + "-STRICT"):
                t0 = time.perf_counter()
                r = ms.multistart_solve(chain, T, strat, config=cfg)
                t1 = time.perf_counter()
                first += t1 - t0
                if not a.no_compile_run:
                    t0 = time.perf_counter()
                    r = ms.multistart_solve(chain, T, strat, config=cfg)
                    t1 = time.perf_counter()
                row.append((100 * r.success.mean(), n / (t1 - t0), r.iterations.mean()))
            print(f"{name:15s} {strat:20s} {row[0][0]:9.2f} {row[1][0]:9.2f} {row[0][1]:9.0f} "
                  f"{row[1][1]:9.0f} {row[0][2]:8.1f} {first:10.1f}", flush=True)


if __name__ == "__main__":
    main()
