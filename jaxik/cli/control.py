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
chunks of ``--chunk`` trajectories with a progress line per chunk on stderr.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from .model import add_model_args, load_model

__all__ = ["add_control_parsers", "run_track", "run_generate"]


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise SystemExit(f"error: expected a number, got {text!r}") from None
    if not (v > 0 and np.isfinite(v)):
        raise SystemExit(f"error: expected a positive finite number, got {text!r}")
    return v


def _common(p):
    add_model_args(p)
    p.add_argument("--q0", default=None,
                   help="start joints (space/comma separated), or a posture name "
                        "(writing, praying: PR2 arms); default mid-range")
    p.add_argument("--deg", action="store_true", help="--q0 values are degrees")
    p.add_argument("--dt", type=_positive_float, required=True, help="sample time (s)")
    p.add_argument("--qdot-max", type=_positive_float, default=None, help="joint speed limit (rad/s)")
    p.add_argument("--qddot-max", type=_positive_float, default=None,
                   help="joint acceleration limit (rad/s^2)")
    p.add_argument("--inverse", default="JPI", help="JPI, DLS or DLS(ADF)")
    p.add_argument("--damping", type=float, default=0.01, help="DLS damping (start value for ADF)")
    p.add_argument("--joint-map", default="none", help="none or VJM(TM)")
    p.add_argument("--objective", default=None, help="null-space cost: zghal or midrange")
    p.add_argument("--metric", default="DiCaCo+AxInPr(ijk)", help="pose metric key")
    p.add_argument("--gain", type=_positive_float, default=None, help="k in 1/s (default 1/dt)")
    p.add_argument("--order", type=int, choices=(1, 2), default=1, help="control law order")
    p.add_argument("--chunk", type=int, default=256, help="trajectories per compiled call")
    p.add_argument("--out", required=True, metavar="FILE", help="output .csv or .npz")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def add_control_parsers(subparsers) -> None:
    t = subparsers.add_parser("track", help="follow an end-effector path (trajectory projection)")
    _common(t)
    t.add_argument("--poses", required=True, metavar="FILE", help="the path (see module help)")
    t.add_argument("--relative", choices=("no", "base", "tool"), default="no",
                   help="path relative to the start pose: offsets in base axes, or in the "
                        "start end-effector frame (default: absolute poses)")
    t.set_defaults(func=run_track)
    g = subparsers.add_parser("generate", help="feasible joint trajectory to a goal pose")
    _common(g)
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--target", help="goal pose: x,y,z,qw,qx,qy,qz or 16 row-major values")
    src.add_argument("--targets", metavar="FILE", help="a batch of goal poses (as jaxik solve)")
    g.add_argument("--max-duration", type=_positive_float, default=10.0,
                   help="samples cover this time (s)")
    g.set_defaults(func=run_generate)


def _q0(args, chain):
    if args.q0 is None:
        return chain.midrange()
    text = args.q0.strip()
    if text and text[0].isalpha():
        from ..robots import posture
        try:
            return posture(chain.name, text)
        except ValueError as exc:
            raise SystemExit(f"error: --q0: {exc}") from None
    try:
        vals = np.asarray([float(v) for v in text.replace(",", " ").split()])
    except ValueError:
        raise SystemExit(f"error: --q0 must be {chain.dof} numbers or a posture name, got "
                         f"{args.q0!r}") from None
    if vals.shape != (chain.dof,):
        raise SystemExit(f"error: --q0 has {vals.size} values, robot {chain.name!r} has "
                         f"{chain.dof} joints")
    return np.radians(vals) if args.deg else vals


def _config(args):
    from ..control import ControlConfig
    try:
        return ControlConfig(metric=args.metric, inverse=args.inverse, joint_map=args.joint_map,
                             objective=args.objective, gain=args.gain, damping=args.damping)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None


def _read_paths(path):
    from .targets import np_load, load_targets, quat_to_matrix
    low = str(path).lower()
    try:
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
            return A
        return load_targets(path)
    except (ValueError, OSError) as exc:
        raise SystemExit(f"error: --poses: {exc}") from None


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
    chain = load_model(args)
    P = _read_paths(args.poses)
    q0 = _q0(args, chain)
    cfg = _config(args)
    rel = {"no": False, "base": "base", "tool": "tool"}[args.relative]
    batch = P.reshape((-1,) + P.shape[-3:])
    trs, t0 = [], time.perf_counter()
    for a, b in _chunks(len(batch), args.chunk):
        try:
            tr = track(chain, batch[a:b] if P.ndim == 4 else batch[0], q0, dt=args.dt,
                       config=cfg, qdot_max=args.qdot_max, qddot_max=args.qddot_max,
                       relative=rel, order=args.order)
        except ValueError as exc:
            raise SystemExit(f"error: {exc}") from None
        trs.append(jax.tree_util.tree_map(np.asarray, tr))
        _progress(args, b, len(batch), t0)
    tr = _write(args.out, trs, chain)
    _summary(tr, f"tracked {P.shape[-3]} samples")
    return 0 if bool(np.all(np.asarray(tr.success))) else 1


def run_generate(args) -> int:
    import jax
    jax.config.update("jax_enable_x64", True)
    from ..control import generate
    from .targets import load_targets, quat_to_matrix
    chain = load_model(args)
    if args.target is not None:
        try:
            vals = np.asarray([float(v) for v in args.target.replace(",", " ").split()])
        except ValueError:
            raise SystemExit(f"error: --target must be 7 or 16 numbers, got {args.target!r}") from None
        if vals.size == 7:
            T = quat_to_matrix(vals[None])[0]
        elif vals.size == 16:
            T = vals.reshape(4, 4)
        else:
            raise SystemExit(f"error: --target must be 7 or 16 numbers, got {vals.size}")
        batch, single = T[None], True
    else:
        try:
            batch, single = load_targets(args.targets), False
        except (ValueError, OSError) as exc:
            raise SystemExit(f"error: --targets: {exc}") from None
    if args.qdot_max is None or args.qddot_max is None:
        raise SystemExit("error: generate needs --qdot-max and --qddot-max")
    q0 = _q0(args, chain)
    cfg = _config(args)
    from ..control import GENERATE_CONFIG
    cfg = cfg.replace(pos_tol=GENERATE_CONFIG.pos_tol, rot_tol=GENERATE_CONFIG.rot_tol)
    trs, t0 = [], time.perf_counter()
    for a, b in _chunks(len(batch), args.chunk):
        try:
            tr = generate(chain, batch[0] if single else batch[a:b], q0, dt=args.dt,
                          qdot_max=args.qdot_max, qddot_max=args.qddot_max, config=cfg,
                          order=args.order, max_duration=args.max_duration)
        except ValueError as exc:
            raise SystemExit(f"error: {exc}") from None
        trs.append(jax.tree_util.tree_map(np.asarray, tr))
        _progress(args, b, len(batch), t0)
    tr = _write(args.out, trs, chain)
    _summary(tr, "generated", final=True)
    return 0 if bool(np.all(np.asarray(tr.success))) else 1
