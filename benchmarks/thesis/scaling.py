"""Scaling of jaxik.solve_batch with the number of targets N (issue 6, item 5).

    python benchmarks/thesis/scaling.py                  # N = 1e2, 1e3, 1e4, 1e5
    python benchmarks/thesis/scaling.py --quick          # N = 1e2, 1e3
    python benchmarks/thesis/scaling.py --max-n 10000 --modes plain --out /tmp/scaling

Robot: ``jaxik.load_robot("pr2_right_arm")``; targets: FK of ``chain.random_q((N,), seed)``
(reachable, in-limit); config ``jaxik.RECOMMENDED_CONFIG``; float64. Two modes:

* ``plain``: ``solve_batch(chain, T, config=RECOMMENDED_CONFIG)``, one start per target;
  the working set is ``chunk_size`` lanes (default 4096) refilled round by round, so device
  memory should not grow with N.
* ``seeds``: ``solve_batch(..., seeds=RECOMMENDED_SEEDS)``, the recommended multi-start
  strategy (a kd-tree seed bank; with ``kdtree:K:parallel`` K lanes per target).

Each (mode, N) runs in a fresh subprocess, so compiled code, allocator caches and peak-memory
counters of one point do not leak into the next. In the subprocess:

1. import jax/jaxik, build the targets;
2. *first call*: ``solve_batch`` on a warm-up set of N other targets (seed + 1), which
   compiles the working-set shapes (they depend on N, so the warm-up has the same N) and, for
   ``seeds``, loads or builds the seed bank;
3. ``gc.collect()`` and glibc ``malloc_trim(0)``, so that memory freed by the warm-up is given
   back to the OS; then ``rss_before`` = VmRSS;
4. *timed call* on the N targets, ``wall_s`` by ``time.perf_counter`` (solve_batch returns
   numpy arrays, so the device work is complete when it returns). The warm-up cannot always
   compile every shape: the working-set sizes the tail is compacted to depend on how many
   lanes are still running, i.e. on the targets. ``compiles`` counts the XLA compilations
   during the timed call and ``compile_s`` their trace + lower + compile seconds (from
   ``jax.monitoring``); ``run_s`` = ``wall_s`` - ``compile_s``. A thread samples VmRSS of
   /proc/self/status every 2 ms during the call: ``peak_delta_mb`` = max sampled VmRSS -
   ``rss_before``, the memory the solve itself needed on top of the already-compiled process.
   ``hwm_mb`` is VmHWM at the end (the process's lifetime peak, compile and warm-up included)
   and ``io_mb`` the size of the unavoidable O(N) host arrays (targets in, result out).

The claims checked: cost linear in N (``exponent``: least-squares slope of log ``run_s`` vs
log N over the points with N >= 1000; 1.0 is linear) and memory bounded (``peak_delta_mb``
flat in N apart from ``io_mb``). Progress goes to stderr; the table to stdout; CSV, markdown
and (with matplotlib) a PNG to ``--out`` (default ``benchmarks/thesis/out``).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:   # benchmarks/: benchkit, the shared helpers
    sys.path.insert(0, str(HERE.parent))

import benchkit  # noqa: E402

DEFAULT_OUT = HERE / "out"
ROBOT = "pr2_right_arm"
MODES = ("plain", "seeds")
COLUMNS = ("mode", "n", "wall_s", "compiles", "compile_s", "run_s", "solves_per_s",
           "solves_per_s_run", "us_per_solve", "success_pct",
           "mean_iters", "first_call_s", "rss_before_mb", "peak_delta_mb", "hwm_mb", "io_mb")


def log(msg: str) -> None:
    print(f"[scaling {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- worker (subprocess)
class _RssSampler:
    """Peak VmRSS while the ``with`` block runs, sampled every ``period`` seconds."""

    def __init__(self, period: float = 0.002):
        self.period = period
        self.peak = 0.0
        self._stop = threading.Event()

    def _loop(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, benchkit.rss_mib())
            self._stop.wait(self.period)

    def __enter__(self):
        self.peak = benchkit.rss_mib()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, benchkit.rss_mib())


def worker(mode: str, n: int, seed: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxik

    chain = jaxik.load_robot(ROBOT)
    kw = dict(config=jaxik.RECOMMENDED_CONFIG)
    if mode == "seeds":
        kw["seeds"] = jaxik.RECOMMENDED_SEEDS
    T = benchkit.random_targets(chain, n, seed)
    T_warm = benchkit.random_targets(chain, n, seed + 1)
    log(f"{mode} N={n}: first call (compiles)")
    t0 = time.perf_counter()
    jaxik.solve_batch(chain, T_warm, **kw)
    first = time.perf_counter() - t0
    del T_warm
    benchkit.release_host_memory()
    rss_before = benchkit.rss_mib()
    log(f"{mode} N={n}: first call {first:.1f} s; timed call")
    with _RssSampler() as mem:
        with benchkit.count_compiles() as compiles:
            t0 = time.perf_counter()
            r = jaxik.solve_batch(chain, T, **kw)
            wall = time.perf_counter() - t0
    run = max(wall - compiles.seconds, 1e-9)
    io_bytes = T.nbytes + sum(np.asarray(v).nbytes for v in r[:9])
    return dict(mode=mode, n=n, wall_s=wall, compiles=compiles.count,
                compile_s=compiles.seconds, run_s=run, solves_per_s=n / wall,
                solves_per_s_run=n / run, us_per_solve=1e6 * run / n,
                success_pct=100.0 * float(np.mean(r.success)),
                mean_iters=float(np.mean(r.iterations)), first_call_s=first,
                rss_before_mb=rss_before, peak_delta_mb=mem.peak - rss_before,
                hwm_mb=benchkit.peak_rss_mib(), io_mb=io_bytes / 2**20)


# ---------------------------------------------------------------------- driver
def run_point(mode: str, n: int, seed: int) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", mode, "--n", str(n),
           "--seed", str(seed)]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=None, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"worker {mode} N={n} failed with exit code {p.returncode}")
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def exponent(rows: list[dict], n_min: int = 1000) -> float:
    """Least-squares slope of log(run time) against log(N) over the rows with N >= n_min (all
    rows when fewer than two have N >= n_min, as with ``--quick``)."""
    pts = [(math.log(r["n"]), math.log(r["run_s"])) for r in rows if r["n"] >= n_min]
    if len(pts) < 2:
        pts = [(math.log(r["n"]), math.log(r["run_s"])) for r in rows]
    if len(pts) < 2:
        return float("nan")
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx


#: the printed and markdown table: (header, format spec, row key)
TABLE = [("mode", ""), ("N", "d", "n"), ("wall s", ".3f", "wall_s"), ("compiles", "d"),
         ("compile s", ".2f", "compile_s"), ("solves/s", ".0f", "solves_per_s"),
         ("run solves/s", ".0f", "solves_per_s_run"), ("us/solve", ".1f", "us_per_solve"),
         ("success %", ".2f", "success_pct"), ("mean it", ".2f", "mean_iters"),
         ("1st call s", ".1f", "first_call_s"), ("RSS before MiB", ".0f", "rss_before_mb"),
         ("peak delta MiB", ".1f", "peak_delta_mb"), ("VmHWM MiB", ".0f", "hwm_mb"),
         ("I/O MiB", ".1f", "io_mb")]


def write_outputs(rows, out: Path, info: dict) -> None:
    benchkit.write_csv(out / "scaling.csv", COLUMNS, rows)
    lines = [
        "# solve_batch scaling with the number of targets",
        "",
        f"Robot `{ROBOT}`, config `{info['config']}`, seeds mode `{info['seeds']}`, float64, "
        f"targets FK of `chain.random_q((N,), seed={info['seed']})`.",
        "",
        f"Machine at start: {info['machine_start']}.",
        f"Load at end: {info['load_end']}. The machine is shared: wall times carry the noise "
        "of the other jobs that ran at the same time.",
        "",
        benchkit.format_markdown(TABLE, rows),
    ]
    lines += ["", "Exponent of the run time (wall - compile) vs N (least-squares slope in "
              "log-log, N >= 1000; 1.0 = linear):", ""]
    for mode, e in info["exponents"].items():
        lines.append(f"- `{mode}`: {e:.3f}")
    lines += [
        "",
        "Columns: `wall s` the timed call (after a first call on N other targets), `compiles` / "
        "`compile s` the XLA compilations during the timed call (working-set shapes the first "
        "call did not need) and their trace + lower + compile time, `solves/s` = N / wall, "
        "`run solves/s` = N / (wall - compile s), `us/solve` = (wall - compile s) / N, "
        "`1st call s` the first call (compile + seed bank + run), "
        "`RSS before` VmRSS before the timed call (after `gc.collect()` + `malloc_trim(0)`), "
        "`peak delta` the largest VmRSS sampled every 2 ms during the timed call minus `RSS "
        "before`, `VmHWM` the process's lifetime peak, `I/O` the bytes of the target array and "
        "of the result arrays (O(N) by necessity). Each (mode, N) ran in a fresh subprocess.",
        "",
    ]
    (out / "scaling.md").write_text("\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log("matplotlib not importable: no PNG")
        return
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for mode in info["exponents"]:
        rs = [r for r in rows if r["mode"] == mode]
        ns = [r["n"] for r in rs]
        line, = ax1.loglog(ns, [r["wall_s"] for r in rs], "o-", label=f"{mode}: wall")
        ax1.loglog(ns, [r["run_s"] for r in rs], "x--", color=line.get_color(),
                   label=f"{mode}: wall - compile (slope {info['exponents'][mode]:.2f})")
        ref = rs[-1]
        ax1.loglog(ns, [ref["run_s"] * n / ref["n"] for n in ns], ":", color="gray")
        ax2.semilogx(ns, [r["peak_delta_mb"] for r in rs], "o-", label=f"{mode}: peak delta")
        ax2.semilogx(ns, [r["hwm_mb"] for r in rs], "s--", label=f"{mode}: VmHWM")
    ax1.plot([], [], ":", color="gray", label="linear reference")
    ax1.set_xlabel("N targets")
    ax1.set_ylabel("time of the timed call (s)")
    ax1.set_title(f"solve_batch, {ROBOT}")
    ax1.legend(fontsize=8)
    ax1.grid(True, which="both", alpha=0.3)
    ax2.set_xlabel("N targets")
    ax2.set_ylabel("MiB")
    ax2.set_title("memory (VmRSS during the call - before; VmHWM)")
    ax2.legend(fontsize=8)
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="N up to 1000")
    ap.add_argument("--max-n", type=int, default=100_000, help="largest N (powers of ten "
                    "from 100)")
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated: plain,seeds")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random targets")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    ap.add_argument("--worker", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print("RESULT " + json.dumps(worker(a.worker, a.n, a.seed)), flush=True)
        return 0
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    for m in modes:
        if m not in MODES:
            ap.error(f"--modes: unknown mode {m!r} (choose from {', '.join(MODES)})")
    max_n = min(a.max_n, 1000) if a.quick else a.max_n
    if max_n < 100:
        ap.error("--max-n must be at least 100")
    ns = [10 ** k for k in range(2, 12) if 10 ** k <= max_n]
    import jax

    import jaxik

    jax.config.update("jax_enable_x64", True)   # as in the workers, for the machine line

    info = dict(config=jaxik.RECOMMENDED_CONFIG, seeds=jaxik.RECOMMENDED_SEEDS, seed=a.seed,
                machine_start=benchkit.machine_line())
    print(info["machine_start"])
    print(f"robot {ROBOT}, config {info['config']}, seeds {info['seeds']}, float64, N {ns}")
    rows = []
    for mode in modes:
        for n in ns:
            r = run_point(mode, n, a.seed)
            rows.append(r)
            log(f"{mode} N={n}: {r['wall_s']:.3f} s ({r['compiles']} compiles, "
                f"{r['compile_s']:.2f} s), {r['solves_per_s']:.0f} solves/s, "
                f"{r['success_pct']:.2f} % solved, peak delta {r['peak_delta_mb']:.1f} MiB")
    info["exponents"] = {m: exponent([r for r in rows if r["mode"] == m]) for m in modes}
    info["load_end"] = " ".join(f"{x:.2f}" for x in benchkit.load_average())
    print(benchkit.format_table(TABLE, rows))
    for m, e in info["exponents"].items():
        print(f"exponent of run time (wall - compile) vs N ({m}, N >= 1000): {e:.3f}")
    write_outputs(rows, a.out, info)
    log(f"wrote {a.out / 'scaling.csv'}, {a.out / 'scaling.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
