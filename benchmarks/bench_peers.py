"""Peer comparison: jaxik against roboticstoolbox-python's C++ Levenberg-Marquardt solver
(``ik_LM``, the fastest CPU IK solver that a Python user would otherwise pick), on the same
reachable targets for the PUMA 560, the PA-10 and the PR2 right arm.

    python benchmarks/bench_peers.py                   # n = 10000, puma, pa10, pr2_right_arm
    python benchmarks/bench_peers.py --quick           # n = 200
    python benchmarks/bench_peers.py --tol-sweep       # how tight ik_LM's tol must be
    python benchmarks/bench_peers.py --repeat 2 --extra-seeds kdtree:3   # best of 2, one more row

Targets: ``jaxik.ee_poses(chain, chain.random_q((n,), seed))`` (seed 1). The peer's robot is
built from jaxik's own chain data (per-joint fixed transforms ``chain.pre`` / ``chain.post``,
``chain.base``, ``chain.tools``, limits ``chain.nominal_limits()``) as an ``rtb.ETS`` of
elementary transforms, and its ``fkine`` is checked against ``jaxik.ee_poses`` (1e-9) on
random q before anything is timed.

Every reported success of both libraries is re-checked with jaxik's FK at the strict
criterion (position error <= 1e-6 m and rotation angle <= 1e-6 rad, geodesic) and the joint
limits (limited joints only, as jaxik's solvers enforce them): the ``verified %`` column.

roboticstoolbox-python is a benchmark-only dependency. When it is missing the script installs
it with pip into the running interpreter, with a constraints file that pins the installed
versions of jax, jaxlib, numpy and scipy (so their versions never change); where pip cannot
satisfy that, the script stops and says to use a separate virtual environment
(``python -m venv --system-site-packages VENV && VENV/bin/python benchmarks/bench_peers.py``).
``--no-install`` skips the installation (the peer rows are then left out).

Timings: wall time over all n targets, after a warm-up call for jaxik (its first call, which
compiles, is reported separately). ik_LM is single-threaded C++ called once per target from a
Python loop (roboticstoolbox has no batched ``ik_LM``); ``ETS.ik_LM`` takes the 4x4 array,
``Robot.ik_LM`` wraps it in spatialmath SE3 objects first. jaxik uses whatever threads XLA's
CPU backend takes. float64 throughout.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import importlib.metadata
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# measure the checkout this script lives in, not whatever copy of jaxik is installed
_REPO = Path(__file__).resolve().parents[1]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxik  # noqa: E402
from jaxik.metrics import geodesic_criterion  # noqa: E402

#: packages whose installed versions the peer's installation must leave unchanged
PINNED = ("jax", "jaxlib", "numpy", "scipy")
PEER_PACKAGE = "roboticstoolbox-python"
ROBOTS = ("puma", "pa10", "pr2_right_arm")
POS_TOL = 1e-6      # metres
ROT_TOL = 1e-6      # radians
#: ik_LM's tol bounds E = 1/2 |e|^2 with e = (position error, rotation vector); E < 5e-13
#: gives |e| < 1e-6 and so both strict bounds. The sweep (--tol-sweep) shows what looser
#: values let through.
DEFAULT_TOL = 5e-13
SWEEP_TOLS = (1e-6, 1e-8, 1e-10, 1e-11, 1e-12, 5e-13, 1e-13)
FK_CHECK_TOL = 1e-9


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


def build_peer(rtb, chain, ee: int = 0):
    """``(ets, robot, joints)``: an ``rtb.ETS`` and an ``rtb.Robot`` with the kinematics of
    end-effector ``ee`` of ``chain`` (base and tool folded into the ETS), and the q indices
    of its joints."""
    items, joints = serial_segments(chain, ee)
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
    robot = rtb.Robot(ets, name=f"{chain.name}_rtb")
    robot.qlim = np.array(qlim, float).T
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


# ---------------------------------------------------------------------- verification
def strict_check(chain, q, T_target, reported, ee: int = 0, pos_tol=POS_TOL, rot_tol=ROT_TOL):
    """Re-check reported successes with jaxik's FK. Returns a dict of numpy arrays:
    ``verified`` (reported and pose within pos_tol / rot_tol and every limited joint within
    [lower, upper]), ``pose_ok``, ``in_range``, ``pos_err``, ``rot_err``, ``finite``.
    Rows of ``q`` with non-finite values count as failures (they are not passed to FK)."""
    q = np.asarray(q, float)
    T_target = np.asarray(T_target, float)
    reported = np.asarray(reported, bool)
    finite = np.all(np.isfinite(q), axis=-1)
    q_safe = np.where(finite[:, None], q, np.asarray(chain.midrange())[None, :])
    T = np.asarray(jaxik.ee_poses(chain, q_safe))[:, chain.ee_index(ee)]
    crit = geodesic_criterion(T, T_target, pos_tol, np.degrees(rot_tol))
    pos_err = np.where(finite, np.asarray(crit.position_error), np.inf)
    rot_err = np.where(finite, np.asarray(crit.orientation_error), np.inf)
    pose_ok = finite & (pos_err <= pos_tol) & (rot_err <= rot_tol)
    lim = np.asarray(chain.limited, bool)
    lo, hi = np.asarray(chain.lower, float), np.asarray(chain.upper, float)
    inside = (q >= lo) & (q <= hi)
    in_range = finite & np.all(inside | ~lim, axis=-1)
    return dict(verified=reported & pose_ok & in_range, pose_ok=pose_ok, in_range=in_range,
                pos_err=pos_err, rot_err=rot_err, finite=finite)


# ---------------------------------------------------------------------- solvers
def run_jaxik(chain, T, seeds, repeat: int = 1):
    """(result, first-call seconds, timed seconds) of jaxik.solve_batch: a warm-up call (it
    compiles, and builds the seed bank when there is none on disk), then ``repeat`` timed
    calls, the fastest of which is reported (the results are the same every call)."""
    cfg = jaxik.RECOMMENDED_CONFIG + "-STRICT"
    t0 = time.perf_counter()
    jaxik.solve_batch(chain, T, config=cfg, seeds=seeds)
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(max(int(repeat), 1)):
        t0 = time.perf_counter()
        res = jaxik.solve_batch(chain, T, config=cfg, seeds=seeds)
        best = min(best, time.perf_counter() - t0)
    return res, first, best


def run_peer(solver, T, n_joints, joints_full, dof, repeat: int = 1, **kw):
    """Loop ``solver(T[i], **kw)`` over the targets, ``repeat`` times. Returns (q (N, dof),
    reported success, searches, iterations, seconds): the answers of the first pass (its
    random restarts come from the C++ library's global RNG, so later passes differ) and the
    fastest pass's time; joints off the path stay 0."""
    N = T.shape[0]
    q = np.zeros((N, dof))
    ok = np.zeros(N, bool)
    searches = np.zeros(N, np.int64)
    iters = np.zeros(N, np.int64)
    Ts = [np.ascontiguousarray(T[i]) for i in range(N)]
    dt = np.inf
    for r in range(max(int(repeat), 1)):
        t0 = time.perf_counter()
        out = [solver(Ti, **kw) for Ti in Ts]
        dt = min(dt, time.perf_counter() - t0)
        if r == 0:
            sols = out
    for i, s in enumerate(sols):
        q[i, joints_full] = np.asarray(s.q, float)[:n_joints]
        ok[i] = bool(s.success)
        searches[i] = int(s.searches)
        iters[i] = int(s.iterations)
    return q, ok, searches, iters, dt


def peer_kwargs(a, tol=None):
    return dict(ilimit=a.ilimit, slimit=a.slimit, tol=a.tol if tol is None else tol,
                joint_limits=True, method="chan", k=a.k)


# ---------------------------------------------------------------------- main
def _fmt_table(rows, cols):
    head = " | ".join(c for c, _ in cols)
    lines = ["| " + head + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(f(r) for _, f in cols) + " |")
    return "\n".join(lines)


def tol_sweep(rtb, a, robots):
    n = a.sweep_n
    print(f"\nik_LM tol sweep: n={n} per robot, ilimit={a.ilimit} slimit={a.slimit} "
          f"method=chan k={a.k} joint_limits=True (verified: strict re-check with jaxik FK)")
    print(f"{'robot':15s} {'tol':>8s} {'reported %':>11s} {'verified %':>11s} "
          f"{'false ok':>9s} {'max pos err':>12s} {'max rot err':>12s} {'solves/s':>9s}")
    out = []
    for name in robots:
        chain = jaxik.load_robot(name)
        T = np.asarray(jaxik.ee_poses(chain, chain.random_q((n,), seed=a.seed)))[:, 0]
        ets, robot, joints = build_peer(rtb, chain)
        check_peer_fk(chain, ets, robot, joints)
        for tol in SWEEP_TOLS:
            q, ok, _, _, dt = run_peer(ets.ik_LM, T, len(joints), joints, chain.dof,
                                       **peer_kwargs(a, tol))
            chk = strict_check(chain, q, T, ok)
            false_ok = int(np.sum(ok & ~chk["verified"]))
            pe = float(np.max(chk["pos_err"][ok])) if ok.any() else float("nan")
            re = float(np.max(chk["rot_err"][ok])) if ok.any() else float("nan")
            print(f"{name:15s} {tol:8.0e} {100 * ok.mean():11.2f} "
                  f"{100 * chk['verified'].mean():11.2f} {false_ok:9d} {pe:12.3g} {re:12.3g} "
                  f"{n / dt:9.0f}", flush=True)
            out.append(dict(robot=name, tol=tol, reported=100 * ok.mean(),
                            verified=100 * chk["verified"].mean(), false_ok=false_ok,
                            max_pos_err=pe, max_rot_err=re, solves_per_s=n / dt))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="targets per robot (default 10000)")
    ap.add_argument("--quick", action="store_true", help="n = 200")
    ap.add_argument("--robots", default=",".join(ROBOTS))
    ap.add_argument("--seed", type=int, default=1, help="seed of the random target configs")
    ap.add_argument("--tol", type=float, default=DEFAULT_TOL, help="ik_LM tol (on 1/2 |e|^2)")
    ap.add_argument("--ilimit", type=int, default=30, help="ik_LM iterations per search")
    ap.add_argument("--slimit", type=int, default=100, help="ik_LM searches (random restarts)")
    ap.add_argument("--k", type=float, default=1.0, help="ik_LM Chan damping gain")
    ap.add_argument("--peer-apis", default="ets,robot",
                    help="which ik_LM entry points to time: ets (ETS.ik_LM), robot (Robot.ik_LM)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="timed passes per solver; the fastest is reported (shared machines)")
    ap.add_argument("--extra-seeds", default="",
                    help="further jaxik multi-start strategies to add as rows, e.g. kdtree:3")
    ap.add_argument("--tol-sweep", action="store_true",
                    help="only sweep ik_LM's tol and show which values pass the strict check")
    ap.add_argument("--sweep-n", type=int, default=500)
    ap.add_argument("--no-install", action="store_true",
                    help=f"do not pip-install {PEER_PACKAGE} when missing (jaxik rows only)")
    ap.add_argument("--out", default=str(_REPO / "benchmarks" / "out"))
    a = ap.parse_args(argv)
    n = 200 if a.quick else a.n
    robots = [r for r in a.robots.split(",") if r]

    rtb = ensure_peer(install=not a.no_install)
    rtb_version = importlib.metadata.version(PEER_PACKAGE) if rtb is not None else None
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    header = (f"jaxik {jaxik.__version__} ({Path(jaxik.__file__).parent}), jax {jax.__version__}, "
              f"numpy {np.__version__}, {PEER_PACKAGE} {rtb_version or 'not installed'}, "
              f"python {platform.python_version()}, {platform.machine()} "
              f"{platform.processor() or ''}, {os.cpu_count()} cpus, "
              f"load average {load[0]:.2f} at start, devices {jax.devices()}")
    print(header)
    if a.tol_sweep:
        if rtb is None:
            raise SystemExit(f"--tol-sweep needs {PEER_PACKAGE}")
        tol_sweep(rtb, a, robots)
        return

    single_cfg = jaxik.RECOMMENDED_CONFIG + "-STRICT"
    peer_desc = (f"ik_LM method=chan k={a.k:g} tol={a.tol:g} ilimit={a.ilimit} "
                 f"slimit={a.slimit} joint_limits=True")
    print(f"n={n} targets per robot (seed {a.seed}); jaxik config {single_cfg}, "
          f"seeds {jaxik.RECOMMENDED_SEEDS} / single start; peer {peer_desc}")
    print(f"success is re-checked with jaxik FK: pos <= {POS_TOL:g} m, rot <= {ROT_TOL:g} rad, "
          "limited joints in range")
    cols = [("robot", lambda r: r["robot"]), ("solver", lambda r: r["solver"]),
            ("reported %", lambda r: f"{r['reported']:.2f}"),
            ("verified %", lambda r: f"{r['verified']:.2f}"),
            ("solves/s", lambda r: f"{r['solves_per_s']:.0f}"),
            ("verified/s", lambda r: f"{r['verified_per_s']:.0f}"),
            ("run s", lambda r: f"{r['seconds']:.2f}"),
            ("1st call s", lambda r: "" if r["first_call_s"] is None
             else f"{r['first_call_s']:.2f}")]
    print(f"{'robot':15s} {'solver':34s} {'reported %':>10s} {'verified %':>10s} "
          f"{'solves/s':>9s} {'verified/s':>10s} {'run s':>7s} {'1st call s':>10s}")
    rows = []

    def emit(row):
        rows.append(row)
        fc = "" if row["first_call_s"] is None else f"{row['first_call_s']:.2f}"
        print(f"{row['robot']:15s} {row['solver']:34s} {row['reported']:10.2f} "
              f"{row['verified']:10.2f} {row['solves_per_s']:9.0f} "
              f"{row['verified_per_s']:10.0f} {row['seconds']:7.2f} {fc:>10s}", flush=True)

    def record(name, solver, chain, T, q, ok, dt, first=None, extra=""):
        chk = strict_check(chain, q, T, ok)
        emit(dict(robot=name, solver=solver, n=len(T), reported=100 * ok.mean(),
                  verified=100 * chk["verified"].mean(),
                  false_successes=int(np.sum(ok & ~chk["verified"])),
                  solves_per_s=len(T) / dt, verified_per_s=chk["verified"].sum() / dt,
                  seconds=dt, first_call_s=first, notes=extra))

    for name in robots:
        chain = jaxik.load_robot(name)
        T = np.asarray(jaxik.ee_poses(chain, chain.random_q((n,), seed=a.seed)))[:, 0]
        extra = [(x, f"jaxik {x}") for x in a.extra_seeds.split(",") if x]
        for seeds, label in [(jaxik.RECOMMENDED_SEEDS, f"jaxik {jaxik.RECOMMENDED_SEEDS}"),
                             (None, "jaxik single start")] + extra:
            res, first, dt = run_jaxik(chain, T, seeds, a.repeat)
            record(name, label, chain, T, np.asarray(res.q), np.asarray(res.success), dt, first,
                   f"{single_cfg}; mean iterations {np.mean(res.iterations):.1f}")
        if rtb is None:
            continue
        ets, robot, joints = build_peer(rtb, chain)
        fk_err = check_peer_fk(chain, ets, robot, joints)
        for api in [p for p in a.peer_apis.split(",") if p]:
            solver = {"ets": ets.ik_LM, "robot": robot.ik_LM}[api]
            q, ok, searches, iters, dt = run_peer(solver, T, len(joints), joints, chain.dof,
                                                  a.repeat, **peer_kwargs(a))
            record(name, f"rtb {'ETS' if api == 'ets' else 'Robot'}.ik_LM (python loop)", chain,
                   T, q, ok, dt, None,
                   f"{peer_desc}; fkine vs jaxik {fk_err:.1e}; mean searches "
                   f"{searches.mean():.2f}, mean iterations {iters.mean():.1f}")

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    fields = ["robot", "solver", "n", "reported", "verified", "false_successes",
              "solves_per_s", "verified_per_s", "seconds", "first_call_s", "notes"]
    with open(out / "peers.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in fields})
    md = [f"# jaxik vs roboticstoolbox-python ik_LM (n = {n} per robot)", "", header, "",
          f"- targets: `jaxik.ee_poses(chain, chain.random_q(({n},), seed={a.seed}))`",
          f"- jaxik: `solve_batch(chain, T, config=\"{single_cfg}\", "
          f"seeds=\"{jaxik.RECOMMENDED_SEEDS}\")` and the same without seeds (single start); "
          "'1st call s' includes compilation (and the seed bank), 'run s' is the fastest timed call after it",
          f"- peer: {peer_desc}, one call per target from a Python loop, single thread; robot "
          "built from jaxik's chain data as an `rtb.ETS`, fkine checked against "
          f"`jaxik.ee_poses` to {FK_CHECK_TOL:g}",
          f"- 'verified': reported success re-checked with jaxik FK (pos <= {POS_TOL:g} m, "
          f"rot <= {ROT_TOL:g} rad, limited joints in range); 'verified/s' = verified "
          "solves per second",
          f"- wall-clock timings, fastest of {max(a.repeat, 1)} timed pass(es), on the "
          "machine above (it may have been shared with other work: see the load average)", "",
          _fmt_table(rows, cols + [("false ok", lambda r: str(r["false_successes"])),
                                   ("notes", lambda r: r["notes"])]), ""]
    (out / "peers.md").write_text("\n".join(md))
    print(f"wrote {out / 'peers.csv'} and {out / 'peers.md'}")


if __name__ == "__main__":
    main()
