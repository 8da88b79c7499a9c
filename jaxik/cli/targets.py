"""Target pose files of ``jaxik solve --targets``: CSV, NPZ, NPY and parquet layouts.

Whole files are read by :func:`load_targets`; a stream (``--out FILE.parquet``) reads them
chunk by chunk through :func:`jaxik.stream.open_targets`.

:data:`FORMATS` is the text that ``jaxik solve --help`` prints.
"""

from __future__ import annotations

import os

import numpy as np

from ..stream.readers import quat_to_matrix, rows_to_poses
from .usage import zero_based

__all__ = ["FORMATS", "load_targets", "quat_to_matrix"]

FORMATS = """\
target files (--targets FILE):
  .csv / .txt  one pose per line, values separated by commas (or semicolons), an optional
               header line; either 16 columns, the row-major 4x4 pose
                 r11,r12,r13,x, r21,r22,r23,y, r31,r32,r33,z, 0,0,0,1
               or 7 columns, position and unit quaternion (scalar first)
                 x,y,z,qw,qx,qy,qz
  .npz         an array named T, poses or targets (or the file's only array)
  .npy         a single array
  .parquet     16 or 7 numeric columns as above, in that order (a leading integer column
               named target is skipped); read by row groups
  arrays (npz/npy) have shape (N, 4, 4), (N, 16) or (N, 7) as above. Metres and the robot's
  base frame. Rotations written with a few decimals are fine: rotations within 1e-4 of
  orthonormal are re-orthonormalised by the solver; quaternions are normalised.

output files (--out FILE):
  .csv  one row per target: target, success, status (a name: success, max_iterations,
        out_of_range, numerical_failure, invalid_target, stalled), pos_err (m), rot_err (rad),
        iterations, trial, n_trials, stage, reached, in_range, residual_norm, then q_<joint>
        for every joint (rad / m)
  .npz  the same columns as arrays, plus q (N, dof), joint_names and the targets T (N, 4, 4)
  .parquet  the .csv columns (target as a column). With --targets this is a stream: the
        targets are read and solved --chunk at a time (default 65536), every finished chunk
        is written at once to FILE.parquet.parts/ and the parts are joined into FILE at the
        end; --resume continues an interrupted run. Memory stays bounded by a chunk.
  --distributed  each process solves its share (whole chunks) of --targets and writes
        FILE.process-<i>-of-<P>.parquet (jaxik.stream.merge_results joins them)
"""


def _read_csv(path: str) -> np.ndarray:
    with open(path, encoding="utf-8") as f:
        lines = [(i + 1, ln) for i, ln in enumerate(f.read().splitlines()) if ln.strip()]
    if lines and any(c.isalpha() for c in lines[0][1].lower().replace("e", "")
                     .replace("nan", "").replace("inf", "")):
        lines = lines[1:]  # header
    rows = []
    for lineno, ln in lines:
        try:
            rows.append([float(v) for v in ln.replace(";", ",").split(",")])
        except ValueError:
            raise ValueError(f"{path}: line {lineno}, row {len(rows)} (0-based), is not a row "
                             f"of numbers: {ln[:60]!r}") from None
    if not rows:
        raise ValueError(f"{path}: no target rows")
    widths = sorted({len(r) for r in rows})
    if len(widths) != 1:
        raise ValueError(f"{path}: rows have different numbers of columns {widths}")
    return np.asarray(rows)


def np_load(path: str):
    import zipfile

    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a readable numpy file ({exc})") from None


def load_targets(path: str) -> np.ndarray:
    """Read target poses ``(N, 4, 4)`` (float64) from a CSV / NPZ / NPY / parquet file (see
    :data:`FORMATS`); a malformed file is a ``ValueError`` naming the file and the row,
    counted from 0 as the rows of the array (and the ``target`` column of ``jaxik solve``'s
    output) are; a CSV line number is the file's own (from 1)."""
    low = str(path).lower()
    if os.path.isdir(path):
        raise ValueError(f"{path}: is a directory, not a file of poses")
    try:
        if low.endswith(".npz"):
            z = np_load(path)
            if not hasattr(z, "files"):
                raise ValueError(f"{path}: not an npz archive (a .npy file renamed?)")
            with z:
                keys = [k for k in ("T", "poses", "targets") if k in z.files]
                if not keys and len(z.files) != 1:
                    raise ValueError(f"{path}: npz must hold an array named T, poses or "
                                     f"targets (or a single array); found {z.files}")
                A = z[keys[0] if keys else z.files[0]]
        elif low.endswith(".npy"):
            A = np_load(path)
        elif low.endswith(".csv") or low.endswith(".txt"):
            A = _read_csv(path)
        elif low.endswith(".parquet") or low.endswith(".pq"):
            from ..stream import open_targets

            try:
                with open_targets(path) as r:
                    return r.read(0, len(r))
            except ValueError as exc:  # the reader counts rows from 1
                raise ValueError(zero_based(str(exc))) from None
        else:
            raise ValueError(f"{path}: unknown file type (use .csv, .txt, .npz, .npy or "
                             f".parquet)")
    except (OSError, UnicodeDecodeError, EOFError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    try:
        return rows_to_poses(np.asarray(A), str(path))
    except ValueError as exc:  # rows_to_poses counts rows from 1
        raise ValueError(zero_based(str(exc))) from None
