"""``jaxik track`` and ``jaxik generate``: joint trajectories from the command line.

* ``jaxik track --robot pr2_left_arm --poses path.csv --dt 0.01 --out joints.csv``: follow an
  end-effector path (trajectory projection, :func:`jaxik.control.track`). ``--poses`` is one
  path (CSV: one pose per line, 16 or 7 columns as for ``jaxik solve --targets``; ``.npy`` /
  ``.npz``: ``(S, 4, 4)``, ``(S, 16)``, ``(S, 7)`` or a batch ``(B, S, 4, 4)``);
* ``jaxik generate --robot pr2_left_arm --target "x,y,z,qw,qx,qy,qz" --q0 ... --dt 0.01
  --qdot-max 1 --qddot-max 100 --out joints.csv``: a feasible trajectory to a goal pose
  (:func:`jaxik.control.generate`); ``--targets FILE`` gives a batch of goals.

``--q0`` takes joint values (``--deg`` for degrees) or a posture name (``writing``,
``praying`` for the PR2 arms); default: the joint mid-range. The output CSV is the
:meth:`jaxik.control.Trajectory.to_dataframe` table (``t``, joints, speeds, accelerations,
pose errors, a ``trajectory`` column for batches); ``.npz`` stores the arrays. Batches run in
chunks of ``--chunk`` trajectories with a progress line per chunk on stderr. ``track`` writes
the joint rates a controller sends at each sample (within ``--qdot-max``).

Every input is checked before any work and a refused one is a usage error naming its flag
(exit status 2): the numbers, ``--out``, the model, the poses (rigid transforms, as
``jaxik solve`` requires of its targets; the first bad row named counted from 0), ``--q0``
(within the joint limits) and ``--ee``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from .model import add_model_args, load_model
from .usage import int_at_least, non_negative, positive, zero_based

__all__ = ["add_control_parsers", "run_track", "run_generate", "FLAGS"]

#: library argument -> flag, for the messages of the library's own checks
FLAGS = {"poses": "--poses", "T_target": "--target", "q0": "--q0", "dt": "--dt",
         "qdot_max": "--qdot-max", "qddot_max": "--qddot-max", "ee": "--ee",
         "order": "--order", "relative": "--relative", "metric": "--metric",
         "inverse": "--inverse", "joint_map": "--joint-map", "objective": "--objective",
         "gain": "--gain", "damping": "--damping", "max_duration": "--max-duration"}

_PATHS = """\
path files (--poses FILE), poses in metres and the robot's base frame, one sample every --dt:
  .csv / .txt  one pose per line, values separated by commas, an optional header line;
               16 columns (the row-major 4x4 pose) or 7 (x,y,z,qw,qx,qy,qz, scalar first)
  .npy / .npz  (S, 4, 4), (S, 16) or (S, 7) for one path, (B, S, 4, 4) for a batch of B
               paths (npz: an array named poses, T or path, or the file's first array)
  With --relative base/tool the poses are offsets from the start pose (the first sample
  should then be the identity). Rotations within 1e-4 of orthonormal are accepted and
  re-orthonormalised; rows are counted from 0 in messages.
"""

_OUTPUT = """\
output (--out FILE):
  .csv  the Trajectory.to_dataframe table: t, <joint> values, <joint>_dot speeds and
        <joint>_ddot accelerations, pos_err (m), rot_err (rad), locked; a leading
        trajectory column for a batch
  .npz  the arrays t, q, qdot, qddot, pos_err, rot_err, locked, success, status, steps,
        duration and joint_names
"""


def _common(p, limits_required=False):
    add_model_args(p)
    p.add_argument("--q0", default=None,
                   help="start joints, dof values separated by spaces or commas, or a posture "
                        "name (writing, praying: PR2 arms); default the joint mid-range. Must "
                        "lie within the joint limits")
    p.add_argument("--deg", action="store_true",
                   help="revolute joint values in --q0 are degrees (prismatic ones metres)")
    p.add_argument("--dt", type=positive, required=True, help="sample time (s), > 0")
    none = "required" if limits_required else "default none"
    p.add_argument("--qdot-max", type=positive, default=None, required=limits_required,
                   help=f"joint speed limit (rad/s or m/s), > 0; {none}")
    p.add_argument("--qddot-max", type=positive, default=None, required=limits_required,
                   help=f"joint acceleration limit (rad/s^2 or m/s^2), > 0; {none}")
    p.add_argument("--ee", default=0,
                   help="the end-effector that follows the poses: index or name (trees); "
                        "default 0")
    p.add_argument("--inverse", default="JPI",
                   help="inverse of the error Jacobian: JPI (pseudo-inverse, default), DLS "
                        "(constant damping) or DLS(ADF) (adaptive damping)")
    p.add_argument("--damping", type=non_negative, default=0.01,
                   help="damping factor lambda of DLS (start value of DLS(ADF)), >= 0; "
                        "default 0.01")
    p.add_argument("--joint-map", default="none",
                   help="joint-space map: none (default) or VJM(TM) (trigonometric virtual "
                        "joints)")
    p.add_argument("--objective", default=None,
                   help="null-space objective of a redundant arm: zghal or midrange; default "
                        "none")
    p.add_argument("--metric", default="DiCaCo+AxInPr(ijk)",
                   help="pose-error metric key (default DiCaCo+AxInPr(ijk))")
    p.add_argument("--gain", type=positive, default=None,
                   help="error gain k of the first-order law (1/s), > 0; default 1/dt")
    p.add_argument("--order", type=int, choices=(1, 2), default=1,
                   help="control law: 1 first order (eq. 3.59, default), 2 second order "
                        "(eq. 3.68)")
    p.add_argument("--chunk", type=int_at_least(1), default=256,
                   help="trajectories per compiled call, an integer >= 1 (default 256)")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="output file, .csv or .npz (layouts below); checked before any work")
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines on stderr")


def add_control_parsers(subparsers) -> None:
    raw = argparse.RawDescriptionHelpFormatter
    t = subparsers.add_parser(
        "track", help="follow an end-effector path (trajectory projection)",
        description="Follow an end-effector path sampled every --dt seconds from the start\n"
                    "joints --q0 (jaxik.control.track). The joint speeds written are the rates\n"
                    "a controller sends at each sample, within --qdot-max.",
        epilog=_PATHS + "\n" + _OUTPUT, formatter_class=raw)
    _common(t)
    t.add_argument("--poses", required=True, metavar="FILE",
                   help="the end-effector path: a .csv/.txt file with one pose per line (16 "
                        "values, row-major 4x4, or 7: x,y,z,qw,qx,qy,qz) or a .npy/.npz array "
                        "(S, 4, 4), (S, 16), (S, 7) or a batch (B, S, 4, 4); layouts below")
    t.add_argument("--relative", choices=("no", "base", "tool"), default="no",
                   help="path relative to the start pose: offsets in base axes, or in the "
                        "start end-effector frame (default: absolute poses)")
    t.set_defaults(func=run_track, parser=t, flags=FLAGS)
    g = subparsers.add_parser(
        "generate", help="feasible joint trajectory to a goal pose",
        description="A joint trajectory from --q0 (at rest) to a goal pose within --qdot-max\n"
                    "and --qddot-max (jaxik.control.generate).",
        epilog=_OUTPUT, formatter_class=raw)
    _common(g, limits_required=True)
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--target", help="goal pose: x,y,z,qw,qx,qy,qz or 16 row-major values")
    src.add_argument("--targets", metavar="FILE",
                     help="a batch of goal poses, one trajectory each (files as for jaxik "
                          "solve --targets)")
    g.add_argument("--max-duration", type=positive, default=10.0,
                   help="the samples cover this time (s), > 0; default 10")
    g.set_defaults(func=run_generate, parser=g, flags=dict(FLAGS, T_target="--target"))


def _q0(args, chain):
    """``--q0`` as joint values (``--deg``: revolute ones in degrees), checked against the
    joint limits (:func:`jaxik.control.api.check_start`)."""
    from ..control.api import check_start

    if args.q0 is None:
        q = chain.midrange()
    else:
        text = args.q0.strip()
        if text and text[0].isalpha():
            from ..robots import posture
            try:
                q = posture(chain.name, text)
            except ValueError as exc:
                raise ValueError(f"--q0: {exc}") from None
        else:
            try:
                q = np.asarray([float(v) for v in text.replace(",", " ").split()])
            except ValueError:
                raise ValueError(f"--q0 must be {chain.dof} numbers or a posture name, got "
                                 f"{args.q0!r}") from None
            if q.shape != (chain.dof,):
                raise ValueError(f"--q0 has {q.size} values, robot {chain.name!r} has "
                                 f"{chain.dof} joints ({', '.join(chain.active_joint_names)})")
            if args.deg:
                rev = np.array([k == "revolute" for k in chain.active_kinds])
                q = np.where(rev, np.radians(q), q)
    return np.asarray(check_start(chain, q, "--q0"))


def _ee(args, chain):
    try:
        return chain.ee_index(args.ee)
    except ValueError as exc:
        raise ValueError(f"--ee: {exc}") from None


def _config(args):
    from ..control import ControlConfig
    from .usage import flag_message
    try:
        return ControlConfig(metric=args.metric, inverse=args.inverse, joint_map=args.joint_map,
                             objective=args.objective, gain=args.gain, damping=args.damping)
    except ValueError as exc:
        raise ValueError(flag_message(exc, FLAGS, default="--metric")) from None


def _checked(T, flag):
    """Poses checked as the library checks them, the first bad one named by its 0-based row
    (or path and sample of a batch)."""
    from ..solvers.inputs import check_targets
    try:
        check_targets(T, flag)
    except ValueError as exc:
        raise ValueError(zero_based(str(exc))) from None
    return T


def _read_paths(path):
    from .targets import np_load, load_targets, quat_to_matrix
    low = str(path).lower()
    try:
        if os.path.isdir(path):
            raise ValueError(f"{path}: is a directory, not a file of poses")
        if low.endswith((".npy", ".npz")):
            z = np_load(path)
            if hasattr(z, "files"):
                with z:
                    key = next((k for k in ("poses", "T", "path") if k in z.files), z.files[0])
                    A = np.asarray(z[key], float)
            else:
                A = np.asarray(z, float)
            if A.ndim == 2 and A.shape[1] == 7:
                A = quat_to_matrix(A)
            elif A.ndim == 2 and A.shape[1] == 16:
                A = A.reshape(-1, 4, 4)
            if A.shape[-2:] != (4, 4) or A.ndim not in (3, 4):
                raise ValueError(f"{path}: expected (S, 4, 4) or (B, S, 4, 4) poses, got "
                                 f"{A.shape}")
        else:
            A = load_targets(path)
    except ValueError as exc:
        raise ValueError(f"--poses: {zero_based(str(exc))}") from None
    except OSError as exc:
        raise ValueError(f"--poses: {exc}") from None
    if A.shape[-3] < 2:
        raise ValueError(f"--poses {path}: a path needs at least 2 samples, got {A.shape[-3]}")
    return _checked(A, "--poses")


def _chunks(n, size):
    size = max(1, int(size))
    return [(i, min(n, i + size)) for i in range(0, n, size)]


def _progress(args, done, total, t0):
    if not args.quiet and total > 1:
        rate = done / max(time.perf_counter() - t0, 1e-9)
        print(f"[jaxik] {done}/{total} trajectories ({rate:.1f}/s)", file=sys.stderr, flush=True)


def _write(path, trs, chain):
    import jax
    tr = trs[0] if len(trs) == 1 else jax.tree_util.tree_map(
        lambda *xs: np.concatenate([np.asarray(x) for x in xs], 0), *trs)
    if str(path).lower().endswith(".npz"):
        np.savez(path, t=np.asarray(tr.t), q=np.asarray(tr.q), qdot=np.asarray(tr.qdot),
                 qddot=np.asarray(tr.qddot), pos_err=np.asarray(tr.pos_err),
                 rot_err=np.asarray(tr.rot_err), locked=np.asarray(tr.locked),
                 success=np.asarray(tr.success), status=np.asarray(tr.status),
                 steps=np.asarray(tr.steps), duration=np.asarray(tr.duration),
                 joint_names=np.asarray(chain.active_joint_names))
    else:
        tr.to_dataframe().to_csv(path, index=False)
    return tr


def _summary(tr, what, final=False):
    ok = np.asarray(tr.success).reshape(-1)
    pe = np.asarray(tr.pos_err)
    re = np.asarray(tr.rot_err)
    if final:  # the error where the goal was reached
        k = np.asarray(tr.steps)[..., None]
        pe = np.take_along_axis(pe, k, -1)
        re = np.take_along_axis(re, k, -1)
    kind = "final" if final else "max"
    print(f"{what}: {ok.sum()}/{ok.size} succeeded; {kind} position error {pe.max():.3g} m, "
          f"{kind} rotation error {np.degrees(re.max()):.3g} deg; max speed "
          f"{np.asarray(tr.max_speed).max():.3g} rad/s; duration "
          f"{np.asarray(tr.duration).max():.3f} s")


def run_track(args) -> int:
    import jax
    jax.config.update("jax_enable_x64", True)
    from ..control import track
    from .solve import check_out_path
    check_out_path(args.out, (".csv", ".npz"))
    chain = load_model(args)
    P = _read_paths(args.poses)
    q0 = _q0(args, chain)
    ee = _ee(args, chain)
    cfg = _config(args)
    rel = {"no": False, "base": "base", "tool": "tool"}[args.relative]
    batch = P.reshape((-1,) + P.shape[-3:])
    trs, t0 = [], time.perf_counter()
    for a, b in _chunks(len(batch), args.chunk):
        tr = track(chain, batch[a:b] if P.ndim == 4 else batch[0], q0, dt=args.dt,
                   config=cfg, qdot_max=args.qdot_max, qddot_max=args.qddot_max,
                   relative=rel, order=args.order, ee=ee)
        trs.append(jax.tree_util.tree_map(np.asarray, tr))
        _progress(args, b, len(batch), t0)
    tr = _write(args.out, trs, chain)
    _summary(tr, f"tracked {P.shape[-3]} samples")
    return 0 if bool(np.all(np.asarray(tr.success))) else 1


def _goal(text):
    """``--target`` as a 4x4 pose."""
    from .targets import quat_to_matrix
    try:
        vals = np.asarray([float(v) for v in text.replace(",", " ").split()])
    except ValueError:
        raise ValueError(f"--target must be 7 or 16 numbers, got {text!r}") from None
    if vals.size == 7:
        if not np.all(np.isfinite(vals)) or not np.linalg.norm(vals[3:]) >= 1e-9:
            raise ValueError(f"--target must hold a position and a unit quaternion (x,y,z,qw,"
                             f"qx,qy,qz, finite, the quaternion not zero), got {text!r}")
        return quat_to_matrix(vals[None])[0]
    if vals.size == 16:
        return vals.reshape(4, 4)
    raise ValueError(f"--target must be 7 or 16 numbers, got {vals.size}")


def run_generate(args) -> int:
    import jax
    jax.config.update("jax_enable_x64", True)
    from ..control import generate
    from .solve import check_out_path, read_targets
    check_out_path(args.out, (".csv", ".npz"))
    chain = load_model(args)
    if args.target is not None:
        batch, single = _checked(_goal(args.target), "--target")[None], True
    else:
        batch, single = read_targets(args.targets), False
    q0 = _q0(args, chain)
    ee = _ee(args, chain)
    cfg = _config(args)
    from ..control import GENERATE_CONFIG
    cfg = cfg.replace(pos_tol=GENERATE_CONFIG.pos_tol, rot_tol=GENERATE_CONFIG.rot_tol)
    trs, t0 = [], time.perf_counter()
    for a, b in _chunks(len(batch), args.chunk):
        tr = generate(chain, batch[0] if single else batch[a:b], q0, dt=args.dt,
                      qdot_max=args.qdot_max, qddot_max=args.qddot_max, config=cfg,
                      order=args.order, max_duration=args.max_duration, ee=ee)
        trs.append(jax.tree_util.tree_map(np.asarray, tr))
        _progress(args, b, len(batch), t0)
    tr = _write(args.out, trs, chain)
    _summary(tr, "generated", final=True)
    return 0 if bool(np.all(np.asarray(tr.success))) else 1
