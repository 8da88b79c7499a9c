"""Benchmark: solves/s on 1 against 2 XLA host devices (jaxik.distributed).

    python benchmarks/bench_devices.py [--robot pa10] [--n 16384] [--seed 0] [--repeats 3]

Each device count runs in its own subprocess (``XLA_FLAGS=--xla_force_host_platform_device_count
=D`` must be set before jax starts), on the same targets ``jaxik.fk(chain, chain.random_q(n,
seed))`` (float64, jaxik's default solver). Rows:

* 1 device, ``solve_batch(workers=1)``: one compiled call at a time;
* 1 device, ``solve_batch(workers=2)``: two threads on one device (jaxik's default on 2 cores);
* 2 devices, ``solve_batch_on_devices(devices=jax.devices())``: one thread per device;
* 2 devices, ``solve_sharded`` of targets sharded over a 1-D mesh of the 2 devices.

The pieces are the same in every row (``chunk_size = n / 2``), so every row solves the same
sub-batches. 'cold s' is the first call (compilation included); 'solves/s' is n over the best
of ``--repeats`` warm calls (after ``block_until_ready``). Every claimed success is re-checked
by float64 forward kinematics (:func:`benchkit.recheck`, jaxik's geodesic criterion at the
solver's tolerances, joints in range); 'false' counts claims that fail it. 'load' is the
1-minute load average after the row: the machine may be shared, so read the rows of one run
against each other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def child(args) -> None:
    sys.path.insert(0, ROOT)
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    import benchkit
    import jaxik
    from jaxik import distributed

    chain = jaxik.load_robot(args.robot)
    T = benchkit.random_targets(chain, args.n, args.seed)
    cfg = jaxik.DEFAULT_CONFIG
    half = args.n // 2
    devs = jax.devices()
    runs = []
    if len(devs) == 1:
        runs.append(("solve_batch workers=1", lambda: jaxik.solve_batch(
            chain, T, chunk_size=half, workers=1)))
        runs.append(("solve_batch workers=2", lambda: jaxik.solve_batch(
            chain, T, chunk_size=half, workers=2)))
    else:
        runs.append((f"solve_batch_on_devices ({len(devs)})", lambda: distributed.
                     solve_batch_on_devices(chain, T, devices=devs, chunk_size=half)))
        mesh = Mesh(np.array(devs), ("d",))
        Ts = jax.device_put(T, NamedSharding(mesh, PartitionSpec("d")))
        runs.append((f"solve_sharded ({len(devs)})", lambda: distributed.solve_sharded(chain,
                                                                                       Ts)))
    out = []
    for name, fn in runs:
        r, cold, best = benchkit.first_and_best(fn, args.repeats)
        v = benchkit.recheck(chain, r.q, T, r.success, float(cfg.pos_tol), float(cfg.rot_tol))
        out.append(dict(mode=name, devices=len(devs), cold_s=cold, warm_s=best,
                        solves_s=args.n / best, success=100 * v["claimed"].mean(),
                        false=v["false"], load=benchkit.load1()))
    print("RESULT " + json.dumps(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="pa10")
    ap.add_argument("--n", type=int, default=16384)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.n < 2 or args.n % 2:
        raise SystemExit("error: --n must be an even number >= 2")
    if args.child:
        child(args)
        return
    import jax

    import benchkit

    jax.config.update("jax_enable_x64", True)   # as in the children, for the machine line
    print(f"bench_devices: robot {args.robot}, n {args.n}, seed {args.seed}, float64, default "
          f"solver; {benchkit.machine_line()}")
    rows = []
    for d in (1, 2):
        env = dict(os.environ, JAX_PLATFORMS="cpu",
                   XLA_FLAGS=f"--xla_force_host_platform_device_count={d}",
                   PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
        cmd = [sys.executable, os.path.abspath(__file__), "--child", "--robot", args.robot,
               "--n", str(args.n), "--seed", str(args.seed), "--repeats", str(args.repeats)]
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if p.returncode:
            raise SystemExit(f"the {d}-device run failed:\n{p.stderr[-3000:]}")
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1]
        rows += json.loads(line[len("RESULT "):])
    cols = [("mode", ""), ("devices", "d"), ("cold s", ".2f", "cold_s"),
            ("warm s", ".3f", "warm_s"), ("solves/s", ",.0f", "solves_s"),
            ("success %", ".2f", "success"), ("false", "d"), ("load", ".2f")]
    print(benchkit.format_table(cols, rows))


if __name__ == "__main__":
    main()
