"""Base placement on the floor: :func:`base_placement` -> :class:`BasePlacement`.

A base pose on the floor is ``M(x, y, yaw) = Trans(x, y, floor_z) Rz(yaw)``; the robot placed
there is ``chain.with_base(M @ chain.base)``, and it reaches a task pose ``T_world_task`` iff
``M^-1 T_world_task`` is reachable in the map's frame.

The method (inverse-map voting, after Vahrenkamp et al., "Robot placement based on
reachability inversion", ICRA 2013): every reachable sample ``T_s`` of the map proposes the base
pose ``T_world_task @ inv(T_s)`` (:meth:`ReachabilityMap.inverse`) for each task. Only upright
bases on the floor are wanted, so a sample votes only when

* its voxel layer is the task's height above the floor (``round((z_task - floor_z) / res)``
  equals the sample voxel's lattice ``z`` index), and
* a pure yaw turns its orientation onto the task's: with one roll per direction the map says
  nothing about the roll, so the approach axes are compared (yaw from their azimuths, the
  angle between the turned sample axis and the task axis at most ``angle_tol``); with several
  rolls the whole frames (yaw from ``R_task R_s^T`` projected on ``Rz``, residual rotation
  angle at most ``angle_tol``).

Its vote goes to the floor cell (edge ``cell``, default the map's resolution) of
``xy_task - Rz(yaw) xy_sample`` and the yaw bin of ``yaw`` (``yaw_steps`` bins over a turn). A
bin's score is the number of *distinct* tasks that voted for it. The ``candidates``
best-scoring bins are then confirmed by solving IK for every task with the robot placed at the
bin's centre (:func:`jaxik.solve_batch`), each success re-checked by forward kinematics
(:func:`jaxik.reach.recheck`); the base with the most confirmed tasks wins (ties: the higher
score, then the earlier bin).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..chain import Chain
from ..multistart.api import solve_batch
from ..robots import load_robot
from ..stream.readers import rows_to_poses
from .build import recheck
from .directions import spacing
from .grid import lattice_index
from .maps import ReachabilityMap

__all__ = ["base_placement", "BasePlacement", "floor_pose", "vote"]


def floor_pose(x, y, yaw, floor_z: float = 0.0) -> np.ndarray:
    """``Trans(x, y, floor_z) Rz(yaw)`` as a 4x4 matrix."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, floor_z],
                     [0.0, 0.0, 0.0, 1.0]])


@dataclasses.dataclass(frozen=True, eq=False)
class BasePlacement:
    """The chosen base: ``base`` (4x4 ``M`` on the floor, module docstring), ``x``, ``y``,
    ``yaw``; ``chain`` the robot placed there (``chain.with_base(base @ original base)``);
    per task ``success`` (solved and re-checked by FK) and ``q`` (NaN where not solved).
    ``score`` ``(nx, ny)``: the best vote over the yaw bins of each floor cell, cells centred
    at ``xs``, ``ys``; ``votes`` ``(nx, ny, yaw_steps)`` the full table, bins centred at
    ``yaws``. ``candidates`` ``(K, 5)``: ``x, y, yaw, score, confirmed`` of each confirmed
    bin, best score first."""
    base: np.ndarray
    x: float
    y: float
    yaw: float
    chain: Chain
    success: np.ndarray
    q: np.ndarray
    xs: np.ndarray
    ys: np.ndarray
    yaws: np.ndarray
    votes: np.ndarray
    candidates: np.ndarray
    task_poses: np.ndarray

    @property
    def score(self) -> np.ndarray:
        return self.votes.max(axis=-1) if self.votes.size else np.zeros(self.votes.shape[:2])

    @property
    def n_solved(self) -> int:
        return int(np.sum(self.success))

    def plot(self, path=None, **kwargs):
        """The score over the floor as a PNG (:func:`jaxik.reach.plots.plot_placement`)."""
        from .plots import plot_placement

        return plot_placement(self, path, **kwargs)


def _yaw_of(M) -> np.ndarray:
    """The yaw of the ``Rz`` nearest (Frobenius) to each ``M (..., 3, 3)``."""
    return np.arctan2(M[..., 1, 0] - M[..., 0, 1], M[..., 0, 0] + M[..., 1, 1])


def _rz(yaw) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(np.shape(yaw) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def vote(rmap: ReachabilityMap, task_poses, *, floor_z=0.0, angle_tol=None):
    """The votes of the inverse map (module docstring): ``(task, x, y, yaw)`` arrays, one
    entry per (task, reachable sample) pair that proposes an upright floor base."""
    T = np.asarray(task_poses, np.float64)
    inv = rmap.inverse()
    S = rmap.samples_per_voxel
    R_s = rmap.rotations[inv.sample % S]
    c_s = rmap.centers[inv.voxel]
    layer = lattice_index(c_s, rmap.resolution)[:, 2]
    axis_only = rmap.rolls == 1
    if angle_tol is None:
        d = spacing(rmap.directions)
        angle_tol = d if axis_only else float(np.hypot(d, np.pi / rmap.rolls))
    out = [[], [], [], []]
    for t in range(len(T)):
        h = int(np.rint((T[t, 2, 3] - floor_z) / rmap.resolution))
        sel = np.nonzero(layer == h)[0]
        if not len(sel):
            continue
        Rt, Rs = T[t, :3, :3], R_s[sel]
        if axis_only:
            a_t, a_s = Rt[:, 2], Rs[:, :, 2]
            yaw = np.arctan2(a_t[1], a_t[0]) - np.arctan2(a_s[:, 1], a_s[:, 0])
            flat = (np.hypot(a_t[0], a_t[1]) < 1e-6) | (np.hypot(a_s[:, 0], a_s[:, 1]) < 1e-6)
            yaw = np.where(flat, _yaw_of(Rt @ np.swapaxes(Rs, -1, -2)), yaw)
            turned = np.einsum("nij,nj->ni", _rz(yaw), a_s)
            err = np.arccos(np.clip(turned @ a_t, -1.0, 1.0))
        else:
            M = Rt[None] @ np.swapaxes(Rs, -1, -2)
            yaw = _yaw_of(M)
            E = np.swapaxes(_rz(yaw), -1, -2) @ M
            err = np.arccos(np.clip((np.trace(E, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0))
        keep = err <= angle_tol
        yaw = yaw[keep]
        xy = T[t, :2, 3] - np.einsum("nij,nj->ni", _rz(yaw)[:, :2, :2], c_s[sel[keep], :2])
        out[0].append(np.full(len(yaw), t))
        out[1].append(xy[:, 0])
        out[2].append(xy[:, 1])
        out[3].append(np.mod(yaw, 2 * np.pi))
    if not out[0]:
        return tuple(np.zeros(0) for _ in range(4))
    return tuple(np.concatenate(o) for o in out)


def _check_count(v, name, lo):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def base_placement(rmap: ReachabilityMap, task_poses, chain: Chain | None = None, *,
                   floor_z: float = 0.0, candidates: int = 8, yaw_steps: int = 36,
                   cell=None, angle_tol=None, seed: int = 0, seeds: str | None = None,
                   workers: int | None = None) -> BasePlacement:
    """Where to stand: the floor base pose from which the most ``task_poses`` (``(T, 4, 4)``,
    world frame) are solved (module docstring for the method).

    ``chain``: the robot of the map (default ``jaxik.load_robot(rmap.chain_name)``).
    ``floor_z``: the floor's height (m). ``candidates``: how many of the best-voted bins are
    confirmed by IK. ``yaw_steps``: yaw bins per turn. ``cell``: floor cell edge (m, default
    the map's resolution). ``angle_tol``: the orientation tolerance of a vote (rad; default
    the map's direction spacing ``sqrt(4 pi / directions)``, combined with ``pi / rolls``
    when the map has several rolls). ``seed``, ``seeds``, ``workers``: the confirming
    :func:`jaxik.solve_batch` (default: the default solver and strategy).
    """
    if not isinstance(rmap, ReachabilityMap):
        raise ValueError(f"rmap must be a jaxik.reach.ReachabilityMap, got "
                         f"{type(rmap).__name__}")
    T = rows_to_poses(np.asarray(task_poses, np.float64), "task_poses")
    if chain is None:
        chain = load_robot(rmap.chain_name)
    elif not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if chain.name != rmap.chain_name:
        raise ValueError(f"chain {chain.name!r} is not the map's robot {rmap.chain_name!r}")
    candidates = _check_count(candidates, "candidates", 1)
    yaw_steps = _check_count(yaw_steps, "yaw_steps", 1)
    cell = rmap.resolution if cell is None else float(cell)
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a number of metres > 0, got {cell!r}")
    if not np.isfinite(float(floor_z)):
        raise ValueError(f"floor_z must be finite, got {floor_z!r}")
    if angle_tol is not None and not (0 < float(angle_tol) <= np.pi):
        raise ValueError(f"angle_tol must be in (0, pi] rad, got {angle_tol!r}")
    task, vx, vy, vyaw = vote(rmap, T, floor_z=floor_z, angle_tol=angle_tol)
    step = 2 * np.pi / yaw_steps
    yaws = (np.arange(yaw_steps) + 0.5) * step
    if len(task):
        ix0, iy0 = np.floor(vx.min() / cell), np.floor(vy.min() / cell)
        ix = (np.floor(vx / cell) - ix0).astype(np.int64)
        iy = (np.floor(vy / cell) - iy0).astype(np.int64)
        iw = np.minimum((vyaw / step).astype(np.int64), yaw_steps - 1)
        nx, ny = int(ix.max()) + 1, int(iy.max()) + 1
        flat = (ix * ny + iy) * yaw_steps + iw
        key = np.unique(flat * len(T) + task.astype(np.int64)) // len(T)   # one vote a task
        votes = np.bincount(key, minlength=nx * ny * yaw_steps).reshape(nx, ny, yaw_steps)
        xs, ys = (ix0 + np.arange(nx) + 0.5) * cell, (iy0 + np.arange(ny) + 0.5) * cell
    else:   # no vote: the floor under the first task, every yaw
        votes = np.zeros((1, 1, yaw_steps), np.int64)
        xs, ys = T[:1, 0, 3], T[:1, 1, 3]
    order = np.argsort(-votes.ravel(), kind="stable")[:candidates]
    rows, best = [], None
    for k in order:
        i, j, w = np.unravel_index(k, votes.shape)
        M = floor_pose(xs[i], ys[j], yaws[w], floor_z)
        placed = chain.with_base(M @ np.asarray(chain.base, np.float64))
        res = solve_batch(placed, T, seed=seed, seeds=seeds, workers=workers)
        q = np.asarray(res.q, np.float64)
        ok = np.array(res.success, bool)
        ok[ok] = recheck(placed, q[ok], T[ok])
        rows.append((xs[i], ys[j], yaws[w], votes[i, j, w], ok.sum()))
        if best is None or ok.sum() > best[2].sum():
            best = (M, placed, ok, np.where(ok[:, None], q, np.nan), (i, j, w))
    M, placed, ok, q, (i, j, w) = best
    return BasePlacement(base=M, x=float(xs[i]), y=float(ys[j]), yaw=float(yaws[w]),
                         chain=placed, success=ok, q=q, xs=xs, ys=ys, yaws=yaws, votes=votes,
                         candidates=np.asarray(rows, np.float64), task_poses=T)
