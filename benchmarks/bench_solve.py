"""Benchmark: jaxik's default solver (``jaxik.solve`` / ``jaxik.solve_batch`` with no config and
no seeds) on fresh random targets, plus the older baseline and multi-start tables.

    python benchmarks/bench_solve.py --seed S           # defaults + latency + startup + float32
    python benchmarks/bench_solve.py --quick            # the same with n = 500 targets per robot
    python benchmarks/bench_solve.py --scaling [--scaling-max 1000000]   # ... and the scaling table
    python benchmarks/bench_solve.py --only defaults|latency|startup|float32|scaling|baseline|strategies
    python benchmarks/bench_solve.py --csv out/run      # also writes out/run_<table>.csv

Run from a checkout: the script puts its own checkout first on ``sys.path`` (and on the
``PYTHONPATH`` of the start-up subprocess), so an installed copy of jaxik is never measured.
The script enables float64 (``jax_enable_x64``) for itself; jaxik never changes it.

Targets. Every table draws reachable targets ``jaxik.fk(chain, chain.random_q((n,), seed))``
(float64, uniform random in-limit configurations) from ``--seed`` (default 0). Tolerances and
settings are tuned on seeds that were used before, so an acceptance run must pass a seed that
was never used for tuning (and say which). Where a table makes a "cold" first call, it is on a
different target set of the same size drawn with ``seed + 1000``, so the timed call solves
targets that nothing has seen.

Re-check. Every claimed success is re-judged by :func:`benchkit.recheck` (the benchmarks'
shared helpers, ``benchmarks/benchkit.py``): float64 forward kinematics of the returned ``q``
with jaxik's FK, jaxik's geodesic criterion (position distance and rotation
angle of ``R_a R_d^T``) at 1e-6 m and 1e-6 rad unless a table says otherwise, and every limited
joint within its limits. ``verified %`` is the share of all targets that are claimed *and*
pass the re-check; ``false`` counts claims that fail it (it should be 0).

Tables (default: defaults, latency, startup and float32; scaling only with ``--scaling``):

* ``defaults`` (``--robots``, default puma, pa10, pr2_right_arm, exo, panda, ur5, iiwa14;
  ``--n`` targets each, 10000, ``--quick`` 500): ``solve_batch(chain, T)`` with jaxik's
  defaults (``jaxik.DEFAULT_CONFIG``, Levenberg-Marquardt at 1e-6 m / 1e-6 rad, with
  ``jaxik.DEFAULT_SEEDS``). 'cold s' is the wall time of the first call of the robot (on the
  seed + 1000 set; compilation included); 'solves/s' is n over the wall time of the next call,
  on the fresh targets (after ``block_until_ready``). 'mean it' and 'mean trials' are the means
  of ``IKResult.iterations`` (summed over a target's trials) and ``IKResult.n_trials``. 'load'
  is the 1-minute load average (``os.getloadavg``) right after the row was measured.
* ``latency`` (``--latency-robots``, default puma, pa10, pr2_right_arm): one target per call,
  ``jaxik.solve(chain, T[i])`` then ``jax.block_until_ready``, wall time per call;
  ``--latency-warmup`` (20) warm-up calls on seed + 1000 targets (the first one's time, which
  compiles, is 'cold s'), then ``--latency-calls`` (300) timed calls on fresh targets: median,
  p90, p99 and max ms, success % and verified % of the timed calls.
* ``startup``: a fresh ``python -c`` subprocess with an empty temporary ``JAXIK_CACHE``
  directory, ``JAX_COMPILATION_CACHE_DIR`` removed from its environment and
  ``JAX_ENABLE_COMPILATION_CACHE=false``, solving ``--startup-n`` (1000) PA10 targets the way a
  user with a file of target poses would: it imports jax, enables x64, imports jaxik, loads the
  robot and the targets (an ``.npy`` file the parent wrote: ``jaxik.fk`` of random
  configurations, seed ``--seed``) and runs ``jaxik.solve_batch(chain, T)``, then prints a line
  as soon as the answers are in hand. 'to answers s' is the parent's ``time.perf_counter``
  from starting the process to that line (interpreter start-up, import, compilation and the
  solve included): the start-up a user waits for. After that line the child re-checks every
  answer by FK (its 'success %', 'verified %', 'false') and exits; 'process s' is the whole
  subprocess, that check and interpreter exit included. The child's own split from its first
  statement: 'import s' (jax + jaxik), 'load s' (robot and targets), 'solve s' (the first
  solve_batch, compilation included).
* ``float32`` (``--float32-robots``, default puma, pa10, pr2_right_arm): the same targets as
  the float64 run (reused from the defaults table of the same invocation when it ran, else
  measured here the same way), cast with ``T.astype(np.float32)`` (cold call on the seed + 1000
  set cast likewise), solved with the defaults, which then work in float32 at
  ``jaxik.solvers.lm.FLOAT32_TOLERANCES``. Columns: float64 and float32 warm solves/s and their
  ratio, success % of both, and the float32 answers re-checked by float64 FK against the
  float32 targets (cast back to float64) at the float32 tolerances ('ver f32tol %', 'false';
  'range only' counts the false claims whose pose passes but whose float32 joint values lie
  outside the float64 limits, by at most 'max out rad') and at 1e-6 m / 1e-6 rad ('meets
  1e-6 %'): what a float32 caller gets.
* ``scaling`` (``--scaling`` or ``--only scaling``; ``--scaling-robot`` pa10): n = 1e3, 1e4,
  1e5, ... up to ``--scaling-max`` (default 1e5; 1e4 with ``--quick``; 1e6 to go further):
  cold call on a seed + 1000 set of size n, then the timed ``solve_batch`` on fresh targets:
  warm solves/s, success %, verified %, the process's peak RSS (``VmHWM``, else
  ``ru_maxrss``: monotone over the whole run, so run ``--only scaling`` for a clean figure) and
  its current RSS (``VmRSS``, nan where there is no ``/proc``) after each size.
* ``baseline`` (``--only baseline``; ``--baseline-robots`` pa10, pr2_right_arm): the thesis
  setting DLS(ADF) + VJM(TM) + DiCaCo+AxInPr(ijk), MNI 60, strict tolerance (1e-6 m / 1e-6
  rad), start q0 = q_l + 0.3 (q_h - q_l), through ``jaxik.solve`` and ``jaxik.solve_batch``,
  against a naive ``jax.vmap`` of a ``lax.while_loop`` DLS-ADF step built on ``jax.jacfwd``
  of a 4x4-matmul FK and ``jnp.linalg.solve``; compile and run time separately (run time best
  of ``--repeat``).
* ``strategies`` (``--only strategies``; ``--strategy-robots`` puma, pa10, pr2_right_arm,
  exo): multi-start settings ``--strategies`` (``CONFIG@SEEDS`` items separated by ``;``;
  default: the recommended cascade, then the thesis's Test 10 setting with kd-tree and parallel
  trials), each at the thesis criterion (10 mm per coordinate / 1 degree per axis) and at the
  strict one, every success re-checked.

Each table is printed as aligned text; ``--csv PREFIX`` also writes ``PREFIX_<table>.csv``.
The header states jax's backend and the machine line of :func:`benchkit.machine_line` (CPU
model, cores, load average at the start, python / jax / numpy / jaxik versions, x64).
All timings are wall clock on whatever threads XLA's CPU backend takes; on a shared machine
read them together with the 'load' column.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# benchkit (the benchmarks' shared helpers) and the checkout this script lives in, not
# whatever copy of jaxik is installed
_REPO = Path(__file__).resolve().parents[1]
_HERE = _REPO / "benchmarks"
for _path in (_HERE, _REPO):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # a benchmark script may choose the precision
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import benchkit  # noqa: E402
import jaxik  # noqa: E402
from benchkit import (first_and_best, format_table, load1, peak_rss_mib, random_targets,  # noqa: E402
                      recheck, rss_mib, timed_call, write_csv)
from jaxik import solve, solve_batch  # noqa: E402
from jaxik.solvers import SolverConfig  # noqa: E402
from jaxik.solvers.inputs import default_q0  # noqa: E402
from jaxik.solvers.lm import FLOAT32_TOLERANCES  # noqa: E402

CFG = dict(method="dls", damping="adaptive", joint_limits="vjm_trig", metric="DiCaCo+AxInPr(ijk)",
           criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6, max_iters=60, damping_factor=0.4,
           damping_gain=2.0)

DEFAULT_ROBOTS = "puma,pa10,pr2_right_arm,exo,panda,ur5,iiwa14"
SHORT_ROBOTS = "puma,pa10,pr2_right_arm"
STRICT = benchkit.STRICT       # metres, radians: 1e-6, 1e-6
COLD_OFFSET = 1000             # the cold call's targets: seed + COLD_OFFSET
TABLES = ("defaults", "latency", "startup", "float32", "scaling", "baseline", "strategies")
DEFAULT_TABLES = ("defaults", "latency", "startup", "float32")


# ---------------------------------------------------------------------- helpers
def latency_stats(times_s) -> dict:
    """Median, p90, p99 and max (milliseconds) of per-call wall times given in seconds
    (linear-interpolation percentiles, ``numpy.percentile``'s default)."""
    ms = 1e3 * np.asarray(times_s, np.float64)
    if ms.size == 0:
        raise ValueError("times_s: no timings")
    p50, p90, p99 = np.percentile(ms, [50, 90, 99])
    return dict(median_ms=float(p50), p90_ms=float(p90), p99_ms=float(p99),
                max_ms=float(ms.max()))


def scaling_sizes(max_n: int) -> list:
    """1e3, 1e4, ... up to ``max_n`` (at least 1000)."""
    if max_n < 1000:
        raise ValueError(f"scaling_max must be at least 1000, got {max_n}")
    out, n = [], 1000
    while n <= max_n:
        out.append(n)
        n *= 10
    return out


def csv_path(prefix: str, table: str) -> str:
    """``PREFIX_<table>.csv`` (a trailing ``.csv`` on the prefix is dropped)."""
    base = prefix[:-4] if prefix.endswith(".csv") else prefix
    return f"{base}_{table}.csv"


def emit(args, table: str, title: str, columns, csv_names, rows, csv_rows=None):
    """Print the table (title, then aligned text) and, with ``--csv``, write it (``csv_rows``
    where the CSV's rows differ from the printed ones)."""
    print(f"\n{title}")
    print(format_table(columns, rows), flush=True)
    if args.csv:
        path = write_csv(csv_path(args.csv, table), csv_names, rows if csv_rows is None
                         else csv_rows)
        print(f"(written {path})", flush=True)


def robot_list(text: str) -> list:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ValueError(f"robot list is empty: {text!r}")
    return names


# ---------------------------------------------------------------------- defaults table
def run_defaults(chain, n: int, seed: int, dtype=np.float64) -> dict:
    """Cold call (seed + 1000 targets), then the timed call on the ``seed`` targets, both with
    jaxik's defaults, targets cast to ``dtype``. Returns the float64 targets ``T``, the result
    and both times."""
    T = random_targets(chain, n, seed)
    Tc = random_targets(chain, n, seed + COLD_OFFSET)
    _, cold = timed_call(lambda: solve_batch(chain, Tc.astype(dtype)))
    Tin = T.astype(dtype)
    r, warm = timed_call(lambda: solve_batch(chain, Tin))
    return dict(T=T, T_in=Tin, r=r, cold_s=cold, warm_s=warm, n=n)


def defaults_table(args, cache: dict):
    rows = []
    print(f"\ndefaults: jaxik.solve_batch(chain, T) with no config (DEFAULT_CONFIG, "
          f"seeds={jaxik.DEFAULT_SEEDS!r}), n={args.n} fresh float64 targets per robot "
          f"(seed {args.seed}); verified = claimed and re-checked by float64 FK at 1e-6 m / "
          f"1e-6 rad geodesic with limited joints in range", flush=True)
    for name in robot_list(args.robots):
        chain = jaxik.load_robot(name)
        m = run_defaults(chain, args.n, args.seed)
        cache[name] = m
        r = m["r"]
        v = recheck(chain, r.q, m["T"], r.success)
        rows.append((name, chain.dof, args.n, 100 * v["claimed"].mean(),
                     100 * v["verified"].mean(), v["false"], args.n / m["warm_s"], m["cold_s"],
                     float(np.mean(r.iterations)), float(np.mean(r.n_trials)), load1()))
        print(f"  {name}: done ({m['cold_s']:.1f} s cold, {m['warm_s']:.2f} s warm)", flush=True)
    cols = [("robot", ""), ("dof", "d"), ("n", "d"), ("success %", ".2f"),
            ("verified %", ".2f"), ("false", "d"), ("solves/s", ",.0f"), ("cold s", ".2f"),
            ("mean it", ".1f"), ("mean trials", ".2f"), ("load", ".2f")]
    emit(args, "defaults", "defaults table", cols,
         ["robot", "dof", "n", "success_pct", "verified_pct", "false_claims",
          "warm_solves_per_s", "cold_first_call_s", "mean_iterations", "mean_n_trials",
          "load1"], rows)
    return rows


# ---------------------------------------------------------------------- latency table
def latency_table(args):
    rows = []
    nw, nc = args.latency_warmup, args.latency_calls
    if nw < 1 or nc < 1:
        raise ValueError(f"latency_warmup and latency_calls must be >= 1, got {nw}, {nc}")
    print(f"\nlatency: jaxik.solve(chain, T[i]) one target per call, defaults, float64; "
          f"{nw} warm-up calls (seed {args.seed + COLD_OFFSET}), then {nc} timed calls on "
          f"fresh targets (seed {args.seed}), wall time per call after block_until_ready",
          flush=True)
    for name in robot_list(args.latency_robots):
        chain = jaxik.load_robot(name)
        Tw = random_targets(chain, nw, args.seed + COLD_OFFSET)
        T = random_targets(chain, nc, args.seed)
        cold = np.nan
        for i in range(nw):
            _, t = timed_call(lambda: solve(chain, Tw[i]))
            if i == 0:
                cold = t
        times, qs, oks = [], [], []
        for i in range(nc):
            r, t = timed_call(lambda: solve(chain, T[i]))
            times.append(t)
            qs.append(np.asarray(r.q))
            oks.append(bool(np.asarray(r.success)))
        v = recheck(chain, np.stack(qs), T, np.asarray(oks))
        s = latency_stats(times)
        rows.append((name, nc, s["median_ms"], s["p90_ms"], s["p99_ms"], s["max_ms"], cold,
                     100 * v["claimed"].mean(), 100 * v["verified"].mean(), v["false"],
                     load1()))
    cols = [("robot", ""), ("calls", "d"), ("median ms", ".3f"), ("p90 ms", ".3f"),
            ("p99 ms", ".3f"), ("max ms", ".3f"), ("cold s", ".2f"), ("success %", ".2f"),
            ("verified %", ".2f"), ("false", "d"), ("load", ".2f")]
    emit(args, "latency", "latency table", cols,
         ["robot", "calls", "median_ms", "p90_ms", "p99_ms", "max_ms", "cold_first_call_s",
          "success_pct", "verified_pct", "false_claims", "load1"], rows)
    return rows


# ---------------------------------------------------------------------- startup table
STARTUP_CHILD = r"""
import time
t0 = time.perf_counter()
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxik
t1 = time.perf_counter()
chain = jaxik.load_robot("pa10")
T = np.load(sys.argv[1])
t2 = time.perf_counter()
r = jaxik.solve_batch(chain, T)
jax.block_until_ready(r)
t3 = time.perf_counter()
print("ANSWERS", flush=True)
sys.path.insert(0, sys.argv[2])
from benchkit import recheck
v = recheck(chain, r.q, T, r.success)
print(json.dumps(dict(import_s=t1 - t0, load_s=t2 - t1, solve_s=t3 - t2,
                      success_pct=100 * float(v["claimed"].mean()),
                      verified_pct=100 * float(v["verified"].mean()), false=v["false"],
                      jaxik_file=jaxik.__file__)))
"""


def startup_env(cache_dir: str, base=None) -> dict:
    """The start-up child's environment: ``base`` (default ``os.environ``) with
    ``JAXIK_CACHE=cache_dir``, ``JAX_ENABLE_COMPILATION_CACHE=false``, no
    ``JAX_COMPILATION_CACHE_DIR``, and this checkout first on ``PYTHONPATH``."""
    env = dict(os.environ if base is None else base)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    env["JAXIK_CACHE"] = str(cache_dir)
    old = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = str(_REPO) + (os.pathsep + old if old else "")
    return env


def run_startup(n: int, seed: int, timeout: float = 600.0) -> dict:
    """One fresh-process run (see the module docstring); returns the child's split plus
    ``answers_s`` (process start to the answers) and ``wall_s`` (the whole process)."""
    chain = jaxik.load_robot("pa10")
    T = random_targets(chain, n, seed)
    with tempfile.TemporaryDirectory(prefix="jaxik_startup_") as tmp:
        env = startup_env(tmp)
        path = str(Path(tmp) / "targets.npy")
        np.save(path, T)
        answers = None
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-c", STARTUP_CHILD, path, str(_HERE)], env=env,
                             cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = []
        try:
            for line in p.stdout:
                if line.strip() == "ANSWERS" and answers is None:
                    answers = time.perf_counter() - t0
                lines.append(line)
            err = p.stderr.read()
            p.wait(timeout=timeout)
        finally:
            if p.poll() is None:
                p.kill()
        wall = time.perf_counter() - t0
    if p.returncode != 0 or answers is None:
        raise RuntimeError(f"start-up subprocess failed (rc {p.returncode}):\n{err[-3000:]}")
    out = json.loads(lines[-1])
    out["answers_s"] = answers
    out["wall_s"] = wall
    return out


def startup_table(args):
    print(f"\nstartup: fresh 'python -c' process, empty JAXIK_CACHE, no persistent "
          f"compilation cache; imports jax + jaxik, loads {args.startup_n} PA10 targets (seed "
          f"{args.seed}) from an .npy file, one jaxik.solve_batch(chain, T) with the "
          f"defaults", flush=True)
    s = run_startup(args.startup_n, args.seed)
    if Path(s["jaxik_file"]).resolve().parents[1] != _REPO:
        print(f"warning: the child imported {s['jaxik_file']}, not this checkout", flush=True)
    rows = [("pa10", args.startup_n, s["answers_s"], s["wall_s"], s["import_s"], s["load_s"],
             s["solve_s"], s["success_pct"], s["verified_pct"], s["false"], load1())]
    cols = [("robot", ""), ("n", "d"), ("to answers s", ".2f"), ("process s", ".2f"),
            ("import s", ".2f"), ("load s", ".2f"), ("solve s", ".2f"), ("success %", ".2f"),
            ("verified %", ".2f"), ("false", "d"), ("load", ".2f")]
    emit(args, "startup", "startup table ('to answers': process start to the solved answers, "
         "interpreter start-up included; 'process': the whole subprocess, the FK re-check and "
         "exit included)", cols,
         ["robot", "n", "answers_s", "wall_s", "import_s", "load_s", "solve_s", "success_pct",
          "verified_pct", "false_claims", "load1"], rows)
    return rows


# ---------------------------------------------------------------------- float32 table
def float32_table(args, cache: dict):
    p32, r32 = FLOAT32_TOLERANCES
    print(f"\nfloat32: the same targets as float64, T.astype(np.float32), defaults (float32 "
          f"tolerances {p32:g} m / {r32:g} rad); n={args.n} per robot (seed {args.seed}); the "
          f"float32 answers re-checked by float64 FK against the float32 targets at the "
          f"float32 tolerances and at 1e-6 m / 1e-6 rad", flush=True)
    rows = []
    for name in robot_list(args.float32_robots):
        chain = jaxik.load_robot(name)
        m64 = cache.get(name)
        if m64 is None or m64["n"] != args.n:
            m64 = run_defaults(chain, args.n, args.seed)
            cache[name] = m64
        m32 = run_defaults(chain, args.n, args.seed, np.float32)
        T32 = m32["T_in"].astype(np.float64)
        r = m32["r"]
        if np.asarray(r.q).dtype != np.float32:
            print(f"warning: {name}: float32 targets gave {np.asarray(r.q).dtype} answers",
                  flush=True)
        v_tol = recheck(chain, r.q, T32, r.success, p32, r32)
        v_strict = recheck(chain, r.q, T32, r.success)
        s64 = 100 * np.asarray(m64["r"].success, bool).mean()
        rate64, rate32 = args.n / m64["warm_s"], args.n / m32["warm_s"]
        rows.append((name, args.n, rate64, rate32, rate32 / rate64, m32["cold_s"], s64,
                     100 * v_tol["claimed"].mean(), 100 * v_tol["verified"].mean(),
                     v_tol["false"], v_tol["false_range"], v_tol["range_excess"],
                     100 * v_strict["verified"].mean(),
                     100 * v_strict["passes"].mean(), load1()))
    cols = [("robot", ""), ("n", "d"), ("f64/s", ",.0f"), ("f32/s", ",.0f"),
            ("f32/f64", ".2f"), ("f32 cold s", ".2f"), ("f64 succ %", ".2f"),
            ("f32 succ %", ".2f"), ("ver f32tol %", ".2f"), ("false", "d"),
            ("range only", "d"), ("max out rad", ".1e"), ("meets 1e-6 %", ".2f"),
            ("any 1e-6 %", ".2f"), ("load", ".2f")]
    emit(args, "float32", "float32 table ('false': claims failing the float64 re-check at the "
         "float32 tolerances, 'range only' of them with the pose within tolerance but a limited "
         "joint outside its float64 limits, by at most 'max out rad'; 'meets 1e-6 %': claimed "
         "and within 1e-6 m / 1e-6 rad in float64, 'any 1e-6 %': whether claimed or not)", cols,
         ["robot", "n", "f64_solves_per_s", "f32_solves_per_s", "f32_over_f64",
          "f32_cold_first_call_s", "f64_success_pct", "f32_success_pct",
          "f32_verified_at_f32_tol_pct", "f32_false_claims_at_f32_tol",
          "f32_false_claims_range_only", "f32_max_claimed_limit_excess",
          "f32_claimed_and_meets_1e-6_pct", "f32_meets_1e-6_pct", "load1"], rows)
    return rows


# ---------------------------------------------------------------------- scaling table
def scaling_table(args):
    max_n = args.scaling_max if args.scaling_max is not None else (10000 if args.quick
                                                                     else 100000)
    name = args.scaling_robot
    chain = jaxik.load_robot(name)
    print(f"\nscaling: {name}, jaxik.solve_batch(chain, T) with the defaults, float64, "
          f"n = {', '.join(f'{n:g}' for n in scaling_sizes(max_n))} (seed {args.seed}; cold "
          f"call on a seed+{COLD_OFFSET} set of the same size first)", flush=True)
    rows = []
    for n in scaling_sizes(max_n):
        m = run_defaults(chain, n, args.seed)
        v = recheck(chain, m["r"].q, m["T"], m["r"].success)
        rows.append((name, n, n / m["warm_s"], m["warm_s"], m["cold_s"],
                     100 * v["claimed"].mean(), 100 * v["verified"].mean(), v["false"],
                     peak_rss_mib(), rss_mib(), load1()))
        del m, v
        print(f"  n={n}: done", flush=True)
    cols = [("robot", ""), ("n", ",d"), ("solves/s", ",.0f"), ("warm s", ".2f"),
            ("cold s", ".2f"), ("success %", ".2f"), ("verified %", ".2f"), ("false", "d"),
            ("peak RSS MiB", ",.0f"), ("RSS MiB", ",.0f"), ("load", ".2f")]
    emit(args, "scaling", "scaling table (peak RSS: the whole process so far)", cols,
         ["robot", "n", "warm_solves_per_s", "warm_s", "cold_first_call_s", "success_pct",
          "verified_pct", "false_claims", "peak_rss_mib", "rss_mib", "load1"], rows)
    return rows


# ---------------------------------------------------------------------- baseline + strategies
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
    """``(result, compile_s, run_s)``: ``run_s`` the best of ``repeat`` calls after a first
    one, ``compile_s`` the first call's extra time (:func:`benchkit.first_and_best`)."""
    out, first, best = first_and_best(lambda: fn(*args), repeat)
    return out, max(first - best, 0.0), best


def default_strategies():
    thesis = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"
    return [f"{jaxik.RECOMMENDED_CONFIG}@{jaxik.RECOMMENDED_SEEDS}",
            f"{jaxik.RECOMMENDED_CONFIG}@single",
            f"{thesis}@kdtree:10:parallel", f"{thesis}@parallel:8"]


#: the strategies table's criteria, as :func:`benchkit.recheck` arguments (the full pose and
#: every limited joint in range): the thesis's 10 mm per coordinate and 1 degree per axis, and
#: the strict 1e-6 m / 1e-6 rad geodesic one
CRITERIA = {"THESIS": dict(pos_tol=0.01, rot_tol=np.radians(1.0), criterion="thesis"),
            "STRICT": dict(pos_tol=STRICT[0], rot_tol=STRICT[1], criterion="geodesic")}


def strategy_table(args):
    items = [t.strip() for t in (args.strategies or "").split(";") if t.strip()] \
        or default_strategies()
    print(f"\nmulti-start strategies: N={args.n} targets per robot, float64; thesis = 10 mm "
          f"per coordinate and 1 deg per axis, strict = 1e-6 m and 1e-6 rad (geodesic); "
          f"solves/s from the second call (the first compiles; its extra time is 'compile s')",
          flush=True)
    rows = []
    for name in robot_list(args.strategy_robots):
        chain = jaxik.load_robot(name)
        T = random_targets(chain, args.n, args.seed)
        for item in items:
            cfg, _, seeds = item.partition("@")
            seeds = seeds or None
            res = {}
            for crit in ("THESIS", "STRICT"):
                key = f"{cfg}-{crit}"
                r, t1, t = first_and_best(lambda: solve_batch(chain, T, config=key,
                                                              seeds=seeds))
                v = recheck(chain, r.q, T, r.success, **CRITERIA[crit])
                if v["false"]:
                    raise AssertionError(f"{name} {item} {crit}: {v['false']} reported "
                                         f"successes fail the re-check")
                res[crit] = (100 * v["claimed"].mean(), args.n / t,
                             float(np.mean(r.iterations)), max(t1 - t, 0.0))
            rows.append((name, cfg, seeds or "single", res["THESIS"][0], res["STRICT"][0],
                         res["THESIS"][1], res["STRICT"][1], res["STRICT"][2],
                         res["THESIS"][3] + res["STRICT"][3]))
            print(f"  {name} {item}: done", flush=True)
    cols = [("robot", ""), ("config", ""), ("seeds", ""), ("thesis %", ".2f"),
            ("strict %", ".2f"), ("thesis/s", ",.0f"), ("strict/s", ",.0f"), ("mean it", ".1f"),
            ("compile s", ".1f")]
    emit(args, "strategies", "strategies table ('mean it': strict criterion)", cols,
         ["robot", "config", "seeds", "thesis_pct", "strict_pct", "thesis_solves_per_s",
          "strict_solves_per_s", "strict_mean_iterations", "compile_s"], rows)
    return rows


def baseline_table(args):
    print(f"\nbaseline: N={args.n}, float64, strict 1e-6 m / 1e-6 rad, MNI 60, thesis setting "
          f"DLS(ADF)-VJM(TM)-DiCaCo+AxInPr(ijk) against a naive vmap + jacfwd + solve",
          flush=True)
    rows = []
    cfg = SolverConfig(**CFG)
    for name in robot_list(args.baseline_robots):
        chain = jaxik.load_robot(name)
        T = jnp.asarray(random_targets(chain, args.n, args.seed))
        q0 = jnp.asarray(np.broadcast_to(default_q0(chain), (args.n, chain.dof)))
        r, c, t = timed(lambda T_: solve(chain, T_, config=cfg), T, repeat=args.repeat)
        rows.append((name, "jaxik.solve", float(r.success.mean()), args.n / t,
                     float(r.iterations.mean()), c, t))
        rb, c, tb = timed(lambda: solve_batch(chain, T, config=cfg, chunk_size=2048,
                                              round_iters=10), repeat=1)
        rows.append((name, "jaxik.solve_batch", float(rb.success.mean()), args.n / tb,
                     float(rb.iterations.mean()), c, tb))
        nf = naive_solver(chain)
        (qn, okn, itn), cn, tn = timed(nf, T, q0, repeat=max(1, args.repeat - 1))
        rows.append((name, "naive vmap+jacfwd+solve", float(okn.mean()), args.n / tn,
                     float(itn.mean()), cn, tn))
        print(f"  {name}: done", flush=True)
    base = {r[0]: r[3] for r in rows if r[1].startswith("naive")}
    shown = [(r[0], r[1], 100 * r[2], r[3], r[4], r[5], r[6], r[3] / base[r[0]]) for r in rows]
    cols = [("robot", ""), ("solver", ""), ("success %", ".1f"), ("solves/s", ",.0f"),
            ("mean it", ".1f"), ("compile s", ".2f"), ("run s", ".2f"),
            ("speedup", lambda v: f"{v:.1f}x")]
    emit(args, "baseline", "baseline table (speedup: solves/s over the naive solver's)", cols,
         ["robot", "solver", "success", "solves_per_s", "mean_iterations", "compile_s",
          "run_s"], shown, csv_rows=rows)
    return rows


# ---------------------------------------------------------------------- command line
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None,
                    help="targets per robot (default 10000; 500 with --quick)")
    ap.add_argument("--quick", action="store_true",
                    help="n = 500 and scaling only to 1e4: a check that everything runs")
    ap.add_argument("--seed", type=int, default=0,
                    help="target seed (default 0); an acceptance run must use a seed that was "
                         "never used for tuning; the cold calls use seed + 1000")
    ap.add_argument("--robots", default=DEFAULT_ROBOTS, help="defaults table robots")
    ap.add_argument("--latency-robots", default=SHORT_ROBOTS)
    ap.add_argument("--latency-warmup", type=int, default=20)
    ap.add_argument("--latency-calls", type=int, default=300)
    ap.add_argument("--startup-n", type=int, default=1000)
    ap.add_argument("--float32-robots", default=SHORT_ROBOTS)
    ap.add_argument("--scaling", action="store_true", help="also run the scaling table")
    ap.add_argument("--scaling-max", type=int, default=None,
                    help="largest n of the scaling table (default 1e5; 1e4 with --quick)")
    ap.add_argument("--scaling-robot", default="pa10")
    ap.add_argument("--baseline-robots", default="pa10,pr2_right_arm")
    ap.add_argument("--repeat", type=int, default=2, help="baseline table: best of REPEAT runs")
    ap.add_argument("--strategies", default=None,
                    help="CONFIG@SEEDS items separated by ';' (default: recommended + thesis)")
    ap.add_argument("--strategy-robots", default="puma,pa10,pr2_right_arm,exo")
    ap.add_argument("--only", choices=TABLES, default=None, help="run one table")
    ap.add_argument("--csv", default=None, metavar="PREFIX",
                    help="also write each table as PREFIX_<table>.csv")
    args = ap.parse_args(argv)
    if args.n is None:
        args.n = 500 if args.quick else 10000
    if args.n < 1:
        ap.error(f"--n must be >= 1, got {args.n}")
    if args.scaling_max is not None and args.scaling_max < 1000:
        ap.error(f"--scaling-max must be >= 1000, got {args.scaling_max}")
    return args


def selected_tables(args) -> tuple:
    """The tables to run, in order: ``--only`` alone, else the default four (plus scaling
    with ``--scaling``)."""
    if args.only is not None:
        return (args.only,)
    return DEFAULT_TABLES + (("scaling",) if args.scaling else ())


def header(args) -> str:
    return (f"jaxik solve benchmark: jaxik from {Path(jaxik.__file__).parent}, backend "
            f"{jax.default_backend()}; seed {args.seed}, n {args.n}; "
            f"{benchkit.machine_line()}")


#: the table runners by name: ``runner(args, cache)``
RUNNERS = {"defaults": defaults_table, "latency": lambda args, cache: latency_table(args),
           "startup": lambda args, cache: startup_table(args), "float32": float32_table,
           "scaling": lambda args, cache: scaling_table(args),
           "baseline": lambda args, cache: baseline_table(args),
           "strategies": lambda args, cache: strategy_table(args)}


def main(argv=None):
    args = parse_args(argv)
    print(header(args), flush=True)
    cache = {}
    for table in selected_tables(args):
        RUNNERS[table](args, cache)


if __name__ == "__main__":
    main()
