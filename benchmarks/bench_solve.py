"""Benchmark: batched IK throughput of jaxik.solvers against a naive jax baseline.

Setting (issue 4): PA10 and PR2 right arm, N reachable random targets (FK of uniform random
in-limit configurations), thesis start configuration q0 = q_l + 0.3 (q_h - q_l),
DLS(ADF) + VJM(TM) + DiCaCo+AxInPr(ijk), MNI 60, strict tolerance (position <= 1e-6 m and
rotation <= 1e-6 rad), float64.

Baseline, same settings, in the same run: ``jax.vmap`` of a straightforward
``lax.while_loop`` DLS-ADF step built on ``jax.jacfwd`` of a 4x4-matmul forward kinematics
and ``jnp.linalg.solve``.

    python benchmarks/bench_solve.py [--n 10000] [--robots pa10,pr2_right_arm]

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
from jaxik.solvers import SolverConfig, solve, solve_batch  # noqa: E402
from jaxik.solvers.api import default_q0  # noqa: E402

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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--robots", default="pa10,pr2_right_arm")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", default=None, help="also write the table as CSV")
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
