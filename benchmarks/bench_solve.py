"""Benchmark: batched IK throughput of jaxik.solvers against a naive jax baseline.

Setting (issue 4): PA10 and PR2 right arm, N reachable random targets (FK of uniform random
in-limit configurations), thesis start configuration q0 = q_l + 0.3 (q_h - q_l),
DLS(ADF) + VJM(TM) + DiCaCo+AxInPr(ijk), MNI 60, strict tolerance (position <= 1e-6 m and
rotation <= 1e-6 rad), float64.

Baseline, same settings, in the same run: ``jax.vmap`` of a straightforward
``lax.while_loop`` DLS-ADF step built on ``jax.jacfwd`` of a 4x4-matmul forward kinematics
and ``jnp.linalg.solve``.

    python benchmarks/bench_solve.py [--n 10000] [--robots pa10,pr2_right_arm]

A second table (issue 5) runs multi-start strategies (``solve_batch(..., seeds=...)``) on
PUMA, PA10, PR2 right arm and EXO (``--strategy-robots``), each at the thesis criterion
(10 mm per coordinate / 1 degree per axis, limits respected) and at the strict tolerance, for
the settings of ``--strategies`` (``CONFIG@SEEDS`` items separated by ``;``; default: jaxik's
recommended settings, then the thesis's Test 10 setting with kd-tree and parallel trials).
Every reported success is re-checked with jaxik's forward kinematics. ``--only strategies``
or ``--only baseline`` runs one table.

Compile and run time are reported separately (run time after ``block_until_ready``, best of
``--repeat`` runs).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)  # a benchmark script may choose the precision
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxik  # noqa: E402
from jaxik.metrics.success import recheck as success_recheck  # noqa: E402
from jaxik import solve, solve_batch  # noqa: E402
from jaxik.solvers import SolverConfig  # noqa: E402
from jaxik.solvers.inputs import default_q0  # noqa: E402

CFG = dict(method="dls", damping="adaptive", joint_limits="vjm_trig", metric="DiCaCo+AxInPr(ijk)",
           criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6, max_iters=60, damping_factor=0.4,
           damping_gain=2.0)


# ---------------------------------------------------------------------- naive baseline
def naive_solver(chain):
    """vmap(while_loop(DLS-ADF step)) with jacfwd of a 4x4-matmul FK and jnp.linalg.solve."""
    pre = jnp.asarray(chain.pre)
    post = jnp.asarray(chain.post)
    base = jnp.asarray(chain.base)
    tool = jnp.asarray(chain.tools[0])
    lo = jnp.asarray(chain.nominal_limits()[0])
    hi = jnp.asarray(chain.nominal_limits()[1])
    lim = jnp.asarray(np.asarray(chain.limited, bool))
    al, be = (hi - lo) / 2, (hi + lo) / 2

    def fk(q):
        T = base
        for i in range(chain.dof):  # serial chain, all revolute
            c, s = jnp.cos(q[i]), jnp.sin(q[i])
            Rz = jnp.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
            T = T @ pre[i] @ Rz @ post[i]
        return T @ tool

    def qmap(th):
        return jnp.where(lim, al * jnp.cos(th) + be, th)

    def resid(th, Tt):
        T = fk(qmap(th))
        return jnp.concatenate([T[:3, 3] - Tt[:3, 3],
                                jnp.sum(T[:3, :3] * Tt[:3, :3], axis=0) - 1.0])

    def ok(th, Tt):
        T = fk(qmap(th))
        dp = jnp.linalg.norm(T[:3, 3] - Tt[:3, 3])
        Rr = T[:3, :3] @ Tt[:3, :3].T
        ang = jnp.arccos(jnp.clip((jnp.trace(Rr) - 1) / 2, -1, 1))
        return (dp <= 1e-6) & (ang <= 1e-6)

    def one(Tt, q0):
        th0 = jnp.where(lim, jnp.arccos(jnp.clip((q0 - be) / al, -1, 1)), q0)
        e0 = resid(th0, Tt)

        def cond(c):
            th, e, lam, it, done = c
            return (~done) & (it < 60)

        def body(c):
            th, e, lam, it, done = c
            Jt = jax.jacfwd(resid)(th, Tt)
            d = -Jt.T @ jnp.linalg.solve(Jt @ Jt.T + lam ** 2 * jnp.eye(6), e)
            th2 = th + d
            e2 = resid(th2, Tt)
            lam2 = jnp.where(e2 @ e2 < e @ e, lam / 2.0, lam * 2.0)
            return th2, e2, lam2, it + 1, ok(th2, Tt)

        th, e, lam, it, done = jax.lax.while_loop(
            cond, body, (th0, e0, jnp.asarray(0.4), jnp.asarray(0), ok(th0, Tt)))
        return qmap(th), done, it

    return jax.jit(jax.vmap(one))


def timed(fn, *args, repeat=2):
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t0)
    return out, max(first - best, 0.0), best


def default_strategies():
    thesis = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"
    return [f"{jaxik.RECOMMENDED_CONFIG}@{jaxik.RECOMMENDED_SEEDS}",
            f"{jaxik.RECOMMENDED_CONFIG}@single",
            f"{thesis}@kdtree:10:parallel", f"{thesis}@parallel:8"]


def recheck(chain, T, r, strict):
    """Success of the returned q judged again from its forward kinematics by jaxik's one
    success criterion (:func:`jaxik.metrics.success.recheck`, full pose, joints in range):
    strict = geodesic at 1e-6 m / 1e-6 rad, otherwise the thesis's 10 mm per coordinate and
    1 degree per axis."""
    if strict:
        kind, pos_tol, rot_tol = "geodesic", 1e-6, 1e-6
    else:
        kind, pos_tol, rot_tol = "thesis", 0.01, np.radians(1.0)
    return success_recheck(chain, np.asarray(r.q), np.asarray(T), kind, pos_tol, rot_tol,
                           require_in_range=True).reshape(-1)


def strategy_table(args):
    items = [t.strip() for t in (args.strategies or "").split(";") if t.strip()] \
        or default_strategies()
    print(f"\nmulti-start strategies: N={args.n} targets per robot, float64; thesis = 10 mm "
          f"per coordinate and 1 deg per axis, strict = 1e-6 m and 1e-6 rad (geodesic); "
          f"solves/s from the second call (the first compiles; its extra time is 'compile s')")
    hdr = (f"{'robot':<14} {'config':<36} {'seeds':<26} {'thesis %':>8} {'strict %':>8} "
           f"{'thesis/s':>9} {'strict/s':>9} {'mean it':>7} {'compile s':>9}")
    rows = []
    print(hdr, flush=True)
    print("-" * len(hdr), flush=True)
    for name in args.strategy_robots.split(","):
        chain = jaxik.load_robot(name)
        T = np.asarray(jaxik.fk(chain, chain.random_q(args.n, seed=args.seed)))
        for item in items:
            cfg, _, seeds = item.partition("@")
            seeds = seeds or None
            res = {}
            for crit in ("THESIS", "STRICT"):
                key = f"{cfg}-{crit}"
                t0 = time.perf_counter()
                solve_batch(chain, T, config=key, seeds=seeds)
                t1 = time.perf_counter() - t0
                t0 = time.perf_counter()
                r = solve_batch(chain, T, config=key, seeds=seeds)
                t = time.perf_counter() - t0
                ok = np.asarray(r.success, bool).reshape(-1)
                checked = recheck(chain, T, r, crit == "STRICT")
                if np.any(ok & ~checked):
                    raise AssertionError(f"{name} {item} {crit}: {int(np.sum(ok & ~checked))} "
                                         f"reported successes fail the re-check")
                res[crit] = (100 * ok.mean(), args.n / t, float(np.mean(r.iterations)),
                             max(t1 - t, 0.0))
            row = (name, cfg, seeds or "single", res["THESIS"][0], res["STRICT"][0],
                   res["THESIS"][1], res["STRICT"][1], res["STRICT"][2],
                   res["THESIS"][3] + res["STRICT"][3])
            rows.append(row)
            line = (f"{row[0]:<14} {row[1]:<36} {row[2]:<26} {row[3]:>8.2f} {row[4]:>8.2f} "
                    f"{row[5]:>9,.0f} {row[6]:>9,.0f} {row[7]:>7.1f} {row[8]:>9.1f}")
            print(line, flush=True)
    if args.csv:
        import csv

        path = args.csv.replace(".csv", "") + "_strategies.csv"
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["robot", "config", "seeds", "thesis_pct", "strict_pct",
                        "thesis_solves_per_s", "strict_solves_per_s", "strict_mean_iterations",
                        "compile_s"])
            w.writerows(rows)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--robots", default="pa10,pr2_right_arm")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", default=None, help="also write the table as CSV")
    ap.add_argument("--strategies", default=None,
                    help="CONFIG@SEEDS items separated by ';' (default: recommended + thesis)")
    ap.add_argument("--strategy-robots", default="puma,pa10,pr2_right_arm,exo")
    ap.add_argument("--only", choices=("baseline", "strategies"), default=None)
    args = ap.parse_args()
    if args.only == "strategies":
        strategy_table(args)
        return
    print(f"jaxik solve benchmark: N={args.n}, float64, strict 1e-6 m / 1e-6 rad, MNI 60")
    print(f"machine: {platform.machine()} {platform.processor() or ''} cpus={os.cpu_count()}, "
          f"python {platform.python_version()}, jax {jax.__version__}, "
          f"backend {jax.default_backend()}")
    rows = []
    cfg = SolverConfig(**CFG)
    for name in args.robots.split(","):
        chain = jaxik.load_robot(name)
        q = chain.random_q(args.n, seed=args.seed)
        T = jnp.asarray(jaxik.fk(chain, q))
        q0 = jnp.asarray(np.broadcast_to(default_q0(chain), (args.n, chain.dof)))
        r, c, t = timed(lambda T_: solve(chain, T_, config=cfg), T, repeat=args.repeat)
        rows.append((name, "jaxik.solve", float(r.success.mean()), args.n / t,
                     float(r.iterations.mean()), c, t))
        t0 = time.perf_counter()
        rb = solve_batch(chain, T, config=cfg, chunk_size=2048, round_iters=10)
        tb1 = time.perf_counter() - t0
        t0 = time.perf_counter()
        rb = solve_batch(chain, T, config=cfg, chunk_size=2048, round_iters=10)
        tb = time.perf_counter() - t0
        rows.append((name, "jaxik.solve_batch", float(rb.success.mean()), args.n / tb,
                     float(rb.iterations.mean()), max(tb1 - tb, 0.0), tb))
        nf = naive_solver(chain)
        (qn, okn, itn), cn, tn = timed(nf, T, q0, repeat=max(1, args.repeat - 1))
        rows.append((name, "naive vmap+jacfwd+solve", float(okn.mean()), args.n / tn,
                     float(itn.mean()), cn, tn))
    hdr = f"{'robot':<15} {'solver':<24} {'success %':>9} {'solves/s':>10} {'mean it':>8} " \
          f"{'compile s':>9} {'run s':>7} {'speedup':>8}"
    print(hdr)
    print("-" * len(hdr))
    base = {r[0]: r[3] for r in rows if r[1].startswith("naive")}
    for r in rows:
        print(f"{r[0]:<15} {r[1]:<24} {100 * r[2]:>9.1f} {r[3]:>10,.0f} {r[4]:>8.1f} "
              f"{r[5]:>9.2f} {r[6]:>7.2f} {r[3] / base[r[0]]:>7.1f}x")
    if args.csv:
        import csv

        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["robot", "solver", "success", "solves_per_s", "mean_iterations",
                        "compile_s", "run_s"])
            w.writerows(rows)
    if args.only is None:
        strategy_table(args)


if __name__ == "__main__":
    main()
