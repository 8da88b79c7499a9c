"""Forward kinematics and Jacobian throughput: jaxik vs a naive jax formulation.

For N random configurations of PA10 and Panda, in float64 and float32, prints microseconds per
configuration (after compilation; compile time separately) for
  * jaxik.fk and jaxik.fk_and_jacobian (geometric Jacobian), and
  * the naive baseline: jax.vmap of a function that multiplies 4x4 DH matrices one by one,
    and jax.jacfwd of it for the Jacobian (position rows from d p/dq, angular rows from
    vee(dR/dq R^T)).

    python benchmarks/bench_fk.py [--n 10000] [--repeat 20]
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxik
from jaxik import kinematics as kin


def naive_fk(chain):
    """vmap of a chain of 4x4 products: DH matrix per row built as a dense 4x4, then matmul."""
    pre, post = np.asarray(chain.pre), np.asarray(chain.post)
    tool, base = np.asarray(chain.tools[0]), np.asarray(chain.base)

    def one(q):
        dt = q.dtype
        T = jnp.asarray(base, dt)
        for i in range(chain.n_rows):
            c, s = jnp.cos(q[i]), jnp.sin(q[i])
            z, o = jnp.zeros_like(c), jnp.ones_like(c)
            Rz = jnp.stack([jnp.stack([c, -s, z, z]), jnp.stack([s, c, z, z]),
                            jnp.stack([z, z, o, z]), jnp.stack([z, z, z, o])])
            T = T @ jnp.asarray(pre[i], dt) @ Rz @ jnp.asarray(post[i], dt)
        return T @ jnp.asarray(tool, dt)

    return one


def naive_fk_jac(chain):
    one = naive_fk(chain)

    def f(q):
        T = one(q)
        dT = jax.jacfwd(one)(q)
        S = jnp.einsum("ijk,lj->ilk", dT[:3, :3], T[:3, :3])
        J = jnp.concatenate([dT[:3, 3], jnp.stack([S[2, 1], S[0, 2], S[1, 0]])], axis=0)
        return T, J

    return f


def timeit(fn, repeat):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    compile_s = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--robots", default="pa10,panda")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # so that float64 can be measured; float32 inputs stay float32
    print(f"jaxik {jaxik.__version__}, jax {jax.__version__}, {platform.processor() or platform.machine()}, "
          f"devices {jax.devices()}, N = {args.n}, best of {args.repeat}")
    hdr = (f"{'robot':<7} {'dtype':<8} {'what':<7} {'jaxik us/cfg':>13} {'naive us/cfg':>13} "
           f"{'speed-up':>9} {'jaxik compile s':>16} {'naive compile s':>16}")
    print(hdr)
    print("-" * len(hdr))
    for name in args.robots.split(","):
        chain = jaxik.load_robot(name)
        for dtype in (np.float64, np.float32):
            q = jnp.asarray(chain.random_q(args.n, seed=0).astype(dtype))
            nf = jax.jit(jax.vmap(naive_fk(chain)))
            nj = jax.jit(jax.vmap(naive_fk_jac(chain)))
            rows = [
                ("fk", lambda: kin._fk_core(chain, q, 0), lambda: nf(q)),
                ("fk+jac", lambda: kin._fk_jac_core(chain, q, 0), lambda: nj(q)),
            ]
            for what, mine, naive in rows:
                c1, t1 = timeit(mine, args.repeat)
                c2, t2 = timeit(naive, args.repeat)
                print(f"{name:<7} {np.dtype(dtype).name:<8} {what:<7} {t1 / args.n * 1e6:>13.3f} "
                      f"{t2 / args.n * 1e6:>13.3f} {t2 / t1:>8.1f}x {c1:>16.3f} {c2:>16.3f}")
            # sanity: both formulations agree
            err = float(jnp.max(jnp.abs(nf(q) - jaxik.fk(chain, q))))
            tol = 1e-9 if dtype == np.float64 else 1e-4
            assert err < tol, f"naive and jaxik FK disagree by {err}"


if __name__ == "__main__":
    main()
