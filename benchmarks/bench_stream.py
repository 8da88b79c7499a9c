"""Benchmark: a resumable stream of many targets (jaxik.stream.solve_stream) - time, rate and
peak memory.

    python benchmarks/bench_stream.py [--n 10000000] [--robot pa10] [--chunk 65536]
                                      [--dir /tmp/jaxik-bench-stream] [--keep]

The targets ``jaxik.fk(chain, chain.random_q(...))`` are written chunk by chunk into a
memory-mapped ``.npy`` (float64, (n, 4, 4); 128 bytes a target) without ever holding them
all, then ``solve_stream`` solves them into one parquet file (jaxik's default solver, float64)
with its progress line on stderr. Printed: the time to write the targets, the stream's wall time
and rate (compilation included: one compile per run), the peak resident memory of the process
(``ru_maxrss``) before and after the stream, and the sizes of both files. Then the output is
checked row group by row group (bounded memory): every target index exactly once, in order,
and the success share.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--robot", default="pa10")
    ap.add_argument("--chunk", type=int, default=65536)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dir", default="/tmp/jaxik-bench-stream")
    ap.add_argument("--keep", action="store_true", help="keep the target and result files")
    args = ap.parse_args()
    if args.n < 1 or args.chunk < 1:
        raise SystemExit("error: --n and --chunk must be positive")

    import jax
    import numpy as np
    import pyarrow.parquet as pq

    jax.config.update("jax_enable_x64", True)
    import jaxik
    from jaxik.stream import solve_stream

    os.makedirs(args.dir, exist_ok=True)
    src = os.path.join(args.dir, f"targets_{args.n}.npy")
    out = os.path.join(args.dir, f"result_{args.n}.parquet")
    chain = jaxik.load_robot(args.robot)
    print(f"bench_stream: robot {args.robot}, n {args.n:,}, chunk {args.chunk}, jax "
          f"{jax.__version__}, {os.cpu_count()} CPU cores, load {os.getloadavg()[0]:.2f}")
    t0 = time.perf_counter()
    T = np.lib.format.open_memmap(src, mode="w+", dtype=np.float64, shape=(args.n, 4, 4))
    step = 1 << 18
    for k, a in enumerate(range(0, args.n, step)):
        b = min(a + step, args.n)
        q = chain.random_q(b - a, seed=args.seed * 100003 + k)
        T[a:b] = np.asarray(jaxik.fk(chain, q))
    T.flush()
    del T
    t_write = time.perf_counter() - t0
    rss0 = rss_mb()
    print(f"targets written in {t_write:.1f} s ({os.path.getsize(src) / 1e6:,.0f} MB); peak RSS "
          f"so far {rss0:,.0f} MB", flush=True)
    t0 = time.perf_counter()
    s = solve_stream(chain, src, out, chunk_size=args.chunk, progress=True)
    dt = time.perf_counter() - t0
    rss1 = rss_mb()
    print(f"stream: {s['n']:,} targets in {dt:.1f} s ({s['n'] / dt:,.0f} solves/s, compilation "
          f"included), {s['chunks']} chunks, success {100 * s['solved'] / s['n']:.3f} %")
    print(f"peak RSS (ru_maxrss): {rss1:,.0f} MB after the stream ({rss0:,.0f} MB before); "
          f"result {os.path.getsize(out) / 1e6:,.0f} MB")
    pf = pq.ParquetFile(out)
    expect, solved = 0, 0
    for g in range(pf.metadata.num_row_groups):
        tab = pf.read_row_group(g, columns=["target", "success"])
        idx = tab.column(0).to_numpy()
        assert idx[0] == expect and np.all(np.diff(idx) == 1), "a target is missing or repeated"
        expect += idx.size
        solved += int(np.sum(tab.column(1).to_numpy(zero_copy_only=False)))
    assert expect == args.n and solved == s["solved"]
    print(f"checked: targets 0..{args.n - 1} each once, {solved:,} solved")
    if not args.keep:
        os.remove(src)
        os.remove(out)
        if not os.listdir(args.dir):
            shutil.rmtree(args.dir)


if __name__ == "__main__":
    main()
