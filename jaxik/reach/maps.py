"""The result types of :mod:`jaxik.reach`: :class:`ReachabilityMap` (the sampled poses of a
voxel grid, which of them the arm reaches, with which joint values, and the per-voxel
reachability index) and :class:`InverseMap` (the base poses seen from the end-effector).

A map's arrays, for ``V`` voxels and ``S = directions * rolls`` samples per voxel
(``P = V * S`` poses, voxel-major: pose ``v * S + s`` is sample ``s`` of voxel ``v``):

==================  ============  =========================================================
``centers``         ``(V, 3)``    voxel centres, metres, in the chain's world frame
``rotations``       ``(S, 3, 3)`` the sampled orientations (:mod:`jaxik.reach.directions`)
``poses``           ``(P, 4, 4)`` the sampled end-effector poses ``T_base_ee``
``voxel``           ``(P,)``      each pose's voxel (row of ``centers``)
``reachable``       ``(P,)``      the solve claimed success *and* the FK re-check confirms it
``q``               ``(P, dof)``  the solution of a reachable pose, NaN elsewhere
``index``           ``(V,)``      reachability index: percent of the voxel's poses reachable
``manipulability``  ``(V,)``      mean Yoshikawa manipulability ``sqrt(det(J J^T))`` over
                                  the voxel's reachable poses (0 where none is)
==================  ============  =========================================================
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from .directions import sample_poses

__all__ = ["ReachabilityMap", "InverseMap", "load", "voxel_index", "FORMAT"]

#: version of the npz layout written by :meth:`ReachabilityMap.to_npz`
FORMAT = 1


def voxel_index(voxel, reachable, n_voxels: int) -> np.ndarray:
    """Percent of each voxel's poses that are reachable, ``(n_voxels,)`` (0 for a voxel
    without poses)."""
    voxel = np.asarray(voxel, np.int64)
    total = np.bincount(voxel, minlength=n_voxels).astype(np.float64)
    hit = np.bincount(voxel, weights=np.asarray(reachable, np.float64), minlength=n_voxels)
    return np.where(total > 0, 100.0 * hit / np.maximum(total, 1.0), 0.0)


@dataclasses.dataclass(frozen=True, eq=False)
class InverseMap:
    """Inverse reachability: for every reachable sampled pose ``T_base_ee`` of a map,
    ``poses[i] = inv(T_base_ee)``, the pose of the robot base in the end-effector frame, so a
    task pose ``T_world_task`` is reached (by this sample's solution ``q[i]``) from the base
    pose ``T_world_task @ poses[i]``. ``sample``: the map's pose index of each entry,
    ``voxel`` its voxel, ``q`` its joint values."""
    poses: np.ndarray
    sample: np.ndarray
    voxel: np.ndarray
    q: np.ndarray

    def __len__(self) -> int:
        return len(self.sample)


@dataclasses.dataclass(frozen=True, eq=False)
class ReachabilityMap:
    """A reachability map (module docstring for the arrays). ``chain_name``, ``resolution``
    (m), ``directions``, ``rolls``, ``bounds`` (None: the reach sphere), ``seed`` and
    ``strategy`` are the arguments it was built with; ``reach`` is the estimated reach radius
    (m) around ``reach_center``; ``false_claims`` counts poses the solve reported solved that
    the FK re-check refused (they are not ``reachable``); ``seconds``: the build's wall time."""
    chain_name: str
    resolution: float
    directions: int
    rolls: int
    bounds: np.ndarray | None
    seed: int
    strategy: str
    reach_center: np.ndarray
    reach: float
    centers: np.ndarray
    rotations: np.ndarray
    voxel: np.ndarray
    reachable: np.ndarray
    q: np.ndarray
    index: np.ndarray
    manipulability: np.ndarray
    false_claims: int = 0
    seconds: float = 0.0

    @property
    def poses(self) -> np.ndarray:
        """The sampled poses ``(P, 4, 4)`` (built from ``centers`` and ``rotations`` on
        access: the same values every time)."""
        return sample_poses(self.centers, self.rotations)

    @property
    def n_voxels(self) -> int:
        return len(self.centers)

    @property
    def n_poses(self) -> int:
        return len(self.voxel)

    @property
    def samples_per_voxel(self) -> int:
        return len(self.rotations)

    def __repr__(self) -> str:
        return (f"ReachabilityMap({self.chain_name!r}, resolution={self.resolution:g} m, "
                f"{self.n_voxels} voxels x {self.samples_per_voxel} orientations, "
                f"{int(self.reachable.sum())}/{self.n_poses} poses reachable)")

    def inverse(self) -> InverseMap:
        """The :class:`InverseMap` of the reachable poses: ``inv(T_base_ee)`` for each, in
        closed form (``[R^T, -R^T p]``)."""
        idx = np.nonzero(self.reachable)[0]
        s = idx % self.samples_per_voxel
        R = self.rotations[s]
        p = self.centers[self.voxel[idx]]
        inv = np.zeros((len(idx), 4, 4))
        Rt = np.swapaxes(R, -1, -2)
        inv[:, :3, :3] = Rt
        inv[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, p)
        inv[:, 3, 3] = 1.0
        return InverseMap(poses=inv, sample=idx, voxel=self.voxel[idx], q=self.q[idx])

    def voxel_of(self, points) -> np.ndarray:
        """The row of ``centers`` holding each point ``(..., 3)``, -1 where the point's voxel
        is not in the map."""
        from .grid import lattice_index

        keys = _keys(lattice_index(self.centers, self.resolution))
        order = np.argsort(keys)
        want = _keys(lattice_index(points, self.resolution))
        pos = np.clip(np.searchsorted(keys[order], want), 0, len(keys) - 1)
        hit = keys[order][pos] == want
        return np.where(hit, order[pos], -1)

    # -------------------------------------------------------------- files
    def to_npz(self, path) -> str:
        """Write the map to an ``.npz`` file (every array and argument; ``poses`` are rebuilt
        from ``centers`` and ``rotations`` on :func:`load`). Returns the path."""
        path = os.fspath(path)
        meta = dict(format=FORMAT, chain_name=self.chain_name, resolution=self.resolution,
                    directions=self.directions, rolls=self.rolls, seed=self.seed,
                    strategy=self.strategy, reach=self.reach, false_claims=self.false_claims,
                    seconds=self.seconds)
        arrays = dict(centers=self.centers, rotations=self.rotations, voxel=self.voxel,
                      reachable=self.reachable, q=self.q, index=self.index,
                      manipulability=self.manipulability, reach_center=self.reach_center)
        if self.bounds is not None:
            arrays["bounds"] = self.bounds
        tmp = f"{path}.tmp-{os.getpid()}.npz"
        try:
            np.savez(tmp, meta=np.asarray(json.dumps(meta)), **arrays)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        return path

    def to_h5(self, path) -> str:
        """Write the map in Reuleaux's HDF5 layout (:func:`jaxik.reach.files.write_h5`)."""
        from .files import write_h5

        return write_h5(self, path)

    def plot(self, path=None, **kwargs):
        """Slices of the reachability index as a PNG (:func:`jaxik.reach.plots.plot_map`)."""
        from .plots import plot_map

        return plot_map(self, path, **kwargs)


def _keys(idx) -> np.ndarray:
    """One int64 per lattice index ``(..., 3)`` (each coordinate within +-2^20)."""
    idx = np.asarray(idx, np.int64) + (1 << 20)
    return (idx[..., 0] << 42) | (idx[..., 1] << 21) | idx[..., 2]


def load(path) -> ReachabilityMap:
    """Read a map written by :meth:`ReachabilityMap.to_npz`; a ``ValueError`` naming the
    file when it is not one."""
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a reachability map written by to_npz ({exc})") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: map format {meta.get('format')!r}, this jaxik reads "
                         f"{FORMAT}")
    meta.pop("format")
    return ReachabilityMap(bounds=arrays.pop("bounds", None), **meta, **arrays)
