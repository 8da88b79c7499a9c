"""Benchmark: a resumable stream of many targets (jaxik.stream.solve_stream) - time, rate and
peak memory.

    python benchmarks/bench_stream.py [--n 10000000] [--robot pa10] [--chunk 65536]
                                      [--dir /tmp/jaxik-bench-stream] [--keep]

The targets ``jaxik.fk(chain, chain.random_q(...))`` are written chunk by chunk into a
memory-mapped ``.npy`` (float64, (n, 4, 4); 128 bytes a target) without ever holding them
all. Then a fresh subprocess runs ``solve_stream`` on them into one parquet file (jaxik's
default solver, float64) with its progress line on stderr, and reports its wall time, rate
(compilation included: one compile for the full chunks, one more for a last short chunk) and
peak resident memory (``VmHWM`` of that process: jax, the compiled programs and one chunk;
the writer's memory-mapped pages are not in it). Then the output is checked row group by row
group (bounded memory): every target index exactly once, in order, and the success share.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import benchkit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def child(src: str, out: str, robot: str, chunk: int) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxik
    from jaxik.stream import solve_stream

    t0 = time.perf_counter()
    s = solve_stream(jaxik.load_robot(robot), src, out, chunk_size=chunk, progress=True)
    s["seconds"] = time.perf_counter() - t0
    s["rss_mb"] = benchkit.peak_rss_mib()   # VmHWM: reset by exec, unlike ru_maxrss
    print(json.dumps(s))


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        ap = argparse.ArgumentParser()
        ap.add_argument("--child", nargs=2)
        ap.add_argument("--robot")
        ap.add_argument("--chunk", type=int)
        a = ap.parse_args()
        child(a.child[0], a.child[1], a.robot, a.chunk)
        return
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
    os.makedirs(args.dir, exist_ok=True)
    src = os.path.join(args.dir, f"targets_{args.n}.npy")
    out = os.path.join(args.dir, f"result_{args.n}.parquet")
    chain = jaxik.load_robot(args.robot)
    print(f"bench_stream: robot {args.robot}, n {args.n:,}, chunk {args.chunk}; "
          f"{benchkit.machine_line()}")
    t0 = time.perf_counter()
    T = np.lib.format.open_memmap(src, mode="w+", dtype=np.float64, shape=(args.n, 4, 4))
    step = 1 << 18
    for k, a in enumerate(range(0, args.n, step)):
        b = min(a + step, args.n)
        T[a:b] = benchkit.random_targets(chain, b - a, args.seed * 100003 + k)
    T.flush()
    del T
    t_write = time.perf_counter() - t0
    print(f"targets written in {t_write:.1f} s ({os.path.getsize(src) / 1e6:,.0f} MB)",
          flush=True)
    if os.path.exists(out):
        os.remove(out)
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, os.path.abspath(__file__), "--child", src, out, "--robot",
           args.robot, "--chunk", str(args.chunk)]
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True)
    if p.returncode:
        raise SystemExit(f"the stream failed (exit {p.returncode})")
    s = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("{")][-1])
    dt = s["seconds"]
    print(f"stream: {s['n']:,} targets in {dt:.1f} s ({s['n'] / dt:,.0f} solves/s, compilation "
          f"included), {s['chunks']} chunks, success {100 * s['solved'] / s['n']:.3f} %")
    print(f"peak RSS of the stream process (VmHWM): {s['rss_mb']:,.0f} MB; result "
          f"{os.path.getsize(out) / 1e6:,.0f} MB; load {benchkit.load1():.2f}")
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
