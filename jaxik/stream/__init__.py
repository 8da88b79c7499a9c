"""Resumable streams: solve a target file far larger than memory, chunk by chunk, into one
parquet file.

:func:`solve_stream` reads the targets ``chunk_size`` at a time (:func:`open_targets`: ``.npy``
memory-mapped, ``.npz`` members read in place, ``.parquet`` by row groups, ``.csv`` / ``.txt``
by byte offsets), solves each chunk with :func:`jaxik.solve_batch`, and writes every finished
chunk at once and atomically (a temporary file, then ``os.replace``) as a part file in
``<out>.parts/`` beside a ``manifest.json`` that records everything that decides the answer
(:mod:`jaxik.stream.manifest`: the targets file, the chunks, the chain, the solve arguments
by content, the dtype, the jaxik version). When every chunk is written the parts are joined,
one row group at a time, into ``out`` (atomically again) and the folder is removed. An
interrupted run (Ctrl-C, a killed process, a lost node) keeps its finished chunks;
``resume=True`` solves only the missing ones, and the final file equals an uninterrupted run's:
chunk ``k`` is always ``solve_batch`` of targets ``k * chunk_size ...``, whichever run solved
it. Memory stays bounded by a chunk (its targets and its result).

Output columns: ``target`` (the row of the target file, int64), ``success``, ``status`` (a
name, :class:`jaxik.Status`), ``pos_err`` (m), ``rot_err`` (rad), ``iterations``, ``trial``,
``n_trials``, ``stage``, ``reached``, ``in_range``, ``residual_norm``, then ``q_<joint>`` for
every active joint (:meth:`jaxik.IKResult.to_dataframe`).

Target layouts (also read by ``jaxik solve --targets``): arrays of shape ``(N, 4, 4)``,
``(N, 16)`` (row-major 4x4) or ``(N, 7)`` (``x y z qw qx qy qz``); a parquet or CSV file has 16
or 7 numeric columns in that order (a leading integer column named ``target`` is skipped).
"""

from .readers import TargetReader, open_targets, quat_to_matrix, rows_to_poses
from .manifest import MANIFEST
from .run import STREAM_CHUNK, merge_results, part_paths, solve_stream

__all__ = ["solve_stream", "open_targets", "TargetReader", "rows_to_poses", "quat_to_matrix",
           "part_paths", "merge_results", "STREAM_CHUNK", "MANIFEST"]
