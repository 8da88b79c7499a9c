"""Resumable streams: solve a target file far larger than memory, chunk by chunk, into one
parquet file.

:func:`solve_stream` reads the targets ``chunk_size`` at a time (:func:`open_targets`: ``.npy``
memory-mapped, ``.npz`` members read in place, ``.parquet`` by row groups, ``.csv`` / ``.txt``
by byte offsets), solves each chunk with :func:`jaxik.solve_batch`, and writes every finished
chunk at once and atomically (a temporary file, then ``os.replace``) as a part file in
``<out>.parts/`` beside a ``manifest.json`` that records what is being solved. When every chunk
is written the parts are joined, one row group at a time, into ``out`` (atomically again) and
the folder is removed. An interrupted run (Ctrl-C, a killed process, a lost node) keeps its
finished chunks; ``resume=True`` solves only the missing ones, and the final file equals an
uninterrupted run's: chunk ``k`` is always ``solve_batch`` of targets ``k * chunk_size ...``,
whichever run solved it. Memory stays bounded by a chunk (its targets and its result).

Output columns: ``target`` (the row of the target file, int64), ``success``, ``status`` (a
name, :class:`jaxik.Status`), ``pos_err`` (m), ``rot_err`` (rad), ``iterations``, ``trial``,
``n_trials``, ``stage``, ``reached``, ``in_range``, ``residual_norm``, then ``q_<joint>`` for
every active joint (:meth:`jaxik.IKResult.to_dataframe`).

Target layouts (also read by ``jaxik solve --targets``): arrays of shape ``(N, 4, 4)``,
``(N, 16)`` (row-major 4x4) or ``(N, 7)`` (``x y z qw qx qy qz``); a parquet or CSV file has 16
or 7 numeric columns in that order (a leading integer column named ``target`` is skipped).
"""

from __future__ import annotations

import json
import os
import sys
import time
import zipfile

import numpy as np

__all__ = ["solve_stream", "open_targets", "TargetReader", "rows_to_poses", "quat_to_matrix",
           "part_paths", "merge_results"]

MANIFEST = "manifest.json"
#: default targets per chunk of :func:`solve_stream` (the unit that is written and resumed)
STREAM_CHUNK = 65536
_VERSION = 1


# ---------------------------------------------------------------------- pose rows
def quat_to_matrix(xyz_wxyz) -> np.ndarray:
    """(N, 7) rows ``x y z qw qx qy qz`` -> (N, 4, 4) poses (quaternion normalised)."""
    A = np.asarray(xyz_wxyz, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] != 7:
        raise ValueError(f"quaternion rows must have shape (N, 7), got {A.shape}")
    p, qv = A[:, :3], A[:, 3:]
    n = np.linalg.norm(qv, axis=1, keepdims=True)
    if np.any(~(n >= 1e-9)):
        i = int(np.argmax(~(n[:, 0] >= 1e-9)))
        raise ValueError(f"row {i + 1}: the quaternion has zero or non-finite norm")
    w, x, y, z = (qv / n).T
    R = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    T = np.zeros((len(p), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def rows_to_poses(A: np.ndarray, what: str, first_row: int = 0) -> np.ndarray:
    """An array of shape (N, 4, 4), (N, 16) or (N, 7) -> poses (N, 4, 4) float64; a bad row
    is a ``ValueError`` naming ``what`` and the row (1-based, counted from ``first_row``)."""
    A = np.asarray(A)
    if A.dtype.kind not in "fiu":
        raise ValueError(f"{what}: expected numbers, got an array of dtype {A.dtype}")
    A = A.astype(np.float64)
    if A.shape[:1] == (0,):
        raise ValueError(f"{what}: no target poses")
    if A.ndim == 3 and A.shape[1:] == (4, 4):
        T = A
    elif A.ndim == 2 and A.shape[1] == 16:
        T = A.reshape(-1, 4, 4)
    elif A.ndim == 2 and A.shape[1] == 7:
        bad = np.nonzero(~np.all(np.isfinite(A), axis=1))[0]
        if bad.size:
            raise ValueError(f"{what}: row {first_row + bad[0] + 1} has non-finite values")
        try:
            return quat_to_matrix(A)
        except ValueError as exc:
            msg = str(exc)
            if msg.startswith("row "):
                r = int(msg.split()[1].rstrip(":"))
                msg = f"row {first_row + r}:" + msg.split(":", 1)[1]
            raise ValueError(f"{what}: {msg}") from None
    else:
        raise ValueError(f"{what}: expected (N, 4, 4) poses or rows of 16 (row-major 4x4) or 7 "
                         f"(x y z qw qx qy qz) values, got an array of shape {A.shape}")
    bad = np.nonzero(~np.all(np.isfinite(T), axis=(1, 2)))[0]
    if bad.size:
        raise ValueError(f"{what}: pose {first_row + bad[0] + 1} has non-finite values")
    bad = np.nonzero(np.max(np.abs(T[:, 3] - [0, 0, 0, 1]), axis=1) > 1e-6)[0]
    if bad.size:
        raise ValueError(f"{what}: pose {first_row + bad[0] + 1}: the last row of a 4x4 pose "
                         f"must be 0 0 0 1, got {T[bad[0], 3].tolist()}")
    return T


# ---------------------------------------------------------------------- chunked readers
class TargetReader:
    """Random access to the target poses of a file without loading it: ``len(reader)``
    targets, ``reader.read(a, b)`` -> poses ``(b - a, 4, 4)`` float64 (validated). Use
    :func:`open_targets`; close with ``reader.close()`` or a ``with`` block."""

    def __init__(self, path: str, n: int, width: tuple):
        self.path = str(path)
        self.n = int(n)
        self.width = width   # shape of one row: (4, 4), (16,) or (7,)

    def __len__(self) -> int:
        return self.n

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        pass

    def _rows(self, a: int, b: int) -> np.ndarray:  # pragma: no cover - every reader has one
        raise NotImplementedError

    def read(self, a: int, b: int) -> np.ndarray:
        if not 0 <= a <= b <= self.n:
            raise ValueError(f"{self.path}: rows {a}:{b} are outside the file's {self.n} "
                             f"targets")
        return rows_to_poses(self._rows(a, b), self.path, first_row=a)


def _check_width(path, shape, dtype) -> tuple:
    if dtype.kind not in "fiu":
        raise ValueError(f"{path}: expected numbers, got an array of dtype {dtype}")
    if len(shape) == 3 and shape[1:] == (4, 4):
        return (4, 4)
    if len(shape) == 2 and shape[1] in (16, 7):
        return (shape[1],)
    raise ValueError(f"{path}: expected (N, 4, 4) poses or rows of 16 (row-major 4x4) or 7 "
                     f"(x y z qw qx qy qz) values, got an array of shape {tuple(shape)}")


class _NpyReader(TargetReader):
    """A ``.npy`` file memory-mapped one chunk at a time (the mapping of a chunk is dropped
    once its rows are copied, so the file's pages never pile up in the process)."""

    def __init__(self, path):
        try:
            a = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a readable .npy file ({exc})") from None
        if not isinstance(a, np.ndarray):
            raise ValueError(f"{path}: not a .npy array (an .npz archive renamed?)")
        width = _check_width(path, a.shape, a.dtype)
        self._dtype, self._shape = a.dtype, a.shape
        self._offset = a.offset if isinstance(a, np.memmap) else None
        self._fortran = a.ndim > 1 and a.flags.f_contiguous and not a.flags.c_contiguous
        del a
        super().__init__(path, self._shape[0], width)

    def _rows(self, a, b):
        if self._offset is None or self._fortran or a == b:
            return np.array(np.load(self.path, mmap_mode="r", allow_pickle=False)[a:b])
        row = tuple(self._shape[1:])
        size = self._dtype.itemsize * int(np.prod(row))
        m = np.memmap(self.path, dtype=self._dtype, mode="r", offset=self._offset + a * size,
                      shape=(b - a,) + row)
        out = np.array(m)
        del m
        return out


class _NpzReader(TargetReader):
    """An array member of an ``.npz`` read in place (rows at their byte offset), compressed
    or not."""

    def __init__(self, path):
        try:
            self._zip = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{path}: not an npz archive ({exc})") from None
        names = [n[:-4] for n in self._zip.namelist() if n.endswith(".npy")]
        keys = [k for k in ("T", "poses", "targets") if k in names]
        if not keys and len(names) != 1:
            self._zip.close()
            raise ValueError(f"{path}: npz must hold an array named T, poses or targets (or a "
                             f"single array); found {names}")
        self._member = (keys[0] if keys else names[0]) + ".npy"
        self._f = self._zip.open(self._member)
        try:
            version = np.lib.format.read_magic(self._f)
            read = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                    np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = read(self._f)
        except ValueError as exc:
            self.close()
            raise ValueError(f"{path}: member {self._member} is not a readable array "
                             f"({exc})") from None
        if dtype.hasobject:
            self.close()
            raise ValueError(f"{path}: member {self._member} holds Python objects, not numbers")
        self._offset = self._f.tell()
        self._dtype = dtype
        width = _check_width(path, shape, dtype)
        self._fortran = fortran and len(shape) > 1
        self._row_items = int(np.prod(shape[1:]))
        self._shape = shape
        self._all = None
        super().__init__(path, shape[0], width)

    def _rows(self, a, b):
        if self._fortran:  # column-major: rows are not contiguous; read the member once
            if self._all is None:
                self._all = np.load(self._zip.open(self._member), allow_pickle=False)
            return np.array(self._all[a:b])
        size = self._dtype.itemsize * self._row_items
        self._f.seek(self._offset + a * size)
        buf = self._f.read((b - a) * size)
        if len(buf) != (b - a) * size:
            raise ValueError(f"{self.path}: member {self._member} is truncated")
        return np.frombuffer(buf, dtype=self._dtype).reshape((b - a,) + tuple(self._shape[1:]))

    def close(self):
        for f in ("_f", "_zip"):
            h = getattr(self, f, None)
            if h is not None:
                h.close()
                setattr(self, f, None)


def _numeric_columns(path, names, types):
    import pyarrow as pa

    cols = list(zip(names, types))
    if cols and cols[0][0] == "target" and pa.types.is_integer(cols[0][1]):
        cols = cols[1:]
    bad = [n for n, t in cols if not (pa.types.is_integer(t) or pa.types.is_floating(t))]
    if bad:
        raise ValueError(f"{path}: parquet columns must be numbers; not numeric: {bad}")
    if len(cols) not in (16, 7):
        raise ValueError(f"{path}: expected 16 (row-major 4x4) or 7 (x y z qw qx qy qz) "
                         f"numeric columns, got {len(cols)}: {[n for n, _ in cols]}")
    return [n for n, _ in cols]


class _ParquetReader(TargetReader):
    """Row groups of a parquet file, one (or a few) at a time."""

    def __init__(self, path):
        import pyarrow.parquet as pq

        try:
            self._pf = pq.ParquetFile(path)
        except Exception as exc:  # pyarrow raises its own error types
            raise ValueError(f"{path}: not a readable parquet file ({exc})") from None
        schema = self._pf.schema_arrow
        self._cols = _numeric_columns(path, schema.names, schema.types)
        md = self._pf.metadata
        self._starts = np.cumsum([0] + [md.row_group(i).num_rows
                                        for i in range(md.num_row_groups)])
        super().__init__(path, md.num_rows, (len(self._cols),))

    def _rows(self, a, b):
        if a == b:
            return np.zeros((0, self.width[0]))
        g0 = int(np.searchsorted(self._starts, a, side="right") - 1)
        g1 = int(np.searchsorted(self._starts, b, side="left"))
        tab = self._pf.read_row_groups(list(range(g0, g1)), columns=self._cols)
        A = np.column_stack([tab.column(c).to_numpy(zero_copy_only=False).astype(np.float64)
                             for c in self._cols])
        off = a - int(self._starts[g0])
        return A[off:off + (b - a)]

    def close(self):
        self._pf = None


class _CsvReader(TargetReader):
    """A CSV / TXT file: one pass records the byte offset of every ``block``-th data line,
    reads then seek there."""

    BLOCK = 4096

    def __init__(self, path):
        offsets, n, width, header = [], 0, None, False
        try:
            with open(path, "rb") as f:
                pos = 0
                first = True
                for raw in f:
                    ln = raw.decode("utf-8")
                    here, pos = pos, pos + len(raw)
                    if not ln.strip():
                        continue
                    if first:
                        first = False
                        if any(c.isalpha() for c in ln.lower().replace("e", "")
                               .replace("nan", "").replace("inf", "")):
                            header = True
                            continue
                    if n % self.BLOCK == 0:
                        offsets.append(here)
                    if width is None:
                        width = len(ln.replace(";", ",").split(","))
                    n += 1
        except UnicodeDecodeError as exc:
            raise ValueError(f"cannot read {path}: {exc}") from None
        if n == 0:
            raise ValueError(f"{path}: no target rows")
        self._offsets = offsets
        self._header = header
        super().__init__(path, n, (width,))

    def _rows(self, a, b):
        rows = []
        k = a // self.BLOCK
        skip = a - k * self.BLOCK
        with open(self.path, "rb") as f:
            f.seek(self._offsets[k])
            i = k * self.BLOCK
            for raw in f:
                ln = raw.decode("utf-8")
                if not ln.strip():
                    continue
                if skip:
                    skip -= 1
                    i += 1
                    continue
                try:
                    vals = [float(v) for v in ln.replace(";", ",").split(",")]
                except ValueError:
                    raise ValueError(f"{self.path}: data row {i + 1} is not a row of numbers: "
                                     f"{ln.strip()[:60]!r}") from None
                if len(vals) != self.width[0]:
                    raise ValueError(f"{self.path}: data row {i + 1} has {len(vals)} values, "
                                     f"the first row {self.width[0]}")
                rows.append(vals)
                i += 1
                if i >= b:
                    break
        return np.asarray(rows, dtype=np.float64).reshape(len(rows), self.width[0])


def open_targets(path) -> TargetReader:
    """A :class:`TargetReader` for a ``.npy``, ``.npz``, ``.parquet`` (``.pq``), ``.csv`` or
    ``.txt`` target file (layouts: the module docstring). A missing file, an unknown type or
    a malformed layout is a ``ValueError`` naming the file."""
    path = os.fspath(path)
    low = path.lower()
    if not os.path.exists(path):
        raise ValueError(f"targets file {path} does not exist")
    if os.path.isdir(path):
        raise ValueError(f"targets file {path} is a directory")
    try:
        if low.endswith(".npy"):
            return _NpyReader(path)
        if low.endswith(".npz"):
            return _NpzReader(path)
        if low.endswith(".parquet") or low.endswith(".pq"):
            return _ParquetReader(path)
        if low.endswith(".csv") or low.endswith(".txt"):
            return _CsvReader(path)
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    raise ValueError(f"{path}: unknown targets file type (use .npy, .npz, .parquet, .csv or "
                     f".txt)")


# ---------------------------------------------------------------------- parts and manifest
def _parts_dir(out_path: str) -> str:
    return out_path + ".parts"


def _part_name(k: int) -> str:
    return f"part-{k:09d}.parquet"


def part_paths(out_path) -> list:
    """The finished part files of an unfinished :func:`solve_stream` run into ``out_path``,
    in chunk order."""
    d = _parts_dir(os.fspath(out_path))
    if not os.path.isdir(d):
        return []
    return [os.path.join(d, f) for f in sorted(os.listdir(d))
            if f.startswith("part-") and f.endswith(".parquet")]


def _atomic_write_bytes(path: str, data: bytes) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _write_part(path: str, df) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _describe_kwargs(kw: dict) -> dict:
    """The solve arguments as JSON (arrays by value, other objects by repr), so a resumed run
    can check it continues the same computation."""
    out = {}
    for k in sorted(kw):
        v = kw[k]
        if isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
        else:
            try:
                a = np.asarray(v)
                out[k] = a.tolist() if a.dtype.kind in "biuf" and a.size <= 4096 else repr(v)
            except Exception:
                out[k] = repr(v)
    return out


def merge_results(paths, out_path) -> int:
    """Join parquet result files (the parts of a run, or the per-process files of a
    multi-process run) into ``out_path`` (atomically), sorted by ``target``; every target index
    must appear exactly once. Returns the number of rows."""
    import pyarrow.parquet as pq

    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise ValueError("paths: no result files to merge")
    firsts = []
    for p in paths:
        try:
            pf = pq.ParquetFile(p)
        except Exception as exc:
            raise ValueError(f"{p}: not a readable parquet file ({exc})") from None
        if pf.metadata.num_rows == 0:
            continue
        t = pf.read_row_group(0, columns=["target"]).column(0)
        firsts.append((int(t[0].as_py()), p))
    firsts.sort()
    out_path = os.fspath(out_path)
    tmp = f"{out_path}.tmp-{os.getpid()}"
    writer, expect, n = None, (firsts[0][0] if firsts else 0), 0
    try:
        for _, p in firsts:
            pf = pq.ParquetFile(p)
            for g in range(pf.metadata.num_row_groups):
                tab = pf.read_row_group(g)
                idx = tab.column("target").to_numpy()
                if idx.size and not (idx[0] == expect and np.all(np.diff(idx) == 1)):
                    raise ValueError(f"{p}: targets {int(idx[0])}.. do not continue at "
                                     f"{expect}: a target is missing or duplicated")
                expect += idx.size
                n += idx.size
                if writer is None:
                    writer = pq.ParquetWriter(tmp, tab.schema)
                writer.write_table(tab)
        if writer is None:
            raise ValueError("paths: the result files hold no rows")
        writer.close()
        writer = None
        os.replace(tmp, out_path)
    finally:
        if writer is not None:
            writer.close()
        if os.path.exists(tmp):
            os.remove(tmp)
    return n


def _finalize(parts_dir, out_path, chunks, manifest):
    """Join the parts (one row group each) into ``out_path`` with the manifest as file
    metadata, checking every target of the range appears once, in order."""
    import pyarrow.parquet as pq

    tmp = f"{out_path}.tmp-{os.getpid()}"
    writer = None
    expect = manifest["start"]
    solved = 0
    try:
        for k, a, b in chunks:
            tab = pq.read_table(os.path.join(parts_dir, _part_name(k)))
            idx = tab.column("target").to_numpy()
            if idx.size != b - a or idx[0] != a or np.any(np.diff(idx) != 1) or a != expect:
                raise ValueError(f"{parts_dir}: part {k} does not hold targets {a}:{b}; "
                                 f"remove the folder and run again")
            expect = b
            solved += int(np.sum(tab.column("success").to_numpy(zero_copy_only=False)))
            if writer is None:
                meta = dict(tab.schema.metadata or {})
                meta[b"jaxik"] = json.dumps(manifest).encode()
                writer = pq.ParquetWriter(tmp, tab.schema.with_metadata(meta))
            writer.write_table(tab.replace_schema_metadata(writer.schema.metadata))
        writer.close()
        writer = None
        os.replace(tmp, out_path)
    finally:
        if writer is not None:
            writer.close()
        if os.path.exists(tmp):
            os.remove(tmp)
    return solved


def _clear_parts(d: str) -> None:
    if not os.path.isdir(d):
        return
    for f in os.listdir(d):
        if f.startswith("part-") or f.startswith(MANIFEST):
            os.remove(os.path.join(d, f))
    try:
        os.rmdir(d)
    except OSError as exc:
        raise ValueError(f"{d}: cannot remove the parts folder (files of another program "
                         f"in it?): {exc}") from None


def _stored_manifest(out_path: str):
    import pyarrow.parquet as pq

    try:
        meta = pq.ParquetFile(out_path).schema_arrow.metadata or {}
    except Exception:
        return None
    raw = meta.get(b"jaxik")
    return json.loads(raw) if raw else None


def _count_solved(path: str) -> int:
    import pyarrow.parquet as pq

    col = pq.read_table(path, columns=["success"]).column(0)
    return int(np.sum(col.to_numpy(zero_copy_only=False)))


def _fmt_time(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60}:{s % 60:02d}"


# ---------------------------------------------------------------------- the stream
def solve_stream(chain, targets_path, out_path, *, chunk_size: int = STREAM_CHUNK,
                 resume: bool = False, progress=True, share=None, dtype=None,
                 **solve_kwargs) -> dict:
    """Solve every target of ``targets_path`` into the parquet file ``out_path``, chunk by
    chunk, resumable (see the module docstring).

    ``chunk_size``: targets per chunk, the unit that is written and resumed (the chunks are
    rows ``[k * chunk_size, (k + 1) * chunk_size)`` of the file). ``resume``: continue an
    interrupted run (its ``<out>.parts`` folder), solving only the chunks not yet written; the
    settings (targets file, its size and time stamp, ``chunk_size``, ``share``, the solve
    arguments) must be the ones it started with. A finished ``out_path`` with the same settings
    is left as it is. Without ``resume`` a previous unfinished run's parts are discarded.
    ``progress``: True prints a status line with the rate and the ETA on stderr; a callable
    receives ``dict(done, total, solved, chunks_done, chunks, elapsed, eta)`` after every chunk;
    False: silent. ``share``: ``(start, stop)``, solve only these rows (whole chunks, e.g.
    :func:`jaxik.distributed.process_share` in a multi-process run). ``dtype``: the targets'
    float dtype (default float64; jax computes in float32 without x64).
    ``solve_kwargs`` go to :func:`jaxik.solve_batch` (``config``, ``seeds``, ``seed``,
    ``workers``, its own ``chunk_size`` as ``piece_size``, overrides...).

    Returns a summary dict (``n`` targets, ``solved``, ``chunks``, ``skipped`` chunks found
    finished, ``new`` targets solved by this call, ``seconds``, ``out``). Interrupted by KeyboardInterrupt, the finished chunks stay
    written and the interrupt propagates.
    """
    from .chain import Chain
    from .multistart.api import solve_batch

    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or \
            chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    chunk_size = int(chunk_size)
    if not (progress is False or progress is None or progress is True or callable(progress)):
        raise ValueError(f"progress must be True, False or a callable, got {progress!r}")
    out_path = os.fspath(out_path)
    if not out_path.lower().endswith(".parquet"):
        raise ValueError(f"out_path {out_path}: a stream writes a .parquet file")
    if os.path.isdir(out_path):
        raise ValueError(f"out_path {out_path} is a directory")
    folder = os.path.dirname(os.path.abspath(out_path))
    if not os.path.isdir(folder):
        raise ValueError(f"out_path {out_path}: directory {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"out_path {out_path}: directory {folder} is not writable")
    piece = solve_kwargs.pop("piece_size", None)
    dtype = np.dtype(np.float64 if dtype is None else dtype)
    if dtype.kind != "f":
        raise ValueError(f"dtype must be a float dtype, got {dtype}")

    reader = open_targets(targets_path)
    with reader:
        N = len(reader)
        if share is None:
            start, stop = 0, N
        else:
            try:
                start, stop = (int(share[0]), int(share[1]))
            except (TypeError, ValueError, IndexError):
                raise ValueError(f"share must be (start, stop), got {share!r}") from None
            if not 0 <= start <= stop <= N or (start % chunk_size and start != N):
                raise ValueError(f"share {share!r} must lie in [0, {N}] and start at a "
                                 f"multiple of chunk_size ({chunk_size})")
        if start == stop:
            raise ValueError(f"{reader.path}: no target poses" if N == 0 else
                             f"share {share!r}: no targets to solve")
        st = os.stat(reader.path)
        manifest = dict(version=_VERSION, targets=os.path.abspath(reader.path),
                        targets_size=st.st_size, targets_mtime_ns=st.st_mtime_ns, n=N,
                        start=start, stop=stop, chunk_size=chunk_size, dtype=dtype.name,
                        robot=getattr(chain, "name", ""), dof=int(chain.dof),
                        joints=list(chain.active_joint_names), piece_size=piece,
                        solve=_describe_kwargs(solve_kwargs))
        chunks = [(k, a, min(a + chunk_size, stop))
                  for k, a in ((a // chunk_size, a) for a in range(start, stop, chunk_size))]
        pdir = _parts_dir(out_path)
        t0 = time.perf_counter()
        if resume and not os.path.isdir(pdir) and os.path.exists(out_path):
            old = _stored_manifest(out_path)
            if old == manifest:
                solved = int(_count_solved(out_path))
                return dict(n=stop - start, solved=solved, chunks=len(chunks),
                            skipped=len(chunks), new=0, seconds=0.0, out=out_path)
        if os.path.isdir(pdir):
            mpath = os.path.join(pdir, MANIFEST)
            old = None
            if os.path.exists(mpath):
                with open(mpath, encoding="utf-8") as f:
                    try:
                        old = json.load(f)
                    except ValueError:
                        old = None
            if resume and old is not None and old != manifest:
                diff = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
                raise ValueError(f"resume: {pdir} belongs to a run with other settings "
                                 f"({', '.join(diff)} differ); run without resume to start "
                                 f"over")
            if not resume or old is None:
                _clear_parts(pdir)
        os.makedirs(pdir, exist_ok=True)
        for f in os.listdir(pdir):  # temporary files of a killed run
            if ".tmp-" in f:
                os.remove(os.path.join(pdir, f))
        _atomic_write_bytes(os.path.join(pdir, MANIFEST),
                            json.dumps(manifest, indent=1).encode())
        done_set = {k for k, _, _ in chunks
                    if os.path.exists(os.path.join(pdir, _part_name(k)))}
        todo = [c for c in chunks if c[0] not in done_set]
        total = stop - start
        state = dict(done=sum(b - a for k, a, b in chunks if k in done_set), solved=0,
                     fresh=0, t_first=None)
        names = list(chain.active_joint_names)

        def report(final=False):
            if not progress:
                return
            el = time.perf_counter() - t0
            # rate over the chunks after the first one solved here (the first compiles)
            if state["t_first"] is not None and state["fresh"] > state["first_n"]:
                rate = (state["fresh"] - state["first_n"]) / max(
                    time.perf_counter() - state["t_first"], 1e-9)
            else:
                rate = state["fresh"] / max(el, 1e-9)
            left = total - state["done"]
            eta = left / rate if rate > 0 else float("inf")
            info = dict(done=state["done"], total=total, solved=state["solved"],
                        chunks_done=len(chunks) - len(todo) + state.get("n_new", 0),
                        chunks=len(chunks), elapsed=el, eta=eta)
            if callable(progress) and progress is not True:
                progress(info)
                return
            pct = 100.0 * info["done"] / max(total, 1)
            eta_s = _fmt_time(eta) if np.isfinite(eta) else "?"
            print(f"\rsolve_stream: {info['done']:,}/{total:,} ({pct:.1f} %), chunk "
                  f"{info['chunks_done']}/{len(chunks)}, {rate:,.0f} targets/s, elapsed "
                  f"{_fmt_time(el)}, ETA {eta_s}   ", end="\n" if final else "",
                  file=sys.stderr, flush=True)

        report()
        state["n_new"] = 0
        for k, a, b in todo:
            T = reader.read(a, b).astype(dtype)
            r = solve_batch(chain, T, chunk_size=piece, **solve_kwargs)
            df = r.to_dataframe(joint_names=names).reset_index()
            df["target"] = np.arange(a, b, dtype=np.int64)
            _write_part(os.path.join(pdir, _part_name(k)), df)
            state["done"] += b - a
            state["fresh"] += b - a
            state["n_new"] += 1
            state["solved"] += int(df["success"].sum())
            if state["t_first"] is None:
                state["t_first"], state["first_n"] = time.perf_counter(), b - a
            report()
        report(final=True)
        solved = _finalize(pdir, out_path, chunks, manifest)
        _clear_parts(pdir)
    return dict(n=total, solved=solved, chunks=len(chunks), skipped=len(done_set),
                new=state["fresh"],
                seconds=time.perf_counter() - t0, out=out_path)
