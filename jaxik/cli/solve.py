"""``jaxik solve``: batch IK from the command line.

    jaxik solve --robot pa10 --random 10000 --seed 0
    jaxik solve --robot pa10 --targets poses.csv --out solutions.csv --config "JPI-VJM(TM)"
    jaxik solve --urdf arm.urdf --base-link base --tip-link tool0 --targets poses.npz
    jaxik solve --urdf panda.urdf --tip-link panda_hand --srdf panda.srdf --world scene.json \
        --targets poses.npz --margin 0.01
    jaxik solve --robot pa10 --targets big.npz --out result.parquet --chunk 65536 [--resume]
    jaxik solve --robot pa10 --targets big.parquet --out result.parquet --distributed \
        --coordinator host0:1234 --num-processes 4 --process-id 0

Every option is checked before any work: a bad ``--out`` (unknown extension, missing or
unwritable directory) or ``--chunk`` (not a positive integer) is refused at once, with a
usage error naming the flag (exit status 2). Target rows in messages are counted from 0, as
the ``target`` column of the output.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from .collision import add_collision_args, collision_options, wants_collision_options
from .model import add_model_args, load_model
from .targets import FORMATS, load_targets
from .usage import int_at_least, zero_based

__all__ = ["add_solve_parser", "run_solve", "check_out_path", "read_targets", "FLAGS"]

#: library argument -> flag, for the messages of the library's own checks
FLAGS = {"T_target": "--targets", "config": "--config", "seeds": "--seeds",
         "chunk_size": "--chunk", "seed": "--seed", "max_iters": "--mni",
         "collision": "--collision", "world": "--world", "margin": "--margin"}


def add_solve_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "solve", help="inverse kinematics for many target poses",
        description=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1],
        epilog=FORMATS, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_args(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--random", type=int_at_least(1), metavar="N",
                     help="N targets from FK of random in-limit configurations")
    src.add_argument("--targets", metavar="FILE",
                     help="CSV / TXT / NPZ / NPY file of target poses (layouts below)")
    p.add_argument("--seed", type=int_at_least(0), default=0,
                   help="seed of --random and of random restarts (default 0)")
    p.add_argument("--out", metavar="FILE",
                   help="write solutions (.csv, .npz or .parquet, layouts below); --targets with "
                        "a .parquet --out streams the file chunk by chunk, resumable")
    p.add_argument("--config", default=None,
                   help='thesis-style key, e.g. "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60" or "THESIS" '
                        '(default: jaxik.DEFAULT_CONFIG, 1e-6 m / 1e-6 rad with restarts)')
    p.add_argument("--mni", type=int_at_least(1), default=None,
                   help="maximum number of iterations (of each trial with the default config)")
    p.add_argument("--strict", action="store_true",
                   help="deprecated, changes nothing with the default config (which already "
                        "judges success at 1e-6 m / 1e-6 rad, geodesic); with --config it "
                        "still sets that criterion: add the STRICT token to the key instead")
    p.add_argument("--restarts", type=int_at_least(0), default=0,
                   help="random restarts for unsuccessful targets (default config: trials after "
                        "the first, default 127)")
    p.add_argument("--seeds", metavar="STRATEGY", default=None,
                   help='multi-start strategy: "serial:K", "kdtree:K", "kdtree:K:parallel", '
                        '"parallel:K", "race:KEY1|KEY2", "stepwise:D", or a cascade "A,B" '
                        '(later stages only for targets still unsolved), e.g. '
                        '"kdtree:1,parallel:8,kdtree:10:parallel,parallel:32" (default: '
                        '"restart:128" with the default config, one start with --config)')
    p.add_argument("--chunk", type=int_at_least(1), default=None,
                   help="targets per compiled call (a positive integer; default 8192 with the "
                        "default config, 4096 otherwise); in a stream (.parquet --out) the "
                        "targets read, solved and written at a time (default 65536)")
    p.add_argument("--resume", action="store_true",
                   help="stream: continue an interrupted run into the same --out, solving only "
                        "the chunks not yet written")
    p.add_argument("--distributed", action="store_true",
                   help="stream: one of several processes (jax.distributed); solves its share "
                        "of --targets into FILE.process-<i>-of-<P>.parquet. Process ids come "
                        "from the options below or the launcher's environment")
    p.add_argument("--coordinator", metavar="HOST:PORT", default=None,
                   help="with --distributed: address of process 0 (default: "
                        "JAXIK_COORDINATOR / JAX_COORDINATOR_ADDRESS or the cluster's)")
    p.add_argument("--num-processes", type=int_at_least(1), default=None, metavar="P",
                   help="with --distributed: number of processes")
    p.add_argument("--process-id", type=int_at_least(0), default=None, metavar="I",
                   help="with --distributed: this process's id, 0 .. P-1")
    add_collision_args(p)
    p.add_argument("--float32", action="store_true", help="compute in float32")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--no-warm", action="store_true",
                   help="solve once (the time then includes compilation); by default the "
                        "targets are solved a second time to report warm solves/s")
    p.set_defaults(func=run_solve, parser=p, flags=FLAGS)
    return p


def check_out_path(path: str, kinds=(".csv", ".npz", ".parquet")) -> str:
    """Refuse an output path that cannot be written (``ValueError`` naming ``--out``), before
    any work; ``kinds``: the file name endings accepted."""
    if os.path.isdir(path):
        raise ValueError(f"--out {path}: is a directory")
    low = path.lower()
    if not low.endswith(tuple(kinds)):
        names = ", ".join(kinds[:-1]) + f" or {kinds[-1]}" if len(kinds) > 1 else kinds[0]
        raise ValueError(f"--out {path}: unknown file type (use a {names} file name)")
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
    elif path.lower().endswith(".parquet"):
        tmp = f"{path}.tmp-{os.getpid()}"
        try:
            df.reset_index().to_parquet(tmp, index=False)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
    else:
        df.to_csv(path, float_format="%.17g")


def run_solve(args) -> int:
    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)  # the CLI is an application: it may choose
    import jax.numpy as jnp

    from ..kinematics import fk
    import jaxik

    streaming = bool(args.out and args.targets and args.out.lower().endswith(".parquet"))
    if (args.resume or args.distributed) and not streaming:
        raise ValueError(f"{'--resume' if args.resume else '--distributed'} needs a stream: "
                         f"--targets FILE and --out FILE.parquet")
    if not args.distributed and (args.coordinator or args.num_processes is not None or
                                 args.process_id is not None):
        raise ValueError("--coordinator, --num-processes and --process-id need "
                         "--distributed")
    if args.strict:
        print("jaxik solve: --strict is deprecated: the default config already judges success "
              "at 1e-6 m / 1e-6 rad (geodesic); with --config add STRICT to the key",
              file=sys.stderr)
    if args.out:
        check_out_path(args.out)
    wants_collision = wants_collision_options(args)
    if streaming:
        return _run_stream(args, wants_collision)
    chain = load_model(args)
    collision = collision_options(args, chain) if wants_collision else {}
    dtype = np.float32 if args.float32 else np.float64
    if args.random is not None:
        q = chain.random_q(args.random, seed=args.seed)
        T = np.asarray(fk(chain, jnp.asarray(q, dtype)))
    else:
        T = read_targets(args.targets).astype(dtype)
    cfg, seeds, extra, default = _solve_options(args)

    def run():
        t0 = time.perf_counter()
        r = jaxik.solve_batch(chain, T, config=cfg, chunk_size=args.chunk, seed=args.seed,
                              progress=not args.quiet, seeds=seeds, **extra, **collision)
        jax.block_until_ready(r)
        return r, time.perf_counter() - t0

    raw, dt_first = run()
    dt_warm = None if args.no_warm else run()[1]
    res = raw
    df = res.to_dataframe(joint_names=chain.active_joint_names)
    n = len(T)
    it = df["iterations"].to_numpy()
    name = "default (jaxik.DEFAULT_CONFIG)" if default else cfg.name
    shown = seeds or (jaxik.DEFAULT_SEEDS if default else None)
    print(f"robot {chain.name} ({chain.dof} dof), {n} targets, config {name}"
          f"{f', seeds {shown}' if shown else ''}, success at "
          f"{float(np.asarray(cfg.pos_tol)):.3g} m / {float(np.asarray(cfg.rot_tol)):.3g} rad "
          f"({cfg.criterion} criterion)")
    if collision:
        print(f"collision: {collision['collision']!r}, world {collision['world']!r}, margin "
              f"{collision['margin']:g} m")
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
            raise SystemExit(f"error: cannot write --out {args.out}: {exc}") from None
        print(f"wrote {args.out}")
    return 0


def read_targets(path: str) -> np.ndarray:
    """``--targets FILE`` as poses ``(N, 4, 4)``, checked as :func:`jaxik.solve` checks its
    targets (rigid transforms up to 1e-4); a ``ValueError`` naming ``--targets`` and the first
    bad row (0-based, the ``target`` column of the output) otherwise."""
    from ..solvers.inputs import check_targets

    try:
        T = load_targets(path)
    except ValueError as exc:
        raise ValueError(f"--targets {exc}") from None
    try:
        check_targets(T, "--targets")
    except ValueError as exc:
        raise ValueError(zero_based(str(exc))) from None
    return T


def _process_out(path: str, index: int, count: int) -> str:
    """``result.parquet`` -> ``result.process-00001-of-00004.parquet`` (several processes)."""
    if count == 1:
        return path
    return f"{path[:-len('.parquet')]}.process-{index:05d}-of-{count:05d}.parquet"


def _solve_options(args):
    """``(config, seeds, extra solve arguments, default config?)`` from the options."""
    import jaxik
    from ..solvers import make_config

    over = {}
    if args.mni is not None:
        over["max_iters"] = args.mni
    default = args.config is None
    if args.strict and not default:  # deprecated; the default config is already strict
        over.update(criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6)
    try:
        cfg = jaxik.DEFAULT_CONFIG.replace(**over) if default else make_config(args.config,
                                                                                **over)
    except ValueError as exc:
        if default:
            raise
        raise ValueError(f"--config {args.config}: {exc}") from None
    if default and args.float32:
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
            seeds = f"serial:{args.restarts + 1}"
            extra["iters_per_trial"] = int(np.asarray(cfg.max_iters))
    return cfg, seeds, extra, default


def _run_stream(args, wants_collision: bool) -> int:
    """``--targets FILE --out FILE.parquet``: :func:`jaxik.stream.solve_stream` (the collision
    model, world and margin are solve arguments: the resume manifest compares them)."""
    import signal

    from .. import distributed, stream

    index, count = 0, 1
    if args.distributed:
        index, count = distributed.initialize(args.coordinator, args.num_processes,
                                              args.process_id)
    chain = load_model(args)
    cfg, seeds, extra, default = _solve_options(args)
    collision = collision_options(args, chain) if wants_collision else {}
    chunk = args.chunk or stream.STREAM_CHUNK
    try:
        with stream.open_targets(args.targets) as r:
            n = len(r)
    except ValueError as exc:
        raise ValueError(f"--targets {zero_based(str(exc))}") from None
    share = distributed.process_share(n, chunk, index=index, count=count)
    out = _process_out(args.out, index, count)
    if count > 1:
        print(f"process {index} of {count}: targets {share[0]}:{share[1]} of {n} -> {out}")
    old = signal.getsignal(signal.SIGTERM)

    def stop(signum, frame):  # a scheduler's SIGTERM stops like Ctrl-C: finished chunks stay
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        summary = stream.solve_stream(
            chain, args.targets, out, chunk_size=chunk, resume=args.resume,
            progress=not args.quiet, share=share,
            dtype=np.float32 if args.float32 else np.float64, config=cfg, seed=args.seed,
            seeds=seeds, **extra, **collision)
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith(str(args.targets)):  # a bad row of the file (the reader counts from 1)
            raise ValueError(f"--targets {zero_based(msg)}") from None
        raise
    except KeyboardInterrupt:
        done = len(stream.part_paths(out))
        print(f"\ninterrupted: {done} finished chunk(s) kept in {out}.parts; run the same "
              f"command with --resume to continue", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old)
    m = summary["n"]
    name = "default (jaxik.DEFAULT_CONFIG)" if default else cfg.name
    print(f"robot {chain.name} ({chain.dof} dof), {m} targets in {summary['chunks']} chunk(s) "
          f"of {chunk}, config {name}"
          f"{f', seeds {seeds}' if seeds else ''}")
    if collision:
        print(f"collision: {collision['collision']!r}, world {collision['world']!r}, margin "
              f"{collision['margin']:g} m")
    if summary["skipped"]:
        print(f"resumed: {summary['skipped']} chunk(s) were already written")
    print(f"success {100 * summary['solved'] / max(m, 1):.2f} %")
    if summary["seconds"] > 0 and summary["new"] > 0:
        print(f"time {summary['seconds']:.2f} s (compilation included), "
              f"{summary['new'] / summary['seconds']:,.0f} solves/s")
    print(f"wrote {out}")
    return 0
