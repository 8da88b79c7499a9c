"""Peer comparison: jaxik's defaults against roboticstoolbox-python's C++ Levenberg-Marquardt
solver (``ik_LM``, the fastest CPU IK solver that a Python user would otherwise pick) run on
one worker process per CPU core, on the same reachable targets per robot (PUMA 560, PA-10,
PR2 right arm, EXO).

    python benchmarks/bench_peers.py                   # n = 10000, puma, pa10, pr2_right_arm, exo
    python benchmarks/bench_peers.py --quick --robots puma        # n = 200, one robot
    python benchmarks/bench_peers.py --sizes 100,1000,10000       # each robot at each size
    python benchmarks/bench_peers.py --latency-calls 500          # 500 single-target calls
    python benchmarks/bench_peers.py --latency-calls 0            # no latency rows
    python benchmarks/bench_peers.py --jaxik-config CFG --jaxik-seeds kdtree:10   # one more row
    python benchmarks/bench_peers.py --tol-sweep       # how tight ik_LM's tol must be

Batch sizes: ``--sizes`` (comma-separated; it overrides ``--n`` / ``--quick``, which give one
size) runs the whole comparison at each size n, per robot; the table, ``peers.csv`` and
``peers.md`` have an ``n`` column. Targets of size n: ``jaxik.fk(chain, chain.random_q((n,),
seed))`` (seed 1; :func:`benchkit.random_targets`), the same for every solver. The peer's
robot is built from jaxik's own chain data (per-joint fixed transforms ``chain.pre`` /
``chain.post``, ``chain.base``, ``chain.tools``, limits ``chain.nominal_limits()``) as an
``rtb.ETS`` of elementary transforms, and its ``fkine`` is checked against
``jaxik.ee_poses`` (1e-9) on random q before anything is timed.

jaxik row: ``jaxik.solve_batch(chain, T)``, no config and no seeds (the library's defaults);
at each size first a cold call on a different target set of the same size (seed + 1), whose
time, with compilation, is the 'cold 1st call s' column; then ``--repeat`` timed calls on the
targets, and more until they add up to ``--min-seconds`` (at most 50), the fastest of which
gives 'solves/s warm'; the peer's passes are counted the same way. ``--jaxik-config`` /
``--jaxik-seeds`` add a row with those arguments.

Peer rows: ``ETS.ik_LM`` (method "chan", random restarts up to ``--slimit`` searches, joint
limits on, ``tol`` 5e-13 on 1/2 |e|^2, which passes the 1e-6 re-check) in a ``multiprocessing``
pool of ``os.cpu_count()`` worker processes (``--workers``) and of one worker. Each worker
builds its own robot once from the chain's segment items; the targets are split into
contiguous chunks, one per worker, each solved by a loop of one ``ik_LM`` call per target
(roboticstoolbox has no batched ``ik_LM``). The time is the wall time of the whole parallel
map; the pool's start-up (spawning the workers, which import this script, and building the
robots) is left out of it and reported on its own column; one pool per robot and worker
count serves every batch size.

Every reported success of both libraries is re-checked with jaxik's FK at the strict
criterion (position error <= 1e-6 m and rotation angle <= 1e-6 rad, geodesic) and the joint
limits (limited joints only, as jaxik's solvers enforce them; :func:`benchkit.recheck`): the
``verified %`` column. 'jaxik/ik_LM' is jaxik's warm solves/s over ik_LM's on the same robot
and the same batch size n, on all workers and on one. The header states the machine
(:func:`benchkit.machine_line`: CPU model, cores, versions, the load average at the start).

Latency (``--latency-calls K``, default 200; 0: off): per robot, K warm single-target calls on
the targets ``random_targets(chain, K, seed)``, each timed alone, after ``--latency-warmup``
(20) untimed calls on other targets (the warm-up seed): ``jaxik.solve(chain, T[i])`` (the
defaults) followed by ``jax.block_until_ready``, against one in-process ``ETS.ik_LM(T[i])``
call with the batch rows' keyword arguments. Median, p90 and p99 in ms of each, jaxik's median
over ik_LM's ('jaxik/ik_LM median', a time ratio: below 1 jaxik is faster) and the verified %
of the answers (the same re-check): a second table, ``peers_latency.csv`` and a section of
``peers.md``.

roboticstoolbox-python is a benchmark-only dependency. When it is missing the script installs
it with pip into the running interpreter, with a constraints file that pins the installed
versions of jax, jaxlib, numpy and scipy (so their versions never change); where pip cannot
satisfy that, the script stops and says to use a separate virtual environment
(``python -m venv --system-site-packages VENV && VENV/bin/python benchmarks/bench_peers.py``).
``--no-install`` skips the installation (the peer rows are then left out). float64
throughout; jaxik uses whatever threads XLA's CPU backend takes.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# benchkit (the benchmarks' shared helpers) and the checkout this script lives in, not
# whatever copy of jaxik is installed
_REPO = Path(__file__).resolve().parents[1]
for _path in (_REPO / "benchmarks", _REPO):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import benchkit  # noqa: E402
import jaxik  # noqa: E402
from benchkit import load1, random_targets, recheck  # noqa: E402
from jaxik.multistart.api import even_split  # noqa: E402

#: packages whose installed versions the peer's installation must leave unchanged
PINNED = ("jax", "jaxlib", "numpy", "scipy")
PEER_PACKAGE = "roboticstoolbox-python"
ROBOTS = ("puma", "pa10", "pr2_right_arm", "exo")
POS_TOL, ROT_TOL = benchkit.STRICT     # metres, radians: 1e-6, 1e-6
#: the re-check of every reported success (:func:`benchkit.recheck`): the strict pose
#: criterion and every limited joint within [lower, upper] exactly
STRICT_CHECK = dict(pos_tol=POS_TOL, rot_tol=ROT_TOL, range_tol=0.0)
#: ik_LM's tol bounds E = 1/2 |e|^2 with e = (position error, rotation vector); E < 5e-13
#: gives |e| < 1e-6 and so both strict bounds. The sweep (--tol-sweep) shows what looser
#: values let through.
DEFAULT_TOL = 5e-13
SWEEP_TOLS = (1e-6, 1e-8, 1e-10, 1e-11, 1e-12, 5e-13, 1e-13)
FK_CHECK_TOL = 1e-9
#: single-target latency rows: timed calls per robot and untimed warm-up calls before them
LATENCY_CALLS = 200
LATENCY_WARMUP = 20


# ---------------------------------------------------------------------- installation
def constraints_text(packages=PINNED) -> str:
    """pip constraints (``name==version`` lines) pinning the installed versions of
    ``packages``; a package that is not installed is left out (pip may then install it, which
    changes no installed version)."""
    lines = []
    for name in packages:
        try:
            lines.append(f"{name}=={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            continue
    return "\n".join(lines) + "\n"


def installed_versions(packages=PINNED) -> dict:
    out = {}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _venv_hint() -> str:
    return ("use a separate virtual environment that sees this one's packages:\n"
            "    python -m venv --system-site-packages /tmp/peervenv\n"
            f"    /tmp/peervenv/bin/pip install {PEER_PACKAGE}\n"
            "    /tmp/peervenv/bin/python benchmarks/bench_peers.py")


def ensure_peer(install: bool = True, package: str = PEER_PACKAGE):
    """Import roboticstoolbox, installing ``package`` with pip first when it is missing and
    ``install`` is true. Returns the module, or None when it is missing and ``install`` is
    false. Raises SystemExit with a message when pip fails or would change a pinned version."""
    try:
        return importlib.import_module("roboticstoolbox")
    except ImportError:
        if not install:
            return None
    before = installed_versions()
    with tempfile.TemporaryDirectory() as tmp:
        cpath = Path(tmp) / "constraints.txt"
        cpath.write_text(constraints_text())
        cmd = [sys.executable, "-m", "pip", "install", package, "-c", str(cpath)]
        print(f"installing {package} (pinned: {' '.join(constraints_text().split())})",
              flush=True)
        try:
            subprocess.check_call(cmd)
        except (subprocess.CalledProcessError, OSError) as exc:
            raise SystemExit(
                f"bench_peers: pip could not install {package} while keeping "
                f"{', '.join(f'{k} {v}' for k, v in before.items() if v)} unchanged "
                f"({exc}).\nThis benchmark never changes those versions; "
                + _venv_hint()) from None
    importlib.invalidate_caches()
    after = installed_versions()
    changed = {k: (before[k], after[k]) for k in before if before[k] and before[k] != after[k]}
    if changed:  # the constraints file should make this impossible; say so loudly if not
        raise SystemExit(f"bench_peers: installing {package} changed {changed}; "
                         "restore them and " + _venv_hint())
    try:
        return importlib.import_module("roboticstoolbox")
    except ImportError as exc:
        raise SystemExit(f"bench_peers: {package} installed but does not import ({exc}); "
                         + _venv_hint()) from None


# ---------------------------------------------------------------------- the peer's robot
def serial_segments(chain, ee: int = 0):
    """The kinematics of end-effector ``ee`` of ``chain`` as a product of elementary
    transforms: a list of ``("fixed", T4x4)``, ``("revolute", (lower, upper))`` (rotation
    about z) and ``("prismatic", (lower, upper))`` (translation along z) items, plus the
    indices into ``q`` of the joints on the path, in order. Fixed rows and the transforms
    between joints are folded into one fixed item; limits are ``chain.nominal_limits()``.
    Pure numpy, so it can be checked without the peer library."""
    ee = chain.ee_index(ee)
    row = chain.ee_rows[ee]
    pre, post = np.asarray(chain.pre, float), np.asarray(chain.post, float)
    lo, hi = chain.nominal_limits()
    qi = chain.q_index
    items, joints = [], []
    F = np.asarray(chain.base, float).copy()
    for r in (chain.ancestors(row) if row >= 0 else ()):
        F = F @ pre[r]
        kind = chain.kinds[r]
        if kind in ("revolute", "prismatic"):
            items.append(("fixed", F))
            items.append((kind, (float(lo[qi[r]]), float(hi[qi[r]]))))
            joints.append(qi[r])
            F = post[r].copy()
        else:
            F = F @ post[r]
    items.append(("fixed", F @ np.asarray(chain.tools, float)[ee]))
    return items, joints


def segments_fk(items, q_path) -> np.ndarray:
    """Plain numpy product of :func:`serial_segments` items for ``q_path`` (..., n_path)."""
    q_path = np.asarray(q_path, float)
    T = np.broadcast_to(np.eye(4), q_path.shape[:-1] + (4, 4)).copy()
    j = 0
    for kind, v in items:
        if kind == "fixed":
            T = T @ v
            continue
        x = q_path[..., j]
        M = np.broadcast_to(np.eye(4), x.shape + (4, 4)).copy()
        if kind == "revolute":
            c, s = np.cos(x), np.sin(x)
            M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1] = c, -s, s, c
        else:
            M[..., 2, 3] = x
        T = T @ M
        j += 1
    return T


def peer_from_segments(rtb, items, name: str = "peer"):
    """``(ets, robot)``: an ``rtb.ETS`` and an ``rtb.Robot`` of the :func:`serial_segments`
    ``items`` (identity fixed items left out, joint limits from the joint items)."""
    ets_items, qlim = [], []
    for kind, v in items:
        if kind == "fixed":
            if not np.allclose(v, np.eye(4), rtol=0, atol=0):
                ets_items.append(rtb.ET.SE3(np.array(v)))
        elif kind == "revolute":
            ets_items.append(rtb.ET.Rz())
            qlim.append(v)
        else:
            ets_items.append(rtb.ET.tz())
            qlim.append(v)
    ets = rtb.ETS(ets_items)
    ets.qlim = np.array(qlim, float).T
    robot = rtb.Robot(ets, name=name)
    robot.qlim = np.array(qlim, float).T
    return ets, robot


def build_peer(rtb, chain, ee: int = 0):
    """``(ets, robot, joints)``: an ``rtb.ETS`` and an ``rtb.Robot`` with the kinematics of
    end-effector ``ee`` of ``chain`` (base and tool folded into the ETS), and the q indices
    of its joints."""
    items, joints = serial_segments(chain, ee)
    ets, robot = peer_from_segments(rtb, items, name=f"{chain.name}_rtb")
    return ets, robot, joints


def check_peer_fk(chain, ets, robot, joints, n: int = 100, seed: int = 7, ee: int = 0):
    """Largest |fkine - jaxik.ee_poses| over ``n`` random q for both peer objects; raises
    when it exceeds FK_CHECK_TOL."""
    q = chain.random_q((n,), seed=seed)
    ref = np.asarray(jaxik.ee_poses(chain, q))[:, chain.ee_index(ee)]
    worst = 0.0
    for i in range(n):
        qp = q[i, joints]
        for T in (np.asarray(ets.fkine(qp).A), np.asarray(robot.fkine(qp).A)):
            worst = max(worst, float(np.max(np.abs(T - ref[i]))))
    if not worst <= FK_CHECK_TOL:
        raise RuntimeError(f"peer model of {chain.name} disagrees with jaxik.ee_poses by "
                           f"{worst:.3g} (> {FK_CHECK_TOL:g}); refusing to time it")
    return worst


# ---------------------------------------------------------------------- solvers
def _jaxik_call(chain, T, kwargs):
    res = jaxik.solve_batch(chain, T, **kwargs)
    jax.block_until_ready(res)
    return res, np.asarray(res.q), np.asarray(res.success)


def run_jaxik(chain, T, T_warmup, kwargs=None, repeat: int = 1, min_seconds: float = 0.0):
    """``(result, q, success, cold seconds, warm seconds)`` of ``jaxik.solve_batch(chain, T,
    **kwargs)`` (no kwargs: the library's defaults). The cold time is a first call on
    ``T_warmup`` (a different target set of the same size: compilation, and the seed bank when
    the settings need one, included); then ``repeat`` timed calls on ``T`` and more until they
    add up to ``min_seconds`` (:func:`best_of_passes`), the fastest of which is reported (the
    answers are the same every call). Times include turning the answers into numpy arrays."""
    kwargs = dict(kwargs or {})
    t0 = time.perf_counter()
    _jaxik_call(chain, T_warmup, kwargs)
    cold = time.perf_counter() - t0
    out, best = best_of_passes(lambda: _jaxik_call(chain, T, kwargs), repeat, min_seconds)
    res, q, ok = out
    return res, q, ok, cold, best


#: the most timed passes :func:`best_of_passes` makes to fill ``--min-seconds``
MAX_PASSES = 50


def best_of_passes(call, repeat: int = 1, min_seconds: float = 0.0):
    """``(first pass's result, fastest pass's seconds)`` of ``call()`` run ``repeat`` times
    (at least once), and then more (at most :data:`MAX_PASSES` in all) until the timed passes
    add up to ``min_seconds``: a small batch's pass lasts milliseconds, and the fastest of two
    such passes on a shared machine measures its noise more than the solver. Both sides of a
    comparison are timed this way."""
    best, first, spent, done = np.inf, None, 0.0, 0
    while done < max(int(repeat), 1) or (spent < min_seconds and done < MAX_PASSES):
        t0 = time.perf_counter()
        out = call()
        dt = time.perf_counter() - t0
        best, spent, done = min(best, dt), spent + dt, done + 1
        if done == 1:
            first = out
    return first, best


def jaxik_kwargs(config: str | None = None, seeds: str | None = None) -> dict:
    """keyword arguments of ``jaxik.solve_batch`` for ``--jaxik-config`` / ``--jaxik-seeds``
    (empty strings and None are left out, so the library's defaults apply)."""
    out = {}
    if config:
        out["config"] = config
    if seeds:
        out["seeds"] = seeds
    return out


def jaxik_label(kwargs: dict) -> str:
    args = "".join(f", {k}={v!r}" for k, v in kwargs.items())
    return f"jaxik solve_batch(chain, T{args})"


def solve_each(solver, T, **kw):
    """``solver(T[i], **kw)`` for every target (one ``ik_LM`` call each). Returns
    ``(q (N, n_path), success (N,), searches (N,), iterations (N,))`` as numpy arrays."""
    N = len(T)
    sols = [solver(np.ascontiguousarray(T[i]), **kw) for i in range(N)]
    n_path = len(np.asarray(sols[0].q)) if N else 0
    q = np.zeros((N, n_path))
    ok = np.zeros(N, bool)
    searches = np.zeros(N, np.int64)
    iters = np.zeros(N, np.int64)
    for i, sol in enumerate(sols):
        q[i] = np.asarray(sol.q, float)[:n_path]
        ok[i] = bool(sol.success)
        searches[i] = int(sol.searches)
        iters[i] = int(sol.iterations)
    return q, ok, searches, iters


def run_peer(solver, T, n_joints, joints_full, dof, repeat: int = 1, **kw):
    """Loop ``solver(T[i], **kw)`` over the targets in this process, ``repeat`` times.
    Returns (q (N, dof), reported success, searches, iterations, seconds): the answers of the
    first pass (its random restarts come from the C++ library's global RNG, so later passes
    differ) and the fastest pass's time; joints off the path stay 0."""
    dt = np.inf
    for r in range(max(int(repeat), 1)):
        t0 = time.perf_counter()
        out = solve_each(solver, T, **kw)
        dt = min(dt, time.perf_counter() - t0)
        if r == 0:
            first = out
    qp, ok, searches, iters = first
    q = np.zeros((len(T), dof))
    q[:, joints_full] = qp[:, :n_joints]
    return q, ok, searches, iters, dt


def split_chunks(n: int, parts: int) -> list:
    """``parts`` contiguous ``(start, stop)`` ranges covering ``range(n)`` in order, sizes
    differing by at most one (the first ``n % parts`` one longer); fewer ranges when
    ``n < parts`` (no empty range), none when ``n == 0``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    if isinstance(parts, bool) or not isinstance(parts, (int, np.integer)) or parts < 1:
        raise ValueError(f"parts must be a positive integer, got {parts!r}")
    parts = min(int(parts), int(n))
    return even_split(int(n), parts) if parts else []


def merge_chunks(results, ranges, n: int):
    """Inverse of splitting: the per-chunk ``(q, success, searches, iterations)`` tuples of
    ``ranges`` put back into arrays of ``n`` rows in target order. The ranges must cover
    ``range(n)`` exactly once."""
    if len(results) != len(ranges):
        raise ValueError(f"results has {len(results)} chunks, ranges {len(ranges)}")
    covered = np.zeros(n, np.int64)
    for a, b in ranges:
        covered[a:b] += 1
    if not np.all(covered == 1):
        raise ValueError("ranges must cover every target exactly once")
    if n == 0:
        return np.zeros((0, 0)), np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0, np.int64)
    width = next(np.asarray(r[0]).shape[1] for r in results)
    q = np.zeros((n, width))
    ok = np.zeros(n, bool)
    searches = np.zeros(n, np.int64)
    iters = np.zeros(n, np.int64)
    for (a, b), (qc, okc, sc, ic) in zip(ranges, results):
        if len(qc) != b - a:
            raise ValueError(f"chunk ({a}, {b}) came back with {len(qc)} rows")
        q[a:b], ok[a:b], searches[a:b], iters[a:b] = qc, okc, sc, ic
    return q, ok, searches, iters


# Worker processes of the parallel ik_LM rows: each builds its own rtb robot once (in the
# pool's initializer) from the segment items, so only targets and answers cross processes.
_WORKER: dict = {}


def _peer_worker_init(items, api: str, kw: dict):
    rtb = importlib.import_module("roboticstoolbox")
    ets, robot = peer_from_segments(rtb, items)
    solver = {"ets": ets.ik_LM, "robot": robot.ik_LM}[api]
    _WORKER.update(solver=solver, kw=dict(kw))
    T0 = np.asarray(ets.fkine(np.zeros(ets.n)).A, float)   # warm the solver once
    solver(np.ascontiguousarray(T0), **kw)


def _peer_worker_ready(_):
    time.sleep(0.02)      # hold this worker so that the other workers take the other pings
    return os.getpid()


def _peer_worker_solve(T_chunk):
    return solve_each(_WORKER["solver"], T_chunk, **_WORKER["kw"])


class PeerPool:
    """``with PeerPool(items, workers, kw) as pool: pool.solve(T)``: ``ik_LM`` on ``workers``
    processes of a ``multiprocessing`` pool, each of which builds the robot of ``items`` once
    (in its initializer) and warms its solver. Entering the block starts the pool and waits
    until every worker had built its robot and answered a ping: that time is ``startup_s``
    (``pids``: the distinct worker processes seen). One pool serves any number of target sets
    (the batch sizes of a robot), so the start-up is paid once per robot and worker count."""

    def __init__(self, items, workers: int, kw: dict, api: str = "ets",
                 start_method: str = "spawn"):
        self.items, self.workers, self.kw = items, int(workers), dict(kw)
        self.api, self.start_method = api, start_method
        self.pool, self.startup_s, self.pids = None, None, []

    def __enter__(self):
        import multiprocessing as mp
        ctx = mp.get_context(self.start_method)
        t0 = time.perf_counter()
        self.pool = ctx.Pool(processes=self.workers, initializer=_peer_worker_init,
                             initargs=(self.items, self.api, self.kw))
        try:
            pids = set()
            for _ in range(50):  # every worker has run its initializer once it answers a ping
                pids.update(self.pool.map(_peer_worker_ready, range(self.workers),
                                          chunksize=1))
                if len(pids) >= self.workers:
                    break
        except BaseException:
            self.pool.terminate()
            raise
        self.startup_s = time.perf_counter() - t0
        self.pids = sorted(pids)
        return self

    def __exit__(self, *exc):
        self.pool.terminate()
        self.pool.join()
        return False

    def solve(self, T, repeat: int = 1, min_seconds: float = 0.0) -> dict:
        """The targets ``T`` split into ``workers`` contiguous chunks (:func:`split_chunks`),
        one task each. ``seconds`` is the wall time of the whole parallel map (fastest of
        ``repeat`` passes and more to fill ``min_seconds``, :func:`best_of_passes`; answers from
        the first pass). Returns a dict with ``q`` (N, n_path),
        ``success``, ``searches``, ``iterations``, ``seconds``, ``startup_s`` (the pool's),
        ``workers`` and ``pids``."""
        ranges = split_chunks(len(T), self.workers)
        chunks = [np.ascontiguousarray(T[a:b]) for a, b in ranges]
        first, best = best_of_passes(
            lambda: self.pool.map(_peer_worker_solve, chunks, chunksize=1), repeat, min_seconds)
        q, ok, searches, iters = merge_chunks(first, ranges, len(T))
        return dict(q=q, success=ok, searches=searches, iterations=iters, seconds=best,
                    startup_s=self.startup_s, workers=self.workers, pids=list(self.pids))


def run_peer_pool(items, T, workers: int, kw: dict, api: str = "ets",
                  start_method: str = "spawn", repeat: int = 1) -> dict:
    """One target set on a fresh :class:`PeerPool`: ``ik_LM`` on ``workers`` processes, each
    building the robot of ``items`` once; ``seconds`` is the wall time of the whole parallel
    map (fastest of ``repeat``; answers from the first), ``startup_s`` the time from creating
    the pool until every worker had built its robot and answered (not in ``seconds``).
    Returns :meth:`PeerPool.solve`'s dict."""
    with PeerPool(items, workers, kw, api, start_method) as pool:
        return pool.solve(T, repeat)


# ---------------------------------------------------------------------- latency
def time_each(call, targets, finish=None):
    """``call(t)`` for every target in turn, each timed alone (``time.perf_counter``) until
    ``finish(result)`` returns (e.g. ``jax.block_until_ready``; None: nothing). Returns
    ``(results (list), seconds (numpy array, one per target))``."""
    outs, secs = [], np.zeros(len(targets))
    for i, t in enumerate(targets):
        t0 = time.perf_counter()
        out = call(t)
        if finish is not None:
            finish(out)
        secs[i] = time.perf_counter() - t0
        outs.append(out)
    return outs, secs


def latency_stats(seconds) -> dict:
    """``calls``, ``median_ms``, ``p90_ms``, ``p99_ms`` (``numpy.percentile``, linear
    interpolation) of per-call times given in seconds; nan for no calls."""
    ms = 1e3 * np.asarray(seconds, float).ravel()
    if ms.size == 0:
        return dict(calls=0, median_ms=float("nan"), p90_ms=float("nan"), p99_ms=float("nan"))
    p50, p90, p99 = np.percentile(ms, [50, 90, 99])
    return dict(calls=int(ms.size), median_ms=float(p50), p90_ms=float(p90),
                p99_ms=float(p99))


def latency_row(robot: str, jaxik_part: dict, peer_part: dict | None = None,
                notes: str = "") -> dict:
    """One row of the latency table. ``jaxik_part`` / ``peer_part``: :func:`latency_stats`
    plus ``reported`` and ``verified`` (%); ``peer_part`` None (no roboticstoolbox) leaves
    the ik_LM columns and the ratio empty. ``x_median`` is jaxik's median over ik_LM's (a time
    ratio: below 1, jaxik answers one target faster)."""
    keys = ("median_ms", "p90_ms", "p99_ms", "reported", "verified")
    row = dict(robot=robot, calls=jaxik_part.get("calls"))
    row.update({f"jaxik_{k}": jaxik_part.get(k) for k in keys})
    row.update({f"rtb_{k}": (peer_part or {}).get(k) for k in keys})
    a, b = row["jaxik_median_ms"], row["rtb_median_ms"]
    row["x_median"] = (a / b if a is not None and b is not None and b > 0 else None)
    row["notes"] = notes
    return row


LATENCY_FIELDS = ["robot", "calls", "jaxik_median_ms", "jaxik_p90_ms", "jaxik_p99_ms",
                  "jaxik_reported", "jaxik_verified", "rtb_median_ms", "rtb_p90_ms",
                  "rtb_p99_ms", "rtb_reported", "rtb_verified", "x_median", "notes"]


def latency_columns():
    """The latency table's columns: ``(header, format spec, row key)``."""
    return [("robot", ""), ("calls", "d"),
            ("jaxik median ms", ".3f", "jaxik_median_ms"), ("jaxik p90 ms", ".3f", "jaxik_p90_ms"),
            ("jaxik p99 ms", ".3f", "jaxik_p99_ms"), ("jaxik verified %", ".2f", "jaxik_verified"),
            ("ik_LM median ms", ".3f", "rtb_median_ms"), ("ik_LM p90 ms", ".3f", "rtb_p90_ms"),
            ("ik_LM p99 ms", ".3f", "rtb_p99_ms"), ("ik_LM verified %", ".2f", "rtb_verified"),
            ("jaxik/ik_LM median", ".2f", "x_median")]


def run_jaxik_latency(chain, T, T_warmup, kwargs=None):
    """Warm single-target latency of ``jaxik.solve(chain, T[i], **kwargs)`` followed by
    ``jax.block_until_ready``: first one call per ``T_warmup`` target (untimed: compilation
    and warm-up), then one timed call per target of ``T``. Returns ``(q (K, dof), success (K,),
    seconds (K,), compilations during the timed calls)``."""
    kwargs = dict(kwargs or {})

    def call(t):
        return jaxik.solve(chain, t, **kwargs)

    time_each(call, T_warmup, jax.block_until_ready)
    with benchkit.count_compiles() as cc:
        outs, secs = time_each(call, T, jax.block_until_ready)
    q = np.stack([np.asarray(o.q, float) for o in outs]) if outs else np.zeros((0, chain.dof))
    ok = np.array([bool(o.success) for o in outs], bool)
    return q, ok, secs, cc.count


def run_peer_latency(solver, T, T_warmup, joints_full, dof, **kw):
    """Warm single-target latency of one in-process ``solver(T[i], **kw)`` call (``ETS.ik_LM``)
    after one untimed call per ``T_warmup`` target. Returns ``(q (K, dof), reported success
    (K,), seconds (K,))``; joints off the path stay 0."""
    def call(t):
        return solver(np.ascontiguousarray(t), **kw)

    time_each(call, T_warmup)
    outs, secs = time_each(call, T)
    q = np.zeros((len(T), dof))
    for i, sol in enumerate(outs):
        q[i, joints_full] = np.asarray(sol.q, float)[:len(joints_full)]
    ok = np.array([bool(sol.success) for sol in outs], bool)
    return q, ok, secs


def peer_kwargs(a, tol=None):
    return dict(ilimit=a.ilimit, slimit=a.slimit, tol=a.tol if tol is None else tol,
                joint_limits=True, method="chan", k=a.k)


# ---------------------------------------------------------------------- sizes, tables
def parse_sizes(text: str) -> list:
    """The batch sizes of ``--sizes``: comma-separated positive integers (``"100,1000,10000"``;
    spaces and ``_`` digit separators allowed), in the order given. Raises ValueError on an
    empty list, a value that is not a positive integer, or a size given twice."""
    parts = [p.strip() for p in str(text).split(",")]
    if not any(parts):
        raise ValueError(f"--sizes needs at least one size, got {text!r}")
    sizes = []
    for p in parts:
        if not p:
            raise ValueError(f"--sizes has an empty entry: {text!r}")
        try:
            v = int(p)
        except ValueError:
            raise ValueError(f"--sizes takes positive integers, got {p!r}") from None
        if v < 1:
            raise ValueError(f"--sizes takes positive integers, got {v}")
        if v in sizes:
            raise ValueError(f"--sizes lists {v} twice")
        sizes.append(v)
    return sizes


def batch_sizes(sizes: str | None, n: int, quick: bool = False) -> list:
    """The batch sizes of a run: ``--sizes`` when given (:func:`parse_sizes`; it wins over
    ``--n`` / ``--quick``), else the single size 200 with ``--quick`` or ``n``."""
    if sizes:
        return parse_sizes(sizes)
    n = 200 if quick else int(n)
    if n < 1:
        raise ValueError(f"--n must be positive, got {n}")
    return [n]


def order_rows(rows, robots, sizes):
    """``rows`` sorted by robot (in ``robots``' order), then batch size (in ``sizes``'
    order), rows of the same robot and size keeping their order (jaxik first, as run)."""
    rpos = {r: i for i, r in enumerate(robots)}
    npos = {n: i for i, n in enumerate(sizes)}
    return sorted(rows, key=lambda r: (rpos.get(r["robot"], len(rpos)),
                                       npos.get(r.get("n"), len(npos))))


def add_ratios(rows, parallel_workers: int):
    """Set ``x_parallel`` / ``x_single`` on every jaxik row: its warm solves/s divided by
    those of the ``ik_LM`` (ETS) row of the same robot and the same batch size ``n`` on
    ``parallel_workers`` workers / on one worker (None where that row is missing). Returns
    ``rows``."""
    for r in rows:
        if r["library"] != "jaxik":
            continue
        for key, w in (("x_parallel", parallel_workers), ("x_single", 1)):
            peer = [p for p in rows if p["library"] == "rtb" and p["robot"] == r["robot"]
                    and p.get("n") == r.get("n") and p["workers"] == w
                    and p.get("api", "ets") == "ets"]
            r[key] = r["solves_per_s"] / peer[0]["solves_per_s"] if peer else None
    return rows


def table_columns(parallel_workers: int):
    """The result table's columns: ``(header, format spec, row key)`` (``""``: text)."""
    return [("robot", ""), ("n", "d"), ("solver", ""), ("workers", "d"),
            ("success %", ".2f", "reported"), ("verified %", ".2f", "verified"),
            ("false ok", "d", "false_successes"), ("solves/s warm", ".0f", "solves_per_s"),
            ("verified/s", ".0f", "verified_per_s"), ("run s", ".3f", "seconds"),
            ("cold 1st call s", ".2f", "first_call_s"),
            ("pool start-up s", ".2f", "startup_s"),
            (f"jaxik/ik_LM ({parallel_workers} workers)", ".2f", "x_parallel"),
            ("jaxik/ik_LM (1 worker)", ".2f", "x_single")]


def tol_sweep(rtb, a, robots):
    n = a.sweep_n
    print(f"\nik_LM tol sweep: n={n} per robot, ilimit={a.ilimit} slimit={a.slimit} "
          f"method=chan k={a.k} joint_limits=True (verified: strict re-check with jaxik FK)")
    print(f"{'robot':15s} {'tol':>8s} {'reported %':>11s} {'verified %':>11s} "
          f"{'false ok':>9s} {'max pos err':>12s} {'max rot err':>12s} {'solves/s':>9s}")
    out = []
    for name in robots:
        chain = jaxik.load_robot(name)
        T = random_targets(chain, n, a.seed)
        ets, robot, joints = build_peer(rtb, chain)
        check_peer_fk(chain, ets, robot, joints)
        for tol in SWEEP_TOLS:
            q, ok, _, _, dt = run_peer(ets.ik_LM, T, len(joints), joints, chain.dof,
                                       **peer_kwargs(a, tol))
            chk = recheck(chain, q, T, ok, **STRICT_CHECK)
            false_ok = chk["false"]
            pe = float(np.max(chk["pos_err"][ok])) if ok.any() else float("nan")
            re = float(np.max(chk["rot_err"][ok])) if ok.any() else float("nan")
            print(f"{name:15s} {tol:8.0e} {100 * ok.mean():11.2f} "
                  f"{100 * chk['verified'].mean():11.2f} {false_ok:9d} {pe:12.3g} {re:12.3g} "
                  f"{n / dt:9.0f}", flush=True)
            out.append(dict(robot=name, tol=tol, reported=100 * ok.mean(),
                            verified=100 * chk["verified"].mean(), false_ok=false_ok,
                            max_pos_err=pe, max_rot_err=re, solves_per_s=n / dt))
    return out


def _sizes_text(sizes) -> str:
    return ", ".join(str(n) for n in sizes)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10000,
                    help="targets per robot, one batch size (default 10000)")
    ap.add_argument("--quick", action="store_true", help="n = 200")
    ap.add_argument("--sizes", default="",
                    help="comma-separated batch sizes, e.g. 100,1000,10000: the comparison at "
                         "each (overrides --n / --quick)")
    ap.add_argument("--robots", default=",".join(ROBOTS),
                    help=f"comma-separated robot names (default {','.join(ROBOTS)})")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random target configs")
    ap.add_argument("--warmup-seed", type=int, default=None,
                    help="seed of jaxik's warm-up (cold call) target set and of the latency "
                         "warm-up targets (default seed + 1)")
    ap.add_argument("--jaxik-config", default="",
                    help="also time solve_batch with this config (a row of its own)")
    ap.add_argument("--jaxik-seeds", default="",
                    help="also time solve_batch with these seeds, e.g. kdtree:10 (with "
                         "--jaxik-config when both are given)")
    ap.add_argument("--no-jaxik-default", action="store_true",
                    help="leave out the row of jaxik's defaults")
    ap.add_argument("--tol", type=float, default=DEFAULT_TOL, help="ik_LM tol (on 1/2 |e|^2)")
    ap.add_argument("--ilimit", type=int, default=30, help="ik_LM iterations per search")
    ap.add_argument("--slimit", type=int, default=100, help="ik_LM searches (random restarts)")
    ap.add_argument("--k", type=float, default=1.0, help="ik_LM Chan damping gain")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="ik_LM worker processes of the parallel row (default os.cpu_count())")
    ap.add_argument("--start-method", default="spawn", choices=("spawn", "forkserver", "fork"),
                    help="multiprocessing start method of the ik_LM pool (default spawn: "
                         "forking a process that runs JAX's threads can deadlock)")
    ap.add_argument("--peer-apis", default="ets",
                    help="ik_LM entry points to time: ets (ETS.ik_LM), robot (Robot.ik_LM, "
                         "which wraps each target in a spatialmath SE3 first)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="timed passes per solver; the fastest is reported (shared machines)")
    ap.add_argument("--min-seconds", type=float, default=1.0,
                    help="after --repeat passes, more timed passes (at most "
                         f"{MAX_PASSES} in all) until a side's passes add up to this many "
                         "seconds (default 1: a 100-target pass lasts milliseconds)")
    ap.add_argument("--latency-calls", type=int, default=LATENCY_CALLS,
                    help=f"timed single-target calls per robot of the latency row (default "
                         f"{LATENCY_CALLS}; 0: no latency rows)")
    ap.add_argument("--latency-warmup", type=int, default=LATENCY_WARMUP,
                    help=f"untimed single-target calls before them, on other targets "
                         f"(default {LATENCY_WARMUP})")
    ap.add_argument("--tol-sweep", action="store_true",
                    help="only sweep ik_LM's tol and show which values pass the strict check")
    ap.add_argument("--sweep-n", type=int, default=500)
    ap.add_argument("--no-install", action="store_true",
                    help=f"do not pip-install {PEER_PACKAGE} when missing (jaxik rows only)")
    ap.add_argument("--out", default=str(_REPO / "benchmarks" / "out"))
    a = ap.parse_args(argv)
    try:
        sizes = batch_sizes(a.sizes, a.n, a.quick)
    except ValueError as exc:
        raise SystemExit(f"bench_peers: {exc}") from None
    if a.workers < 1:
        raise SystemExit(f"bench_peers: --workers must be positive, got {a.workers}")
    if a.latency_calls < 0 or a.latency_warmup < 0:
        raise SystemExit("bench_peers: --latency-calls and --latency-warmup must be >= 0")
    robots = [r for r in a.robots.split(",") if r]
    unknown = [r for r in robots if r not in jaxik.robot_names()]
    if unknown:
        raise SystemExit(f"bench_peers: unknown robot(s) {unknown}; known: {jaxik.robot_names()}")
    apis = [p for p in a.peer_apis.split(",") if p]
    if any(p not in ("ets", "robot") for p in apis):
        raise SystemExit(f"bench_peers: --peer-apis takes ets and/or robot, got {a.peer_apis!r}")
    warm_seed = a.seed + 1 if a.warmup_seed is None else a.warmup_seed
    if warm_seed == a.seed:
        raise SystemExit("bench_peers: --warmup-seed must differ from --seed")

    rtb = ensure_peer(install=not a.no_install)
    rtb_version = importlib.metadata.version(PEER_PACKAGE) if rtb is not None else None
    header = (f"jaxik from {Path(jaxik.__file__).parent}, {PEER_PACKAGE} "
              f"{rtb_version or 'not installed'}; at start: {benchkit.machine_line()}")
    print(header)
    if a.tol_sweep:
        if rtb is None:
            raise SystemExit(f"--tol-sweep needs {PEER_PACKAGE}")
        tol_sweep(rtb, a, robots)
        return

    jaxik_runs = [] if a.no_jaxik_default else [{}]
    custom = jaxik_kwargs(a.jaxik_config, a.jaxik_seeds)
    if custom:
        jaxik_runs.append(custom)
    pk = peer_kwargs(a)
    peer_desc = (f"ik_LM method=chan k={a.k:g} tol={a.tol:g} ilimit={a.ilimit} "
                 f"slimit={a.slimit} joint_limits=True")
    worker_counts = sorted({1, int(a.workers)})
    K, W = int(a.latency_calls), int(a.latency_warmup)
    print(f"batch sizes n = {_sizes_text(sizes)} targets per robot (seed {a.seed}; jaxik's "
          f"cold call on another set of the same size, seed {warm_seed}); "
          f"jaxik rows: {', '.join(jaxik_label(k) for k in jaxik_runs) or 'none'}; "
          f"peer {peer_desc} on {' and '.join(map(str, worker_counts))} worker process(es) "
          f"({a.start_method}), targets split into contiguous chunks")
    if K:
        print(f"latency: {K} warm single-target calls per robot (seed {a.seed}) after {W} "
              f"warm-up calls (seed {warm_seed}): jaxik.solve(chain, T[i]) + "
              "block_until_ready" + (" vs one in-process ETS.ik_LM call" if rtb else ""))
    print(f"success is re-checked with jaxik FK: pos <= {POS_TOL:g} m, rot <= {ROT_TOL:g} rad, "
          "limited joints in range ('verified %')", flush=True)
    rows, lat_rows = [], []

    def record(name, solver, chain, T, q, ok, dt, library, workers=None, first=None,
               startup=None, api="ets", notes=""):
        chk = recheck(chain, q, T, ok, **STRICT_CHECK)
        row = dict(robot=name, solver=solver, library=library, api=api, workers=workers,
                   n=len(T), reported=100 * ok.mean(), verified=100 * chk["verified"].mean(),
                   false_successes=chk["false"],
                   solves_per_s=len(T) / dt, verified_per_s=chk["verified"].sum() / dt,
                   seconds=dt, first_call_s=first, startup_s=startup, x_parallel=None,
                   x_single=None, notes=notes)
        rows.append(row)
        print(f"  {name} n={len(T)}: {solver}" + ("" if workers is None else f" x{workers}")
              + f": verified {row['verified']:.2f} %, {row['solves_per_s']:.0f} solves/s warm"
              + ("" if first is None else f", cold first call {first:.2f} s")
              + ("" if startup is None else f", pool start-up {startup:.2f} s"), flush=True)

    def latency_part(chain, T, q, ok, secs):
        chk = recheck(chain, q, T, ok, **STRICT_CHECK)
        return dict(latency_stats(secs), reported=100 * ok.mean(),
                    verified=100 * chk["verified"].mean(), false=chk["false"])

    for name in robots:
        chain = jaxik.load_robot(name)
        targets = {n: random_targets(chain, n, a.seed) for n in sizes}
        for n in sizes:
            T_warm = random_targets(chain, n, warm_seed)
            for kw in jaxik_runs:
                res, q, ok, cold, dt = run_jaxik(chain, targets[n], T_warm, kw, a.repeat,
                                                 a.min_seconds)
                record(name, jaxik_label(kw), chain, targets[n], q, ok, dt, "jaxik",
                       first=cold,
                       notes=f"mean iterations {np.mean(np.asarray(res.iterations)):.1f}; "
                             f"load {load1():.2f}")
        ets = joints = None
        if rtb is not None:
            ets, robot, joints = build_peer(rtb, chain)
            fk_err = check_peer_fk(chain, ets, robot, joints)
            items, _ = serial_segments(chain)
            for api in apis:
                label = f"rtb {'ETS' if api == 'ets' else 'Robot'}.ik_LM"
                for w in worker_counts:
                    with PeerPool(items, w, pk, api, a.start_method) as pool:
                        for n in sizes:
                            out = pool.solve(targets[n], a.repeat, a.min_seconds)
                            q = np.zeros((n, chain.dof))
                            q[:, joints] = out["q"][:, :len(joints)]
                            record(name, label, chain, targets[n], q, out["success"],
                                   out["seconds"], "rtb", workers=w,
                                   startup=out["startup_s"], api=api,
                                   notes=f"{peer_desc}; {len(out['pids'])} worker processes "
                                         f"seen (pool shared by the sizes); fkine vs jaxik "
                                         f"{fk_err:.1e}; mean searches "
                                         f"{out['searches'].mean():.2f}, mean iterations "
                                         f"{out['iterations'].mean():.1f}; load {load1():.2f}")
        if K:
            T_lat = random_targets(chain, K, a.seed)
            T_lat_warm = random_targets(chain, W, warm_seed) if W else T_lat[:0]
            q, ok, secs, ncomp = run_jaxik_latency(chain, T_lat, T_lat_warm)
            jx = latency_part(chain, T_lat, q, ok, secs)
            pr = None
            if rtb is not None:
                q, ok, secs = run_peer_latency(ets.ik_LM, T_lat, T_lat_warm, joints, chain.dof,
                                               **pk)
                pr = latency_part(chain, T_lat, q, ok, secs)
            lr = latency_row(name, jx, pr,
                             notes=f"{W} warm-up calls; {ncomp} XLA compilations during "
                                   f"jaxik's timed calls; false ok jaxik {jx['false']}"
                                   + ("" if pr is None else f", ik_LM {pr['false']}")
                                   + f"; load {load1():.2f}")
            lat_rows.append(lr)
            print(f"  {name} latency ({K} calls): jaxik median {lr['jaxik_median_ms']:.3f} ms"
                  f" (verified {lr['jaxik_verified']:.2f} %)"
                  + ("" if pr is None else
                     f", ik_LM median {lr['rtb_median_ms']:.3f} ms (verified "
                     f"{lr['rtb_verified']:.2f} %), jaxik/ik_LM {lr['x_median']:.2f}"),
                  flush=True)

    rows = order_rows(rows, robots, sizes)
    add_ratios(rows, int(a.workers))
    cols = table_columns(int(a.workers))
    print()
    print(benchkit.format_table(cols, rows))
    lcols = latency_columns()
    if lat_rows:
        print()
        print(benchkit.format_table(lcols, lat_rows))
    out = Path(a.out)
    fields = ["robot", "n", "solver", "workers", "reported", "verified", "false_successes",
              "solves_per_s", "verified_per_s", "seconds", "first_call_s", "startup_s",
              "x_parallel", "x_single", "notes"]
    benchkit.write_csv(out / "peers.csv", fields, rows)
    written = [out / "peers.csv"]
    if lat_rows:
        written.append(benchkit.write_csv(out / "peers_latency.csv", LATENCY_FIELDS, lat_rows))
    md = [f"# jaxik vs roboticstoolbox-python ik_LM (n = {_sizes_text(sizes)} per robot)", "",
          header, "",
          f"- batch sizes n = {_sizes_text(sizes)}; targets of size n: "
          f"`jaxik.fk(chain, chain.random_q((n,), seed={a.seed}))`, the same for every solver",
          "- jaxik: " + "; ".join(f"`{jaxik_label(k)}`" for k in jaxik_runs)
          + f"; 'cold 1st call s' is a first call on another n targets (seed {warm_seed}; "
          "compilation for that size included), 'run s' the fastest timed call after it",
          f"- peer: {peer_desc}; one call per target in a `multiprocessing` pool "
          f"({a.start_method}) of 1 and of {a.workers} worker processes (os.cpu_count() = "
          f"{os.cpu_count()}), each building its own `rtb.ETS` from jaxik's chain data once; "
          "one pool per robot and worker count, shared by the sizes; the targets in contiguous "
          "chunks, one per worker; 'run s' is the wall time of the whole parallel map, "
          "'pool start-up s' (not in 'run s') the time until every worker had built its robot "
          f"(the same on each size's row); fkine checked against `jaxik.ee_poses` to "
          f"{FK_CHECK_TOL:g}",
          f"- 'verified': reported success re-checked with jaxik FK (pos <= {POS_TOL:g} m, "
          f"rot <= {ROT_TOL:g} rad, limited joints in range); 'false ok': reported but not "
          "verified; 'verified/s' = verified solves per second",
          "- 'jaxik/ik_LM': jaxik's warm solves/s over ik_LM's on the same robot and the same n",
          f"- wall-clock timings, fastest of {max(a.repeat, 1)} timed pass(es) and more until "
          f"a side's passes add up to {a.min_seconds:g} s (at most {MAX_PASSES}), on the "
          "machine above (it may have been shared with other work: see the load average)", "",
          benchkit.format_markdown(cols + [("notes", "")], rows), ""]
    if lat_rows:
        md += ["## Single-target latency", "",
               f"- {K} warm calls per robot, one target each (`jaxik.fk(chain, "
               f"chain.random_q(({K},), seed={a.seed}))`), after {W} untimed warm-up calls on "
               f"other targets (seed {warm_seed})",
               "- jaxik: `jaxik.solve(chain, T[i])` (the defaults) followed by "
               "`jax.block_until_ready`; "
               + (f"ik_LM: one in-process `ETS.ik_LM(T[i])` call ({peer_desc})"
                  if rtb is not None else "ik_LM: not installed"),
               "- median, p90, p99 of the per-call wall times in ms (`numpy.percentile`, "
               "linear); 'jaxik/ik_LM median' is jaxik's median time over ik_LM's (below 1: "
               "jaxik is faster); 'verified %' as above", "",
               benchkit.format_markdown(lcols + [("notes", "")], lat_rows), ""]
    (out / "peers.md").write_text("\n".join(md))
    written.append(out / "peers.md")
    print("wrote " + ", ".join(map(str, written)))


if __name__ == "__main__":
    main()
