"""Several processes: :func:`initialize` starts ``jax.distributed`` from arguments,
environment variables or a cluster launcher, and :func:`process_share` gives each process its
contiguous share of a target file (whole chunks, so that the union of the shares is the
single-process answer)."""

from __future__ import annotations

import os

import jax
import numpy as np

from ..multistart.schedule import even_split

__all__ = ["initialize", "process_share", "process_index", "process_count"]

def _env_int(*names):
    for n in names:
        v = os.environ.get(n)
        if v not in (None, ""):
            try:
                return int(v)
            except ValueError:
                raise ValueError(f"environment variable {n} must be an integer, got "
                                 f"{v!r}") from None
    return None


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, *, local_device_ids=None,
               timeout_s: int | None = None) -> tuple[int, int]:
    """Start ``jax.distributed`` for a multi-process run and return ``(process_index,
    process_count)``; call it once per process, before any other jax computation.

    Each argument left None is read from the environment: ``coordinator_address`` from
    ``JAXIK_COORDINATOR`` or ``JAX_COORDINATOR_ADDRESS`` (``host:port`` of process 0),
    ``num_processes`` from ``JAXIK_NUM_PROCESSES``, ``JAX_NUM_PROCESSES`` or ``WORLD_SIZE``,
    ``process_id`` from ``JAXIK_PROCESS_ID``, ``JAX_PROCESS_ID`` or ``RANK``. Whatever is
    still unknown is left to jax's own cluster detection (SLURM, Open MPI, Kubernetes / TPU
    pods, ...). So the same command runs under any launcher that sets the process ids.
    A second call in a process that is already initialised returns the current index and
    count.
    """
    if jax.distributed.is_initialized():
        return jax.process_index(), jax.process_count()
    addr = coordinator_address or os.environ.get("JAXIK_COORDINATOR") or None
    if num_processes is None:
        num_processes = _env_int("JAXIK_NUM_PROCESSES", "JAX_NUM_PROCESSES", "WORLD_SIZE")
    if process_id is None:
        process_id = _env_int("JAXIK_PROCESS_ID", "JAX_PROCESS_ID", "RANK")
    for name, v, lo in (("num_processes", num_processes, 1), ("process_id", process_id, 0)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer))
                              or v < lo):
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    if num_processes is not None and process_id is not None and process_id >= num_processes:
        raise ValueError(f"process_id must be below num_processes ({num_processes}), got "
                         f"{process_id}")
    if addr is not None and (":" not in str(addr) or not str(addr).rsplit(":", 1)[1].isdigit()):
        raise ValueError(f"coordinator_address must be host:port, got {addr!r}")
    kw = {}
    if timeout_s is not None:
        kw["initialization_timeout"] = int(timeout_s)
    jax.distributed.initialize(coordinator_address=addr, num_processes=num_processes,
                               process_id=process_id, local_device_ids=local_device_ids, **kw)
    return jax.process_index(), jax.process_count()


def process_index() -> int:
    """This process's index (0 without :func:`initialize`)."""
    return jax.process_index()


def process_count() -> int:
    """Number of processes (1 without :func:`initialize`)."""
    return jax.process_count()


def process_share(n: int, chunk: int = 1, *, index: int | None = None,
                  count: int | None = None) -> tuple[int, int]:
    """``(start, stop)``: this process's contiguous share of ``n`` targets. The ``ceil(n /
    chunk)`` chunks of ``chunk`` targets are split as evenly as possible over the processes
    (the first ones one chunk more), so the shares are whole chunks and their union in process
    order is ``range(n)``. ``index`` / ``count`` default to ``jax.process_index()`` /
    ``jax.process_count()``."""
    for name, v, lo in (("n", n, 0), ("chunk", chunk, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    count = jax.process_count() if count is None else count
    index = jax.process_index() if index is None else index
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be a positive integer, got {count!r}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or \
            not 0 <= index < count:
        raise ValueError(f"index must be an integer in [0, {count}), got {index!r}")
    chunks = -(-int(n) // int(chunk))
    if chunks == 0:
        return 0, 0
    a, b = even_split(chunks, int(count))[index]
    return min(a * chunk, n), min(b * chunk, n)
