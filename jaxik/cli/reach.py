"""``jaxik reach`` (build a reachability map) and ``jaxik place`` (base placement).

    jaxik reach --robot ur5 --resolution 0.05 --directions 50 --out ur5.npz [--resume]
    jaxik reach --robot ur5 --out ur5.h5 --plot ur5.png
    jaxik place --map ur5.npz --tasks grasps.npz [--floor-z 0] [--plot placement.png]

``reach`` solves in a work folder beside the output (``<out>.work``): an interrupted build
(Ctrl-C, a scheduler's SIGTERM: exit status 130) keeps its finished chunks there, and the same
command with ``--resume`` continues it; the folder is removed once the map is written.
``place`` needs an ``.npz`` map (the HDF5 layout holds no joint values).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys

import numpy as np

from .model import add_model_args, load_model
from .solve import check_out_path
from .targets import load_targets
from .usage import int_at_least, number, positive, zero_based

__all__ = ["add_reach_parsers", "run_reach", "run_place", "REACH_FLAGS", "PLACE_FLAGS"]

#: library argument -> flag
REACH_FLAGS = {"resolution": "--resolution", "directions": "--directions", "rolls": "--rolls",
               "bounds": "--bounds", "strategy": "--seeds", "seed": "--seed",
               "chunk_size": "--chunk", "resume": "--resume", "z": "--plot-z"}
PLACE_FLAGS = {"task_poses": "--tasks", "candidates": "--candidates", "yaw_steps": "--yaw-steps",
               "cell": "--cell", "floor_z": "--floor-z", "angle_tol": "--angle-tol",
               "chain": "--map", "rmap": "--map", "seeds": "--seeds"}


def add_reach_parsers(subparsers) -> None:
    from ..reach import DEFAULT_STRATEGY

    r = subparsers.add_parser("reach", help="build a reachability map of a robot",
                              description=__doc__.split("\n\n")[0])
    add_model_args(r)
    r.add_argument("--resolution", type=positive, default=0.05, metavar="M",
                   help="voxel edge in metres (default 0.05)")
    r.add_argument("--directions", type=int_at_least(1), default=50, metavar="D",
                   help="approach directions per voxel, a Fibonacci sphere (default 50)")
    r.add_argument("--rolls", type=int_at_least(1), default=1, metavar="R",
                   help="rotations about each direction (default 1)")
    r.add_argument("--bounds", type=number, nargs=6, default=None,
                   metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   help="box of voxel centres, metres (default: the arm's reach)")
    r.add_argument("--seeds", metavar="STRATEGY", default=DEFAULT_STRATEGY,
                   help=f"multi-start strategy of each pose's IK (default {DEFAULT_STRATEGY!r})")
    r.add_argument("--seed", type=int_at_least(0), default=0, help="random restarts' seed")
    r.add_argument("--chunk", type=int_at_least(1), default=None, metavar="N",
                   help="poses per stream chunk, the unit written and resumed (default 65536)")
    r.add_argument("--out", metavar="FILE", required=True,
                   help="the map: .npz (every array; what 'jaxik place' reads) or .h5 "
                        "(Reuleaux's layout, needs h5py)")
    r.add_argument("--resume", action="store_true",
                   help="continue an interrupted build of the same --out")
    r.add_argument("--plot", metavar="PNG", default=None,
                   help="also draw index slices and a 3D view (needs matplotlib)")
    r.add_argument("--plot-z", type=number, nargs="+", default=None, metavar="Z",
                   help="with --plot: the heights (m) of the slices")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    r.set_defaults(func=run_reach, parser=r, flags=REACH_FLAGS)

    p = subparsers.add_parser("place", help="choose a base pose on the floor for task poses",
                              description="Base placement: inverse-map voting over floor "
                                          "poses, the best candidates confirmed by IK.")
    p.add_argument("--map", metavar="FILE", required=True, help="a map from 'jaxik reach' (.npz)")
    p.add_argument("--tasks", metavar="FILE", required=True,
                   help="task poses in the world frame (.npz / .npy / .csv / .parquet, as "
                        "'jaxik solve --targets')")
    p.add_argument("--floor-z", type=number, default=0.0, metavar="Z",
                   help="height of the floor the base stands on (default 0)")
    p.add_argument("--candidates", type=int_at_least(1), default=8, metavar="K",
                   help="best-voted bases confirmed by IK (default 8)")
    p.add_argument("--yaw-steps", type=int_at_least(1), default=36, metavar="N",
                   help="yaw bins per turn (default 36)")
    p.add_argument("--cell", type=positive, default=None, metavar="M",
                   help="floor cell edge in metres (default the map's resolution)")
    p.add_argument("--angle-tol", type=positive, default=None, metavar="RAD",
                   help="orientation tolerance of a vote (default the map's direction "
                        "spacing)")
    p.add_argument("--seeds", metavar="STRATEGY", default=None,
                   help="multi-start strategy of the confirming IK (default: the default "
                        "solver's 'restart:128')")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="confirming IK's seed")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="write the result (.npz: base, success, q, score grid)")
    p.add_argument("--plot", metavar="PNG", default=None, help="draw the score over the floor")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(func=run_place, parser=p, flags=PLACE_FLAGS)


def _check_png(path, flag):
    if not path.lower().endswith(".png"):
        raise ValueError(f"{flag} {path}: the picture is a .png file")
    try:
        check_out_path(path, kinds=(".png",))
    except ValueError as exc:
        raise ValueError(str(exc).replace("--out", flag, 1)) from None


def run_reach(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # the CLI is an application: it may choose
    from .. import reach, stream

    check_out_path(args.out, kinds=(".npz", ".h5"))
    if args.plot:
        _check_png(args.plot, "--plot")
    if args.plot_z and not args.plot:
        raise ValueError("--plot-z needs --plot PNG")
    if args.out.lower().endswith(".h5"):
        try:
            import h5py  # noqa: F401  (refused before hours of work, not after)
        except ImportError:
            raise ValueError(f"--out {args.out}: {reach.files.H5_MISSING}") from None
    chain = load_model(args)
    bounds = None if args.bounds is None else np.reshape(args.bounds, (2, 3))
    work = args.out + ".work"
    old = signal.getsignal(signal.SIGTERM)

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        m = reach.reachability_map(chain, args.resolution, args.directions, args.rolls, bounds,
                                   seed=args.seed, strategy=args.seeds, work_dir=work,
                                   resume=args.resume, progress=not args.quiet,
                                   chunk_size=args.chunk or reach.build.MAP_CHUNK)
    except KeyboardInterrupt:
        done = len(stream.part_paths(os.path.join(work, reach.build.RESULT_FILE)))
        print(f"\ninterrupted: {done} finished chunk(s) kept in {work}; run the same command "
              f"with --resume to continue", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old)
    if args.out.lower().endswith(".h5"):
        m.to_h5(args.out)
    else:
        m.to_npz(args.out)
    shutil.rmtree(work, ignore_errors=True)
    hit = m.index > 0
    print(f"robot {chain.name} ({chain.dof} dof): {m.n_voxels} voxels within "
          f"{m.reach:.3f} m x {m.samples_per_voxel} orientations = {m.n_poses} poses, "
          f"seeds {m.strategy}")
    print(f"reachable {int(m.reachable.sum())} poses ({100 * m.reachable.mean():.2f} %) in "
          f"{int(hit.sum())} voxels; FK re-check refused {m.false_claims} claimed solve(s)")
    print(f"time {m.seconds:.1f} s, {m.n_poses / max(m.seconds, 1e-9):,.0f} poses/s")
    print(f"wrote {args.out}")
    if args.plot:
        m.plot(args.plot, z=args.plot_z)
        print(f"wrote {args.plot}")
    return 0


def run_place(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from .. import reach
    from ..robots import load_robot

    if args.out:
        check_out_path(args.out, kinds=(".npz",))
    if args.plot:
        _check_png(args.plot, "--plot")
    if not args.map.lower().endswith(".npz"):
        raise ValueError(f"--map {args.map}: place reads the .npz map of 'jaxik reach --out "
                         f"FILE.npz' (the HDF5 layout holds no joint values)")
    if not os.path.exists(args.map):
        raise ValueError(f"--map {args.map}: no such file")
    try:
        m = reach.load(args.map)
    except ValueError as exc:
        raise ValueError(f"--map {exc}") from None
    try:
        T = load_targets(args.tasks)
    except ValueError as exc:
        raise ValueError(f"--tasks {zero_based(str(exc))}") from None
    try:
        chain = load_robot(m.chain_name)
    except ValueError as exc:
        raise ValueError(f"--map {args.map}: its robot {m.chain_name!r} is not bundled ({exc})") \
            from None
    bp = reach.base_placement(m, T, chain, floor_z=args.floor_z, candidates=args.candidates,
                              yaw_steps=args.yaw_steps, cell=args.cell,
                              angle_tol=args.angle_tol, seed=args.seed,
                              seeds=args.seeds)
    summary = dict(robot=chain.name, x=bp.x, y=bp.y, yaw=bp.yaw, floor_z=args.floor_z,
                   solved=bp.n_solved, tasks=len(T), base=bp.base.tolist(),
                   candidates=bp.candidates.tolist())
    if args.out:
        np.savez(args.out, base=bp.base, success=bp.success, q=bp.q, xs=bp.xs, ys=bp.ys,
                 yaws=bp.yaws, votes=bp.votes, candidates=bp.candidates)
    if args.plot:
        bp.plot(args.plot)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"robot {chain.name}: base at x {bp.x:.3f} m, y {bp.y:.3f} m, yaw "
          f"{np.degrees(bp.yaw):.1f} deg on z = {args.floor_z:g} m")
    print(f"solved {bp.n_solved} of {len(T)} task poses there (IK, each re-checked by FK); "
          f"{len(bp.candidates)} candidate bases confirmed")
    for path in (args.out, args.plot):
        if path:
            print(f"wrote {path}")
    return 0
