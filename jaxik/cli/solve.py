"""``jaxik solve``: batch IK from the command line.

    jaxik solve --robot pa10 --random 10000 --seed 0
    jaxik solve --robot pa10 --targets poses.csv --out solutions.csv --config "JPI-VJM(TM)"
    jaxik solve --urdf arm.urdf --base-link base --tip-link tool0 --targets poses.npz

Every option is checked before any work: a bad ``--out`` (unknown extension, missing or
unwritable directory) or ``--chunk`` (not a positive integer) is refused at once.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from .model import add_model_args, load_model
from .targets import FORMATS, load_targets

__all__ = ["add_solve_parser", "run_solve", "check_out_path"]


def _int_at_least(lo: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}")
        return v

    parse.__name__ = f"integer >= {lo}"
    return parse


def add_solve_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "solve", help="inverse kinematics for many target poses",
        description=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1],
        epilog=FORMATS, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_args(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--random", type=_int_at_least(1), metavar="N",
                     help="N targets from FK of random in-limit configurations")
    src.add_argument("--targets", metavar="FILE",
                     help="CSV / TXT / NPZ / NPY file of target poses (layouts below)")
    p.add_argument("--seed", type=_int_at_least(0), default=0,
                   help="seed of --random and of random restarts (default 0)")
    p.add_argument("--out", metavar="FILE", help="write solutions (.csv or .npz, layouts below)")
    p.add_argument("--config", default=None,
                   help='thesis-style key, e.g. "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60" or "THESIS" '
                        '(default: jaxik.DEFAULT_CONFIG, 1e-6 m / 1e-6 rad with restarts)')
    p.add_argument("--mni", type=_int_at_least(1), default=None,
                   help="maximum number of iterations (of each trial with the default config)")
    p.add_argument("--strict", action="store_true",
                   help="strict success: position <= 1e-6 m and rotation <= 1e-6 rad")
    p.add_argument("--restarts", type=_int_at_least(0), default=0,
                   help="random restarts for unsuccessful targets (default config: trials after "
                        "the first, default 127)")
    p.add_argument("--seeds", metavar="STRATEGY", default=None,
                   help='multi-start strategy: "serial:K", "kdtree:K", "kdtree:K:parallel", '
                        '"parallel:K", "race:KEY1|KEY2", "stepwise:D", or a cascade "A,B" '
                        '(later stages only for targets still unsolved), e.g. '
                        '"kdtree:1,parallel:8,kdtree:10:parallel,parallel:32" (default: '
                        '"restart:128" with the default config, one start with --config)')
    p.add_argument("--chunk", type=_int_at_least(1), default=None,
                   help="targets per compiled call (a positive integer; default 8192 with the "
                        "default config, 4096 otherwise)")
    p.add_argument("--float32", action="store_true", help="compute in float32")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--no-warm", action="store_true",
                   help="solve once (the time then includes compilation); by default the "
                        "targets are solved a second time to report warm solves/s")
    p.set_defaults(func=run_solve)
    return p


def check_out_path(path: str) -> str:
    """Refuse an output path that cannot be written (``ValueError``), before any work."""
    if os.path.isdir(path):
        raise ValueError(f"--out {path}: is a directory")
    low = path.lower()
    if not (low.endswith(".csv") or low.endswith(".npz")):
        raise ValueError(f"--out {path}: unknown file type (use a .csv or .npz file name)")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"--out {path}: directory {folder} does not exist")
    try:  # a real probe: permissions, read-only file systems, ...
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".jaxik-out-", delete=True):
            pass
        if os.path.exists(path) and not os.access(path, os.W_OK):
            raise PermissionError(f"{path} is not writable")
    except OSError as exc:
        raise ValueError(f"--out {path}: cannot write there ({exc})") from None
    return path


def _write(path: str, chain, res, T) -> None:
    names = list(chain.active_joint_names)
    df = res.to_dataframe(joint_names=names)
    if path.lower().endswith(".npz"):
        cols = {c: (df[c].to_numpy().astype(str) if c == "status" else df[c].to_numpy())
                for c in df.columns if not c.startswith("q_")}
        np.savez(path, q=np.asarray(res.q).reshape(-1, len(names)),
                 joint_names=np.asarray(names), T=np.asarray(T), **cols)
    else:
        df.to_csv(path, float_format="%.17g")


def run_solve(args) -> int:
    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)  # the CLI is an application: it may choose
    import jax.numpy as jnp

    from ..kinematics import fk
    import jaxik
    from ..solvers import make_config

    try:
        if args.out:
            check_out_path(args.out)
        chain = load_model(args)
        dtype = np.float32 if args.float32 else np.float64
        if args.random is not None:
            q = chain.random_q(args.random, seed=args.seed)
            T = np.asarray(fk(chain, jnp.asarray(q, dtype)))
        else:
            T = load_targets(args.targets).astype(dtype)
        over = {}
        if args.mni is not None:
            over["max_iters"] = args.mni
        if args.strict:
            over.update(criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6)
        default = args.config is None
        cfg = jaxik.DEFAULT_CONFIG.replace(**over) if default else \
            make_config(args.config, **over)
        if default and args.float32 and not args.strict:
            from ..solvers.lm import FLOAT32_TOLERANCES
            cfg = cfg.replace(pos_tol=FLOAT32_TOLERANCES[0], rot_tol=FLOAT32_TOLERANCES[1])
        seeds, extra = args.seeds, {}
        if args.restarts:
            if seeds:
                raise ValueError("--restarts and --seeds cannot be combined: --seeds decides "
                                 "the starting points")
            if default:
                seeds = f"restart:{args.restarts + 1}"
            else:
                # q0, then up to K random starts of the full MNI each, for the unsolved targets
                seeds = f"serial:{args.restarts + 1}"
                extra["iters_per_trial"] = int(np.asarray(cfg.max_iters))

        def run():
            t0 = time.perf_counter()
            r = jaxik.solve_batch(chain, T, config=cfg, chunk_size=args.chunk, seed=args.seed,
                                  progress=not args.quiet, seeds=seeds, **extra)
            jax.block_until_ready(r)
            return r, time.perf_counter() - t0

        raw, dt_first = run()
        dt_warm = None if args.no_warm else run()[1]
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    res = raw
    df = res.to_dataframe(joint_names=chain.active_joint_names)
    n = len(T)
    it = df["iterations"].to_numpy()
    name = "default (jaxik.DEFAULT_CONFIG)" if default else cfg.name
    shown = seeds or (jaxik.DEFAULT_SEEDS if default else None)
    print(f"robot {chain.name} ({chain.dof} dof), {n} targets, config {name}"
          f"{' (strict)' if args.strict else ''}"
          f"{f', seeds {shown}' if shown else ''}, success at "
          f"{float(np.asarray(cfg.pos_tol)):.3g} m / {float(np.asarray(cfg.rot_tol)):.3g} rad "
          f"({cfg.criterion} criterion)")
    print(f"success {100 * df['success'].mean():.2f} %  (pose reached "
          f"{100 * df['reached'].mean():.2f} %, in range {100 * df['in_range'].mean():.2f} %)")
    if dt_warm is None:
        print(f"time {dt_first:.2f} s incl. compilation, {n / dt_first:,.0f} solves/s")
    else:
        print(f"first call {dt_first:.2f} s (compilation included)")
        print(f"warm {dt_warm:.3f} s, {n / dt_warm:,.0f} solves/s")
    print(f"iterations mean {it.mean():.1f}, median {np.median(it):.0f}, max {it.max()}")
    ok = df["success"].to_numpy()
    if ok.any():
        print(f"errors of successful solves: position max {df['pos_err'][ok].max():.3g} m, "
              f"rotation max {np.degrees(df['rot_err'][ok].max()):.3g} deg")
    counts = df["status"].value_counts()
    print("status: " + ", ".join(f"{name} {k}" for name, k in counts.sort_index().items()))
    if args.out:
        try:
            _write(args.out, chain, res, T)
        except (ValueError, OSError) as exc:
            raise SystemExit(f"error: {exc}") from None
        print(f"wrote {args.out}")
    return 0
