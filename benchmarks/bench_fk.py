"""Forward kinematics and Jacobian throughput: jaxik vs a naive jax formulation.

For N random configurations of PA10 and Panda, in float64 and float32, prints microseconds per
configuration (after compilation; compile time separately) for
  * jaxik.fk and jaxik.fk_and_jacobian (geometric Jacobian), and
  * the naive baseline: jax.vmap of a function that builds each row's 4x4 DH matrix (eq. 2.1/2.2)
    and multiplies them one by one,
    and jax.jacfwd of it for the Jacobian (position rows from d p/dq, angular rows from
    vee(dR/dq R^T)).

    python benchmarks/bench_fk.py [--n 10000] [--repeat 20]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import benchkit
import jaxik
from jaxik import kinematics as kin
from jaxik import robots as robot_data


def naive_fk(chain):
    """The textbook formulation: for each row build its 4x4 DH matrix (thesis eq. 2.1 or 2.2)
    from (theta + q, alpha, a, d) and multiply the matrices one by one; vmap over the batch."""
    d = robot_data._data(chain.name)
    ka, kl = (np.pi / 180 if d["angle_unit"] == "deg" else 1.0), (1e-3 if d["length_unit"] == "mm" else 1.0)
    rows = [(r["theta"] * ka, r["alpha"] * ka, r["a"] * kl, r["d"] * kl, r.get("type", "revolute"))
            for r in d["rows"]]
    standard = d["convention"] == "standard"
    tool = np.asarray(chain.tools[0])

    def dh(th, al, a, dd):
        ct, st = jnp.cos(th), jnp.sin(th)
        ca, sa = np.cos(al), np.sin(al)
        z, o = jnp.zeros_like(ct), jnp.ones_like(ct)
        if standard:  # eq. 2.1
            m = [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                 [z, z + sa, z + ca, z + dd], [z, z, z, o]]
        else:  # eq. 2.2
            m = [[ct, -st, z, z + a], [st * ca, ct * ca, z - sa, -dd * sa + z],
                 [st * sa, ct * sa, z + ca, dd * ca + z], [z, z, z, o]]
        return jnp.stack([jnp.stack(r) for r in m])

    def one(q):
        T = jnp.eye(4, dtype=q.dtype)
        j = 0
        for th, al, a, dd, kind in rows:
            if kind == "revolute":
                th, j = th + q[j], j + 1
            elif kind == "prismatic":
                dd, j = dd + q[j], j + 1
            T = T @ dh(jnp.asarray(th, q.dtype), al, a, jnp.asarray(dd, q.dtype))
        return T @ jnp.asarray(tool, q.dtype)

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
    """``(first call s, best of repeat s)``: the first call compiles."""
    _, first, best = benchkit.first_and_best(fn, repeat)
    return first, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--robots", default="pa10,panda")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # so that float64 can be measured; float32 inputs stay float32
    print(f"N = {args.n}, best of {args.repeat}; {benchkit.machine_line()}")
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
