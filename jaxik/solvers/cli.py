"""``jaxik solve``: batch IK from the command line.

    jaxik solve --robot pa10 --random 10000 --seed 0
    jaxik solve --robot pa10 --targets poses.csv --out solutions.csv --config "JPI-VJM(TM)"

Target files: ``.npz`` / ``.npy`` holding an array of 4x4 poses ``(N, 4, 4)`` (npz key ``T``,
``poses`` or ``targets``, or its only array) or of rows ``(N, 7)`` / ``(N, 16)``; ``.csv``
with 16 columns (row-major 4x4) or 7 columns ``x y z qw qx qy qz`` (unit quaternion, scalar
first), an optional header line. Output (``--out``): ``.csv`` or ``.npz`` with the joint
values, success, reached, in_range, position / rotation errors, iterations and status.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

__all__ = ["add_solve_parser", "run_solve", "load_targets", "quat_to_matrix"]


def add_solve_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("solve", help="inverse kinematics for many target poses",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", required=True, help="bundled robot name (see `jaxik robots`)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--random", type=int, metavar="N",
                     help="N targets from FK of random in-limit configurations")
    src.add_argument("--targets", metavar="FILE", help="CSV / NPZ / NPY file of target poses")
    p.add_argument("--seed", type=int, default=0, help="seed of --random (default 0)")
    p.add_argument("--out", metavar="FILE", help="write solutions (.csv or .npz)")
    p.add_argument("--config", default=None,
                   help='thesis-style key, e.g. "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60" (default)')
    p.add_argument("--mni", type=int, default=None, help="maximum number of iterations")
    p.add_argument("--strict", action="store_true",
                   help="strict success: position <= 1e-6 m and rotation <= 1e-6 rad")
    p.add_argument("--restarts", type=int, default=0,
                   help="random restarts for unsuccessful targets")
    p.add_argument("--seeds", metavar="STRATEGY", default=None,
                   help='multi-start strategy: "serial:K", "kdtree:K", "kdtree:K:parallel", '
                        '"parallel:K", "race:KEY1|KEY2", "stepwise:D", or a cascade "A,B" '
                        '(later stages only for targets still unsolved), e.g. '
                        '"kdtree:1,parallel:8,kdtree:10:parallel,parallel:32" (default: one start)')
    p.add_argument("--chunk", type=int, default=4096, help="lanes per device batch")
    p.add_argument("--float32", action="store_true", help="compute in float32")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run_solve)
    return p


def quat_to_matrix(xyz_wxyz: np.ndarray) -> np.ndarray:
    """(N, 7) rows ``x y z qw qx qy qz`` -> (N, 4, 4) poses (quaternion normalised)."""
    p, qv = xyz_wxyz[:, :3], xyz_wxyz[:, 3:]
    n = np.linalg.norm(qv, axis=1, keepdims=True)
    if np.any(n < 1e-9):
        i = int(np.argmax(n[:, 0] < 1e-9))
        raise ValueError(f"row {i}: the quaternion has zero norm")
    w, x, y, z = (qv / n).T
    R = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    T = np.zeros((len(p), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def _rows_to_poses(A: np.ndarray, what: str) -> np.ndarray:
    if A.ndim == 3 and A.shape[1:] == (4, 4):
        return A.astype(np.float64)
    if A.ndim == 2 and A.shape[1] == 16:
        return A.reshape(-1, 4, 4).astype(np.float64)
    if A.ndim == 2 and A.shape[1] == 7:
        return quat_to_matrix(A.astype(np.float64))
    raise ValueError(f"{what}: expected (N, 4, 4) poses or rows of 16 (row-major 4x4) or 7 "
                     f"(x y z qw qx qy qz) values, got an array of shape {A.shape}")


def load_targets(path: str) -> np.ndarray:
    """Read target poses from a CSV / NPZ / NPY file (see module docstring)."""
    low = path.lower()
    try:
        if low.endswith(".npz"):
            with np.load(path) as z:
                keys = [k for k in ("T", "poses", "targets") if k in z.files]
                if not keys and len(z.files) != 1:
                    raise ValueError(f"{path}: npz must hold an array named T, poses or "
                                     f"targets (or a single array); found {z.files}")
                A = z[keys[0] if keys else z.files[0]]
        elif low.endswith(".npy"):
            A = np.load(path)
        elif low.endswith(".csv") or low.endswith(".txt"):
            with open(path) as f:
                lines = [ln for ln in f.read().splitlines() if ln.strip()]
            if lines and any(c.isalpha() for c in lines[0].replace("e", "").replace("E", "")):
                lines = lines[1:]  # header
            rows = []
            for i, ln in enumerate(lines):
                try:
                    rows.append([float(v) for v in ln.replace(";", ",").split(",")])
                except ValueError:
                    raise ValueError(f"{path}: line {i + 1} is not a row of numbers: "
                                     f"{ln[:60]!r}") from None
            if not rows:
                raise ValueError(f"{path}: no target rows")
            if len({len(r) for r in rows}) != 1:
                raise ValueError(f"{path}: rows have different numbers of columns")
            A = np.asarray(rows)
        else:
            raise ValueError(f"{path}: unknown file type (use .csv, .npz or .npy)")
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    return _rows_to_poses(np.asarray(A), path)


def _write(path: str, chain, res, T) -> None:
    names = list(chain.active_joint_names)
    cols = dict(success=res.success.astype(int), reached=res.reached.astype(int),
                in_range=res.in_range.astype(int), pos_err=res.pos_err, rot_err=res.rot_err,
                iterations=res.iterations, status=res.status)
    if path.lower().endswith(".npz"):
        np.savez(path, q=res.q, joint_names=np.asarray(names), T=T, **cols)
        return
    if not path.lower().endswith(".csv"):
        raise ValueError(f"--out {path}: use a .csv or .npz file name")
    header = names + list(cols)
    data = np.column_stack([res.q] + [np.asarray(v, float) for v in cols.values()])
    fmt = ["%.17g"] * len(names) + ["%d", "%d", "%d", "%.6e", "%.6e", "%d", "%d"]
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt=fmt)


def run_solve(args) -> int:
    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)  # the CLI is an application: it may choose
    import jax.numpy as jnp

    import jaxik
    from .batch import solve_batch
    from .config import make_config
    from .driver import Status

    try:
        chain = jaxik.load_robot(args.robot)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}")
    dtype = np.float32 if args.float32 else np.float64
    if args.random is not None:
        if args.random < 1:
            raise SystemExit("error: --random N needs N >= 1")
        q = chain.random_q(args.random, seed=args.seed)
        T = np.asarray(jaxik.fk(chain, jnp.asarray(q, dtype)))
    else:
        try:
            T = load_targets(args.targets).astype(dtype)
        except ValueError as exc:
            raise SystemExit(f"error: {exc}")
    over = {}
    if args.mni is not None:
        over["max_iters"] = args.mni
    if args.strict:
        over.update(criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6)
    try:
        cfg = make_config(args.config, **over)
        t0 = time.perf_counter()
        res = solve_batch(chain, T, config=cfg, chunk_size=args.chunk, restarts=args.restarts,
                          seed=args.seed, progress=not args.quiet, seeds=args.seeds)
        dt = time.perf_counter() - t0
    except ValueError as exc:
        raise SystemExit(f"error: {exc}")
    n = len(T)
    it = res.iterations
    codes, counts = np.unique(res.status, return_counts=True)
    print(f"robot {chain.name} ({chain.dof} dof), {n} targets, config {cfg.name}"
          f"{' (strict)' if args.strict else ''}"
          f"{f', seeds {res.strategy}' if args.seeds else ''}")
    print(f"success {100 * res.success.mean():.2f} %  (pose reached {100 * res.reached.mean():.2f}"
          f" %, in range {100 * res.in_range.mean():.2f} %)")
    print(f"time {dt:.2f} s incl. compilation, {n / dt:,.0f} solves/s")
    print(f"iterations mean {it.mean():.1f}, median {np.median(it):.0f}, max {it.max()}")
    ok = res.success
    if ok.any():
        print(f"errors of successful solves: position max {res.pos_err[ok].max():.3g} m, "
              f"rotation max {np.degrees(res.rot_err[ok].max()):.3g} deg")
    print("status: " + ", ".join(f"{Status.names.get(int(c), c)} {k}" for c, k in
                                 zip(codes, counts)))
    if args.out:
        try:
            _write(args.out, chain, res, T)
        except (ValueError, OSError) as exc:
            raise SystemExit(f"error: {exc}")
        print(f"wrote {args.out}")
    return 0


def main(argv=None) -> int:  # standalone use: python -m jaxik.solvers.cli solve ...
    ap = argparse.ArgumentParser(prog="jaxik")
    sub = ap.add_subparsers(dest="cmd", required=True)
    add_solve_parser(sub)
    args = ap.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
