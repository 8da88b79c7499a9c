"""The chunked, resumable run of :mod:`jaxik.stream`: :func:`solve_stream` (chunks solved
with :func:`jaxik.solve_batch`, each written atomically as a part file beside a manifest,
:mod:`jaxik.stream.manifest`, joined at the end), :func:`part_paths` and
:func:`merge_results` (per-process files joined)."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time

import numpy as np

from ..chain import Chain
from ..multistart.api import solve_batch
from .manifest import (MANIFEST, build_manifest, differences, read_file_manifest,
                       read_parts_manifest)
from .readers import open_targets

__all__ = ["solve_stream", "part_paths", "merge_results", "STREAM_CHUNK", "MANIFEST"]

#: default targets per chunk of :func:`solve_stream` (the unit that is written and resumed)
STREAM_CHUNK = 65536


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
    expect, n = (firsts[0][0] if firsts else 0), 0
    with _atomic_parquet(os.fspath(out_path)) as writer_for:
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
                writer_for(tab.schema).write_table(tab)
        if n == 0:
            raise ValueError("paths: the result files hold no rows")
    return n


@contextlib.contextmanager
def _atomic_parquet(out_path: str):
    """A parquet file written by row groups under a temporary name beside ``out_path`` and
    moved into place only when the block completes (removed on any error). Yields
    ``writer_for(schema)``: the file's writer, opened with ``schema`` on first use."""
    import pyarrow.parquet as pq

    tmp = f"{out_path}.tmp-{os.getpid()}"
    open_ = []

    def writer_for(schema):
        if not open_:
            open_.append(pq.ParquetWriter(tmp, schema))
        return open_[0]
    try:
        yield writer_for
        if open_:
            open_.pop().close()
            os.replace(tmp, out_path)
    finally:
        if open_:
            open_.pop().close()
        if os.path.exists(tmp):
            os.remove(tmp)


def _finalize(parts_dir, out_path, chunks, manifest):
    """Join the parts (one row group each) into ``out_path`` with the manifest as file
    metadata, checking every target of the range appears once, in order."""
    import pyarrow.parquet as pq

    expect = manifest["start"]
    solved = 0
    with _atomic_parquet(out_path) as writer_for:
        for k, a, b in chunks:
            tab = pq.read_table(os.path.join(parts_dir, _part_name(k)))
            idx = tab.column("target").to_numpy()
            if idx.size != b - a or idx[0] != a or np.any(np.diff(idx) != 1) or a != expect:
                raise ValueError(f"{parts_dir}: part {k} does not hold targets {a}:{b}; "
                                 f"remove the folder and run again")
            expect = b
            solved += int(np.sum(tab.column("success").to_numpy(zero_copy_only=False)))
            meta = dict(tab.schema.metadata or {})
            meta[b"jaxik"] = json.dumps(manifest).encode()
            writer = writer_for(tab.schema.with_metadata(meta))
            writer.write_table(tab.replace_schema_metadata(writer.schema.metadata))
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


def _count_solved(path: str) -> int:
    import pyarrow.parquet as pq

    col = pq.read_table(path, columns=["success"]).column(0)
    return int(np.sum(col.to_numpy(zero_copy_only=False)))


def _fmt_time(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60}:{s % 60:02d}"


# ---------------------------------------------------------------------- the stream
def _same_settings(old: dict, new: dict, what: str, instead: str) -> None:
    """Refuse to resume ``what`` when its stored manifest ``old`` differs from ``new``
    (the message names every differing field)."""
    diff = differences(old, new)
    if diff:
        raise ValueError(f"resume: {what} with other settings ({', '.join(diff)} differ); "
                         f"run without resume to {instead}")


def solve_stream(chain, targets_path, out_path, *, chunk_size: int = STREAM_CHUNK,
                 resume: bool = False, progress=True, share=None, dtype=None,
                 **solve_kwargs) -> dict:
    """Solve every target of ``targets_path`` into the parquet file ``out_path``, chunk by
    chunk, resumable (see the module docstring).

    ``chunk_size``: targets per chunk, the unit that is written and resumed (the chunks are
    rows ``[k * chunk_size, (k + 1) * chunk_size)`` of the file). ``resume``: continue an
    interrupted run (its ``<out>.parts`` folder), solving only the chunks not yet written.
    Everything that decides the answer must be what the run started with: the targets file
    (path, size, time stamp), the rows (``share``), ``chunk_size``, ``dtype``, the chain (its
    arrays and structure), every solve argument (arrays compared by content) and the jaxik
    version (:mod:`jaxik.stream.manifest`); otherwise resuming is refused with a message that
    names the fields that differ. ``workers`` and ``devices`` are passed on to
    :func:`jaxik.solve_batch` but not compared: they decide how the work is scheduled, not a
    target's answer, so a run may be resumed with another worker count. A finished
    ``out_path`` with the same settings is left as it is (with other settings resuming is
    refused). A manifest that cannot be read is an error naming the file. Without ``resume``
    a previous unfinished run's parts are discarded and ``out_path`` is solved again.
    ``progress``: True prints a status line with the rate and the ETA on stderr; a callable
    receives ``dict(done, total, solved, chunks_done, chunks, elapsed, eta)`` after every chunk;
    False: silent. ``share``: ``(start, stop)``, solve only these rows (whole chunks, e.g.
    :func:`jaxik.distributed.process_share` in a multi-process run). ``dtype``: the targets'
    float dtype (default float64; jax computes in float32 without x64).
    ``solve_kwargs`` go to :func:`jaxik.solve_batch` (``config``, ``seeds``, ``seed``,
    ``workers``, its own ``chunk_size`` as ``piece_size``, overrides...); ``workers``,
    ``devices`` and ``piece_size`` may change on resume (they do not change an answer).

    Returns a summary dict (``n`` targets, ``solved``, ``chunks``, ``skipped`` chunks found
    finished, ``new`` targets solved by this call, ``seconds``, ``out``). Interrupted by
    KeyboardInterrupt, the finished chunks stay written and the interrupt propagates.
    """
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
        manifest = build_manifest(targets_path=reader.path, n=N, start=start, stop=stop,
                                  chunk_size=chunk_size, dtype=dtype,
                                  chain=chain, solve_kwargs=solve_kwargs)
        chunks = [(k, a, min(a + chunk_size, stop))
                  for k, a in ((a // chunk_size, a) for a in range(start, stop, chunk_size))]
        pdir = _parts_dir(out_path)
        t0 = time.perf_counter()
        if resume and not os.path.isdir(pdir):
            old = read_file_manifest(out_path)     # None: no finished run to keep
            if old is not None:
                _same_settings(old, manifest, f"{out_path} is a finished run",
                               "solve it again")
                solved = int(_count_solved(out_path))
                return dict(n=stop - start, solved=solved, chunks=len(chunks),
                            skipped=len(chunks), new=0, seconds=0.0, out=out_path)
        if os.path.isdir(pdir):
            old = read_parts_manifest(pdir) if resume else None
            if old is not None:
                _same_settings(old, manifest, f"{pdir} belongs to a run", "start over")
            else:                                  # no run to continue: start over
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
