"""The manifest of a :func:`jaxik.stream.solve_stream` run: a JSON record of everything that
decides the answer, written beside the parts of an unfinished run (``manifest.json``) and into
the finished parquet file's metadata (key ``jaxik``), so that a resumed run can check it
continues the same computation.

What is recorded: the targets file (absolute path, size, modification time), the rows solved
(``n``, ``start``, ``stop``), ``chunk_size``, the targets' ``dtype``, the
chain, every solve argument passed on to :func:`jaxik.solve_batch` (``config``, ``seeds``,
``seed``, ``q0``, overrides, ...), the jaxik version and the manifest's own ``format``.
The solve arguments ``workers`` and ``devices`` (:data:`UNRECORDED`) and ``piece_size`` (the
pieces :func:`jaxik.solve_batch` splits a chunk into) decide only how the work is scheduled,
not a target's answer, so a run may be resumed with other values of them.

Each value is described by :func:`describe`, completely and identically in every process:
arrays by a content hash, dataclasses (:class:`jaxik.Chain`, :class:`jaxik.SolverConfig`,
metrics) field by field, other pytrees by their tree structure and their leaves.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import types

import jax
import numpy as np

__all__ = ["MANIFEST", "FORMAT", "UNRECORDED", "describe", "array_digest", "build_manifest",
           "differences", "read_parts_manifest", "read_file_manifest"]

#: name of the manifest file in the parts folder of an unfinished run
MANIFEST = "manifest.json"
#: version of the manifest's layout (a manifest of another layout never matches)
FORMAT = 2
#: solve arguments left out of the manifest: they change how the work is scheduled, not the
#: answer, so a run may be resumed with other values
UNRECORDED = ("workers", "devices")
#: sequences longer than this are recorded by a hash of their items' descriptions
LONG_SEQUENCE = 64

_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def _jaxik_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("jaxik")
    except metadata.PackageNotFoundError:    # a source tree on sys.path, not installed
        return "unknown"


def _type_name(v) -> str:
    t = type(v)
    return f"{t.__module__}.{t.__qualname__}"


def array_digest(a) -> str:
    """sha256 (hex) of an array's dtype, shape and the raw bytes of a C-contiguous copy: equal
    for equal contents whatever the memory layout (a transposed view, a jax array), different
    when one entry, the dtype or the shape differs."""
    a = np.ascontiguousarray(np.asarray(a))
    h = hashlib.sha256()
    h.update(a.dtype.str.encode())
    h.update(repr(tuple(a.shape)).encode())
    h.update(a.tobytes())
    return h.hexdigest()


def _sequence(items: list, kind: str):
    if len(items) <= LONG_SEQUENCE:
        return {f"__{kind}__": items}
    text = json.dumps(items, sort_keys=True, separators=(",", ":"))
    return {f"__{kind}__": len(items), "sha256": hashlib.sha256(text.encode()).hexdigest()}


def describe(v):
    """A JSON value that describes ``v`` completely and stably (the same in every process):

    * ``None``, booleans, integers, strings and finite floats as themselves (non-finite floats
      as their ``repr``);
    * numpy and jax arrays and numpy scalars as ``{"__array__": sha256, "dtype", "shape"}``
      (:func:`array_digest`: content, not ``repr``, which numpy shortens for large arrays);
      object arrays item by item;
    * dataclasses and named tuples as ``{"__type__": class, field: description, ...}``
      (every field, static and array);
    * lists, tuples and dicts item by item (more than :data:`LONG_SEQUENCE` items: their
      count and a hash of the items' descriptions);
    * other registered pytrees as their class, their tree structure (``str`` of the treedef,
      object addresses removed) and the descriptions of their leaves;
    * functions and classes by module and qualified name, any other object by its class and
      ``repr`` (object addresses removed).
    """
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, int) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return float(v) if math.isfinite(v) else {"__float__": repr(float(v))}
    if isinstance(v, (np.ndarray, np.generic, jax.Array)):
        a = np.asarray(v)
        if a.dtype.kind == "O":
            return {"__objects__": list(a.shape),
                    **_sequence([describe(x) for x in a.ravel().tolist()], "items")}
        return {"__array__": array_digest(a), "dtype": a.dtype.str, "shape": list(a.shape)}
    if isinstance(v, (bytes, bytearray)):
        return {"__bytes__": hashlib.sha256(bytes(v)).hexdigest()}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        out = {"__type__": _type_name(v)}
        for f in dataclasses.fields(v):
            out[f.name] = describe(getattr(v, f.name))
        return out
    if isinstance(v, tuple) and hasattr(type(v), "_fields"):       # a named tuple
        return {"__type__": _type_name(v), **{k: describe(x) for k, x in zip(v._fields, v)}}
    if isinstance(v, (list, tuple)):
        return _sequence([describe(x) for x in v], "list" if isinstance(v, list) else "tuple")
    if isinstance(v, dict):
        keys = sorted(v, key=repr)
        return {"__dict__": {(k if isinstance(k, str) else repr(k)): describe(v[k])
                             for k in keys}}
    if isinstance(v, (types.FunctionType, types.BuiltinFunctionType, type)):
        return {"__callable__": f"{v.__module__}.{v.__qualname__}"}
    leaves, treedef = jax.tree_util.tree_flatten(v)
    if not jax.tree_util.treedef_is_leaf(treedef):
        return {"__type__": _type_name(v), "__treedef__": _ADDRESS.sub("", str(treedef)),
                **_sequence([describe(x) for x in leaves], "leaves")}
    return {"__object__": _type_name(v), "repr": _ADDRESS.sub("", repr(v))}


def build_manifest(*, targets_path, n, start, stop, chunk_size, dtype, chain,
                   solve_kwargs: dict) -> dict:
    """The manifest of a run (module docstring), as it reads back from JSON."""
    st = os.stat(targets_path)
    solve = {k: describe(solve_kwargs[k]) for k in sorted(solve_kwargs)
             if k not in UNRECORDED}
    m = dict(format=FORMAT, jaxik=_jaxik_version(), targets=os.path.abspath(targets_path),
             targets_size=st.st_size, targets_mtime_ns=st.st_mtime_ns, n=int(n),
             start=int(start), stop=int(stop), chunk_size=int(chunk_size),
             dtype=np.dtype(dtype).name,
             chain=describe(chain), solve=solve)
    return json.loads(json.dumps(m))


def differences(old, new, path: str = "") -> list:
    """The dotted names of the fields in which two manifests (or descriptions) differ, e.g.
    ``["chunk_size", "solve.config.pos_tol", "solve.q0"]``; empty when they are equal."""
    if old == new:
        return []
    if not (isinstance(old, dict) and isinstance(new, dict)) or "__array__" in old or \
            "__array__" in new or old.get("__type__") != new.get("__type__"):
        return [path or "manifest"]
    out = []
    missing = object()
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, missing), new.get(k, missing)
        if a == b:
            continue
        sub = path if k.startswith("__") else (f"{path}.{k}" if path else k)
        if a is missing or b is missing:
            out.append(sub)
        else:
            out.extend(differences(a, b, sub))
    return list(dict.fromkeys(out)) or [path or "manifest"]


def _unreadable(where: str, exc, remedy: str) -> ValueError:
    return ValueError(f"{where}: the manifest of the previous run cannot be read ({exc}); "
                      f"{remedy}")


def read_parts_manifest(parts_dir: str):
    """The manifest stored in the parts folder of an unfinished run, or None when the folder
    holds no manifest file (no previous run to continue). Raises ``ValueError`` naming the
    file when it exists but cannot be read or is not a manifest."""
    path = os.path.join(parts_dir, MANIFEST)
    remedy = f"delete the folder {parts_dir} or run without resume to start over"
    try:
        with open(path, encoding="utf-8") as f:
            m = json.load(f)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:    # ValueError: bad JSON or bad UTF-8
        raise _unreadable(path, exc, remedy) from None
    if not isinstance(m, dict):
        raise _unreadable(path, f"a JSON {type(m).__name__}, not an object", remedy)
    return m


def read_file_manifest(out_path: str):
    """The manifest in the metadata of a finished result file, or None when ``out_path``
    does not exist or was not written by :func:`jaxik.stream.solve_stream` (no ``jaxik``
    metadata). Raises ``ValueError`` naming the file when it exists but is not a readable
    parquet file or its manifest is damaged."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    remedy = f"delete {out_path} or run without resume to solve it again"
    try:
        meta = pq.ParquetFile(out_path).schema_arrow.metadata or {}
    except FileNotFoundError:
        return None
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise _unreadable(out_path, exc, remedy) from None
    raw = meta.get(b"jaxik")
    if raw is None:
        return None
    try:
        m = json.loads(raw)
    except ValueError as exc:
        raise _unreadable(out_path, exc, remedy) from None
    if not isinstance(m, dict):
        raise _unreadable(out_path, f"a JSON {type(m).__name__}, not an object", remedy)
    return m
