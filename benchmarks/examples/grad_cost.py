"""Cost of the implicit-function backward pass against the forward solve.

    PYTHONPATH=. python benchmarks/examples/grad_cost.py [--robot puma] [--n 256]

Times (median of repeats, after ``block_until_ready``, compile excluded) a jitted
``jaxik.solve`` of ``n`` reachable random targets, the jitted forward + backward
(``jax.value_and_grad`` of a loss of ``q`` w.r.t. the targets), and the closed-form
derivative ``dq/dT`` of all targets (``jaxik.solvers.implicit.solution_jacobian``), with
their compile times.
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxik
from jaxik.solvers import implicit


def _timed(f, *args, repeats=7):
    out = jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="puma")
    ap.add_argument("--n", type=int, default=256)
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    chain = jaxik.load_robot(args.robot)
    T = jnp.asarray(jaxik.fk(chain, chain.random_q((args.n,), 0)))
    w = jnp.asarray(np.random.default_rng(1).normal(size=(args.n, chain.dof)))

    fwd = jax.jit(lambda TT: jaxik.solve(chain, TT).q)
    both = jax.jit(jax.value_and_grad(lambda TT: jnp.sum(jaxik.solve(chain, TT).q * w)))
    res = jaxik.solve(chain, T)
    rows = []
    for name, f, a in (("solve (forward)", fwd, (T,)), ("value_and_grad", both, (T,))):
        t0 = time.perf_counter()
        f.lower(*a).compile()
        c = time.perf_counter() - t0
        t, _ = _timed(f, *a)
        rows.append((name, c, t))
    D = jax.jit(lambda TT, q, ok: implicit.solution_jacobian(chain, res._replace(
        q=q, success=ok), TT)[0])
    t0 = time.perf_counter()
    D.lower(T, res.q, res.success).compile()
    c = time.perf_counter() - t0
    t, _ = _timed(D, T, res.q, res.success)
    rows.append(("solution_jacobian (dof x 6)", c, t))
    print(f"{args.robot}, N={args.n}, {np.mean(np.asarray(res.success)):.1%} solved; jax "
          f"{jax.__version__}, {platform.processor() or platform.machine()}, "
          f"{jax.devices()[0].platform}")
    print(f"{'program':30s} {'compile s':>10s} {'run ms':>10s}")
    for name, c, t in rows:
        print(f"{name:30s} {c:10.1f} {1e3 * t:10.2f}")
    print(f"backward pass (value_and_grad - forward): {1e3 * (rows[1][2] - rows[0][2]):.2f} ms "
          f"= {(rows[1][2] - rows[0][2]) / rows[0][2]:.1%} of the forward solve")


if __name__ == "__main__":
    main()
