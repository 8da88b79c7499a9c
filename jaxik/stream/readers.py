"""Chunked readers of target files (``.npy``, ``.npz``, ``.parquet``, ``.csv`` / ``.txt``) and
the pose-row conversions of :mod:`jaxik.stream`."""

from __future__ import annotations

import abc
import os
import zipfile

import numpy as np

__all__ = ["open_targets", "TargetReader", "rows_to_poses", "quat_to_matrix"]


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
        raise ValueError(f"row {i} (0-based): the quaternion has zero or non-finite norm")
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
    is a ``ValueError`` naming ``what`` and the row (0-based, the row's index in the file: counted
    from ``first_row``)."""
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
            raise ValueError(f"{what}: row {first_row + bad[0]} (0-based) has non-finite values")
        try:
            return quat_to_matrix(A)
        except ValueError as exc:
            msg = str(exc)
            if msg.startswith("row "):
                r = int(msg.split()[1])
                msg = f"row {first_row + r} (0-based):" + msg.split(":", 1)[1]
            raise ValueError(f"{what}: {msg}") from None
    else:
        raise ValueError(f"{what}: expected (N, 4, 4) poses or rows of 16 (row-major 4x4) or 7 "
                         f"(x y z qw qx qy qz) values, got an array of shape {A.shape}")
    bad = np.nonzero(~np.all(np.isfinite(T), axis=(1, 2)))[0]
    if bad.size:
        raise ValueError(f"{what}: pose {first_row + bad[0]} (0-based) has non-finite values")
    bad = np.nonzero(np.max(np.abs(T[:, 3] - [0, 0, 0, 1]), axis=1) > 1e-6)[0]
    if bad.size:
        raise ValueError(f"{what}: pose {first_row + bad[0]} (0-based): the last row of a 4x4 pose "
                         f"must be 0 0 0 1, got {T[bad[0], 3].tolist()}")
    return T


# ---------------------------------------------------------------------- chunked readers
class TargetReader(abc.ABC):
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

    @abc.abstractmethod
    def _rows(self, a: int, b: int) -> np.ndarray:
        """Rows ``a:b`` of the file as an array, before validation."""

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
