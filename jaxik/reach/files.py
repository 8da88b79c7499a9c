"""Reuleaux's HDF5 layout of a reachability map (:func:`write_h5`), read by the Reuleaux
viewers and by ``sampled_reachability_maps``:

* ``/Spheres/sphere_dataset``: ``(V, 4)`` float rows ``x, y, z, index`` (voxel centre in
  metres, reachability index in percent), with the attribute ``Resolution`` (the voxel edge,
  m);
* ``/Poses/poses_dataset``: ``(P_reached, 7)`` float rows ``x, y, z, qx, qy, qz, qw`` of
  every reachable sampled pose (position, then the unit quaternion, scalar last as in ROS).

``h5py`` is an optional dependency (``pip install "jaxik[reach]"``).
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["write_h5", "matrix_to_quat_xyzw", "H5_MISSING"]

H5_MISSING = ("to_h5 needs h5py, an optional dependency of jaxik: pip install 'jaxik[reach]' "
              "(or pip install h5py); to_npz needs nothing more")


def matrix_to_quat_xyzw(R) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)`` ``x, y, z, w`` with
    ``w >= 0`` (Shepperd's method: the largest of the four diagonal combinations is the
    pivot, so no branch divides by a small number)."""
    R = np.asarray(R, np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    cands = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                      1 - m00 - m11 + m22], axis=-1)
    k = np.argmax(cands, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cands, k[..., None], -1)[..., 0], 1e-300)) * 2
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], \
        R[..., 1, 0] - R[..., 0, 1]
    s21, s02, s10 = R[..., 2, 1] + R[..., 1, 2], R[..., 0, 2] + R[..., 2, 0], \
        R[..., 1, 0] + R[..., 0, 1]
    w = np.choose(k, [s / 4, d21 / s, d02 / s, d10 / s])
    x = np.choose(k, [d21 / s, s / 4, s10 / s, s02 / s])
    y = np.choose(k, [d02 / s, s10 / s, s / 4, s21 / s])
    z = np.choose(k, [d10 / s, s02 / s, s21 / s, s / 4])
    q = np.stack([x, y, z, w], axis=-1)
    q = np.where(q[..., 3:4] < 0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def write_h5(rmap, path) -> str:
    """Write ``rmap`` (a :class:`jaxik.reach.ReachabilityMap`) to ``path`` in Reuleaux's
    layout (module docstring), atomically. An ``ImportError`` saying how to install h5py
    when it is missing. Returns the path."""
    try:
        import h5py
    except ImportError:
        raise ImportError(H5_MISSING) from None
    path = os.fspath(path)
    idx = np.nonzero(rmap.reachable)[0]
    S = rmap.samples_per_voxel
    quat = matrix_to_quat_xyzw(rmap.rotations)[idx % S]
    rows = np.concatenate([rmap.centers[rmap.voxel[idx]], quat], axis=1)
    spheres = np.concatenate([rmap.centers, rmap.index[:, None]], axis=1)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with h5py.File(tmp, "w") as f:
            ds = f.create_group("Spheres").create_dataset("sphere_dataset", data=spheres)
            ds.attrs["Resolution"] = float(rmap.resolution)
            f.create_group("Poses").create_dataset("poses_dataset", data=rows)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path
