"""Building a reachability map: :func:`reachability_map`.

The steps: the reach sphere from forward kinematics (:func:`jaxik.reach.grid.estimate_reach`),
the voxel centres within it (or ``bounds``), ``directions x rolls`` orientations per voxel
(:mod:`jaxik.reach.directions`), one IK per pose through the stream engine
(:func:`jaxik.stream.solve_stream`: chunks of :func:`jaxik.solve_batch`, progress,
resumable from its manifest), then every claimed solution re-checked by forward kinematics
(:func:`recheck`) before it counts as reachable.

Unreachable poses are the expensive part: a target that fails runs every trial of its
strategy. :data:`DEFAULT_STRATEGY` is ``"restart:16"``: on 10,000 poses of the UR5's
0.05 m x 50 map it ran 7-10 times faster than the solver's default ``"restart:128"`` and
missed 0.23 % of the poses EAIK's analytic IK reaches (``restart:128``: none, ``restart:32``:
0.02 %); ``benchmarks/bench_reach.py`` measures the trade, docs/reach.md has the table.
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from ..chain import Chain
from ..kinematics import fk, jacobian
from ..multistart.plan import parse_plan
from ..solvers.lm import DEFAULT_CONFIG, FLOAT32_TOLERANCES
from ..stream import manifest as stream_manifest
from ..stream import solve_stream
from .directions import check_count, sample_poses, sample_rotations
from .grid import check_bounds, check_resolution, estimate_reach, voxel_centers
from .maps import ReachabilityMap, voxel_index

__all__ = ["reachability_map", "recheck", "DEFAULT_STRATEGY", "MAP_CHUNK", "POSES_FILE",
           "RESULT_FILE", "recheck_tolerances"]

#: the multi-start strategy of a map's IK (module docstring)
DEFAULT_STRATEGY = "restart:16"
#: poses per stream chunk: the unit written to disk and resumed
MAP_CHUNK = 65536
#: file names in a map's ``work_dir``
POSES_FILE = "poses.npy"
RESULT_FILE = "solve.parquet"
#: rows per forward-kinematics / Jacobian call of the re-check
_BLOCK = 1 << 16


def recheck_tolerances() -> tuple:
    """``(pos_tol m, rot_tol rad)`` of the FK re-check: the default solver's 1e-6 / 1e-6 when
    jax computes in float64, :data:`jaxik.solvers.lm.FLOAT32_TOLERANCES` otherwise."""
    import jax.numpy as jnp

    if jnp.asarray(np.zeros(1)).dtype == np.float64:
        return float(np.asarray(DEFAULT_CONFIG.pos_tol)), float(np.asarray(DEFAULT_CONFIG.rot_tol))
    return FLOAT32_TOLERANCES


def _rotation_angle(Ra, Rb) -> np.ndarray:
    """The angle (rad) of ``Ra Rb^T`` (numpy, float64): atan2 of the sine and cosine parts."""
    M = np.einsum("...ij,...kj->...ik", Ra, Rb)
    v = np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0],
                  M[..., 1, 0] - M[..., 0, 1]], axis=-1)
    c = (np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arctan2(np.linalg.norm(v, axis=-1) / 2.0, c)


def _padded(chain: Chain, q) -> np.ndarray:
    """``q (n, dof)`` padded with mid-range rows to a power of two (at least 64) rows, so the
    FK and Jacobian calls compile for a few shapes, not for every count."""
    n = len(q)
    b = 64
    while b < n:
        b *= 2
    return np.concatenate([q, np.broadcast_to(np.asarray(chain.midrange(), np.float64),
                                              (b - n, q.shape[1]))])


def recheck(chain: Chain, q, T_target, tol=None) -> np.ndarray:
    """Whether each ``q (N, dof)`` reaches ``T_target (N, 4, 4)``, judged afresh: finite,
    every limited joint within its limits, and jaxik's FK within ``tol`` (default
    :func:`recheck_tolerances`) of the target in position distance and rotation angle
    (computed here in numpy, not by the solver's criterion)."""
    pos_tol, rot_tol = recheck_tolerances() if tol is None else tol
    q = np.asarray(q, np.float64)
    T_target = np.asarray(T_target, np.float64)
    ok = np.all(np.isfinite(q), axis=-1)
    lim = np.asarray(chain.limited, bool)
    lo, hi = np.asarray(chain.lower, np.float64), np.asarray(chain.upper, np.float64)
    ok &= np.all(((q >= lo) & (q <= hi)) | ~lim, axis=-1)
    out = np.zeros(len(q), bool)
    for a in range(0, len(q), _BLOCK):
        b = min(a + _BLOCK, len(q))
        sel = np.nonzero(ok[a:b])[0] + a
        if not len(sel):
            continue
        T = np.asarray(fk(chain, _padded(chain, q[sel])), np.float64)[:len(sel)]
        dist = np.linalg.norm(T[:, :3, 3] - T_target[sel, :3, 3], axis=1)
        ang = _rotation_angle(T[:, :3, :3], T_target[sel, :3, :3])
        out[sel] = (dist <= pos_tol) & (ang <= rot_tol)
    return out


def _manipulability(chain: Chain, q) -> np.ndarray:
    """Yoshikawa's ``sqrt(det(J J^T))`` of each ``q (N, dof)`` (geometric Jacobian)."""
    out = np.zeros(len(q))
    for a in range(0, len(q), _BLOCK):
        n = min(_BLOCK, len(q) - a)
        J = np.asarray(jacobian(chain, _padded(chain, q[a:a + n])), np.float64)[:n]
        d = np.linalg.det(np.einsum("nij,nkj->nik", J, J))
        out[a:a + n] = np.sqrt(np.maximum(d, 0.0))
    return out


def _write_poses(path: str, poses: np.ndarray) -> None:
    """Write the targets file of the stream, leaving an identical one untouched (its time
    stamp is part of the stream's manifest, so rewriting it would refuse a resume)."""
    if os.path.exists(path):
        try:
            old = np.load(path, mmap_mode="r")
            if old.shape == poses.shape and old.dtype == poses.dtype and \
                    stream_manifest.array_digest(old) == stream_manifest.array_digest(poses):
                return
        except (OSError, ValueError):
            pass
    tmp = f"{path}.tmp-{os.getpid()}.npy"
    try:
        np.save(tmp, poses)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _read_result(path: str, chain: Chain, n: int):
    """``(success (n,), q (n, dof))`` from the stream's parquet file, in target order."""
    import pyarrow.parquet as pq

    names = [f"q_{j}" for j in chain.active_joint_names]
    tab = pq.read_table(path, columns=["target", "success", *names])
    target = tab.column("target").to_numpy()
    if len(target) != n or np.any(target != np.arange(n)):
        raise ValueError(f"{path}: the stream's result does not hold targets 0..{n - 1}")
    success = tab.column("success").to_numpy(zero_copy_only=False).astype(bool)
    q = np.stack([tab.column(c).to_numpy() for c in names], axis=-1).astype(np.float64)
    return success, q.reshape(n, chain.dof)


def reachability_map(chain: Chain, resolution=0.05, directions=50, rolls=1, bounds=None, *,
                     seed: int = 0, strategy: str = DEFAULT_STRATEGY, work_dir=None,
                     resume: bool = False, chunk_size: int = MAP_CHUNK, progress=False,
                     workers: int | None = None, devices=None) -> ReachabilityMap:
    """Build the :class:`ReachabilityMap` of ``chain`` (its end-effector 0).

    ``resolution``: voxel edge (m, > 0). ``directions``: approach directions per voxel
    (an integer >= 1, a Fibonacci sphere) and ``rolls`` rotations about each (>= 1).
    ``bounds``: ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (m), the box of voxel centres
    (default: the reach sphere's cube); voxels wholly beyond the estimated reach are dropped
    before any IK either way. ``seed``: the solver's random restarts.
    ``strategy``: the multi-start strategy (``seeds=`` of :func:`jaxik.solve_batch`,
    default :data:`DEFAULT_STRATEGY`).

    The poses are solved by :func:`jaxik.stream.solve_stream` in chunks of ``chunk_size``.
    ``work_dir``: a folder for its files (the targets ``poses.npy`` and ``solve.parquet``;
    default a temporary folder, removed at the end); with ``resume=True`` an interrupted
    build in ``work_dir`` continues with the chunks not yet written (refused, naming what
    differs, when the settings changed). ``progress``: True prints the stream's progress
    line, a callable receives its dict after every chunk. ``workers``: solver threads;
    ``devices``: ``jax.Device`` s to run the pieces on at once (:func:`jaxik.solve_batch`);
    neither changes the map, so a build may be resumed with others.

    Every pose the solve claims is re-checked (:func:`recheck`); a claim the re-check refuses
    is counted in ``false_claims`` and left unreachable.
    """
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    resolution = check_resolution(resolution)
    directions = check_count(directions, "directions")
    rolls = check_count(rolls, "rolls")
    b = check_bounds(bounds)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not isinstance(strategy, str):
        raise ValueError(f"strategy must be a multi-start strategy string such as "
                         f"'restart:16', got {strategy!r}")
    try:
        parse_plan(strategy)
    except ValueError as exc:
        raise ValueError(f"strategy {strategy!r}: {exc}") from None
    if resume and work_dir is None:
        raise ValueError("resume needs work_dir: the folder of the interrupted build")
    t0 = time.perf_counter()
    center, radius = estimate_reach(chain)     # the grid does not depend on seed
    centers = voxel_centers(resolution, center, radius, b)
    if len(centers) == 0:
        raise ValueError(f"bounds {b.tolist()} hold no voxel centre within the reach "
                         f"({radius:.3f} m around {center.tolist()})")
    rotations = sample_rotations(directions, rolls)
    poses = sample_poses(centers, rotations)
    S = len(rotations)
    voxel = np.repeat(np.arange(len(centers)), S)

    def solve_in(folder):
        targets = os.path.join(folder, POSES_FILE)
        out = os.path.join(folder, RESULT_FILE)
        _write_poses(targets, poses)
        extra = {} if devices is None else dict(devices=devices)
        solve_stream(chain, targets, out, chunk_size=chunk_size, resume=resume,
                     progress=progress, seeds=strategy, seed=int(seed), workers=workers,
                     **extra)
        return _read_result(out, chain, len(poses))

    if work_dir is None:
        with tempfile.TemporaryDirectory(prefix="jaxik-reach-") as folder:
            claimed, q = solve_in(folder)
    else:
        work_dir = os.fspath(work_dir)
        os.makedirs(work_dir, exist_ok=True)
        claimed, q = solve_in(work_dir)
    ok = np.zeros(len(poses), bool)
    idx = np.nonzero(claimed)[0]
    ok[idx] = recheck(chain, q[idx], poses[idx])
    q = np.where(ok[:, None], q, np.nan)
    w = np.zeros(len(poses))
    w[ok] = _manipulability(chain, q[ok])
    n_ok = np.bincount(voxel, weights=ok.astype(np.float64), minlength=len(centers))
    m_sum = np.bincount(voxel, weights=w, minlength=len(centers))
    return ReachabilityMap(
        chain_name=chain.name, resolution=resolution, directions=directions, rolls=rolls,
        bounds=b, seed=int(seed), strategy=strategy, reach_center=center, reach=radius,
        centers=centers, rotations=rotations, voxel=voxel, reachable=ok, q=q,
        index=voxel_index(voxel, ok, len(centers)),
        manipulability=np.where(n_ok > 0, m_sum / np.maximum(n_ok, 1.0), 0.0),
        false_claims=int(np.sum(claimed & ~ok)), seconds=time.perf_counter() - t0)
