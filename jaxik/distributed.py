"""Several devices and several processes: sharded targets, chunks spread over devices, and the
multi-host set-up.

* :func:`solve_sharded`: targets ``T`` (a ``jax.Array`` with a ``NamedSharding`` that splits
  its first axis over a 1-D mesh of devices) are solved shard by shard, each on its own device,
  in one compiled SPMD program (``jax.shard_map`` over :func:`jaxik.solve`); the result's arrays
  are sharded the same way. Each shard's answer is the one :func:`jaxik.solve` gives for that
  shard on one device. This works across processes too: under :func:`initialize` a mesh may
  span the devices of every process, and each process computes its addressable shards.
* :func:`solve_batch_on_devices`: a host array of targets split into pieces that run on the
  given devices at once (one thread per device); each piece is :func:`jaxik.solve` of that
  piece, so the answer equals :func:`jaxik.solve_batch` with the same pieces on one device.
* :func:`initialize` / :func:`process_share`: start ``jax.distributed`` from arguments,
  environment variables or a cluster launcher, and give each process its contiguous share of a
  target file (whole chunks, so that the union of the shares is the single-process answer).

On a CPU host, ``XLA_FLAGS=--xla_force_host_platform_device_count=D`` (set before jax is
imported) makes ``D`` host devices; one compiled solve runs on about one core, so several host
devices (or :func:`jaxik.solve_batch`'s worker threads) are the way to use every core.

Compilation is per device assignment: :func:`solve_sharded` compiles one program for the whole
mesh, :func:`solve_batch_on_devices` one program per device (once per process and shape).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from .chain import Chain
from .multistart.api import DEVICE_HANDLERS, POOL_CHUNK, even_split, pieces, solve
from .solvers.inputs import check_targets, is_concrete
from .solvers.result import IKResult

__all__ = ["solve_sharded", "solve_batch_on_devices", "is_sharded", "initialize",
           "process_share", "process_index", "process_count", "TRACE_COUNT"]

#: incremented each time :func:`solve_sharded`'s program is traced (tests assert no recompiles)
TRACE_COUNT = {"sharded": 0}


# ---------------------------------------------------------------------- sharded targets
def _shard_axis(T):
    """The mesh axis name that shards ``T``'s first axis over a 1-D mesh of several devices,
    or None when ``T`` is not such an array."""
    if isinstance(T, jax.core.Tracer) or not isinstance(T, jax.Array):
        return None
    sh = T.sharding
    if not isinstance(sh, NamedSharding) or len(sh.mesh.axis_names) != 1 or sh.mesh.size < 2:
        return None
    spec = tuple(sh.spec)
    if not spec or spec[0] is None:
        return None
    first = spec[0]
    name = sh.mesh.axis_names[0]
    if first == name or (isinstance(first, tuple) and tuple(first) == (name,)):
        if any(s is not None for s in spec[1:]):
            return None
        return name
    return None


def is_sharded(T) -> bool:
    """True when ``T`` is a concrete ``jax.Array`` whose first axis is split by a
    ``NamedSharding`` over a 1-D mesh of two or more devices (what :func:`solve_sharded`
    takes)."""
    return _shard_axis(T) is not None


def _hashable(x):
    try:
        hash(x)
    except TypeError:
        return False
    return True


_PROGRAMS: dict = {}
_PROGRAMS_LOCK = threading.Lock()


def _program(mesh, axis: str, q_spec, kw_items):
    """The jitted ``shard_map`` of :func:`jaxik.solve` for this mesh and these keyword
    arguments (kept while the keyword values are hashable, so a second call does not trace
    again)."""
    key = (mesh, axis, q_spec, kw_items)
    cacheable = _hashable(key)
    if cacheable:
        with _PROGRAMS_LOCK:
            hit = _PROGRAMS.get(key)
        if hit is not None:
            return hit
    kw = dict(kw_items)
    spec = PartitionSpec(axis)

    def local(chain, T, q0):
        TRACE_COUNT["sharded"] += 1
        return solve(chain, T, q0, **kw)

    in_specs = (PartitionSpec(), spec, q_spec)
    fn = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=spec,
                               check_vma=False))
    if cacheable:
        with _PROGRAMS_LOCK:
            if len(_PROGRAMS) > 32:
                _PROGRAMS.clear()
            _PROGRAMS[key] = fn
    return fn


def solve_sharded(chain: Chain, T_target, q0=None, config=None, **solve_kwargs) -> IKResult:
    """Solve sharded targets on their devices: ``T_target`` is a ``jax.Array`` ``(N, ..., 4,
    4)`` whose first axis a ``NamedSharding`` splits over a 1-D mesh (``N`` a multiple of the
    mesh size). Every device solves its shard (:func:`jaxik.solve` with the same arguments, in
    one compiled SPMD program for the mesh); the returned :class:`~jaxik.IKResult` has the same
    leading shape and every array is sharded the same way (``q`` adds the joint axis,
    unsharded).

    Each shard's answer is :func:`jaxik.solve` of that shard alone (the default restart pool
    shares its lanes among the targets of one call, so a shard's answer can differ from the
    answer for the whole batch in which trial wins; each is a valid solve). ``q0``: None,
    ``(dof,)`` (the same start everywhere) or one start per target (sharded like the targets).
    Concrete targets are validated (a ``ValueError`` names the first bad one); across processes
    (after :func:`initialize`) each process checks and solves its addressable shards.
    """
    axis = _shard_axis(T_target)
    if axis is None:
        raise ValueError("T_target must be a jax.Array whose first axis is sharded by a "
                         "NamedSharding over a 1-D mesh of two or more devices (for example "
                         "jax.device_put(T, NamedSharding(Mesh(jax.devices(), ('d',)), "
                         "PartitionSpec('d')))); use jaxik.solve for other targets")
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    sh = T_target.sharding
    mesh = sh.mesh
    N = T_target.shape[0]
    if T_target.ndim < 3 or T_target.shape[-2:] != (4, 4):
        raise ValueError(f"T_target must have shape (N, ..., 4, 4), got {T_target.shape}")
    if N % mesh.size:
        raise ValueError(f"T_target: the sharded first axis ({N}) must be a multiple of the "
                         f"mesh size ({mesh.size})")
    for s in T_target.addressable_shards:  # concrete values: clear errors before any work
        a = s.index[0].start or 0
        try:
            check_targets(s.data)
        except ValueError as exc:
            raise ValueError(f"{exc} (in the shard of rows {a}:{a + s.data.shape[0]} on "
                             f"{s.device})") from None
    q_spec = PartitionSpec()
    if q0 is not None:
        q0 = q0 if isinstance(q0, jax.Array) else np.asarray(q0)
        if q0.ndim == T_target.ndim - 1:   # one start per target: shard it like the targets
            q_spec = PartitionSpec(axis)
            if not (isinstance(q0, jax.Array) and q0.sharding == NamedSharding(
                    mesh, PartitionSpec(axis))):
                q0 = jax.device_put(q0, NamedSharding(mesh, q_spec))
        elif q0.ndim != 1:
            raise ValueError(f"q0 must have shape (dof,) or the targets' leading shape plus "
                             f"(dof,), got {q0.shape}")
    if config is not None:
        solve_kwargs = dict(solve_kwargs, config=config)
    kw_items = tuple(sorted(solve_kwargs.items()))
    fn = _program(mesh, axis, q_spec, kw_items)
    return fn(chain, T_target, q0)


# ---------------------------------------------------------------------- chunks on devices
def _on(dev):
    """A context running uncommitted computations on ``dev``; none for the device they run on
    anyway (the default device is part of jax's compile key: naming it would compile again)."""
    current = jax.config.jax_default_device
    if current is None:
        current = jax.local_devices()[0]
    if isinstance(current, str) or current != dev:
        return jax.default_device(dev)
    return contextlib.nullcontext()


def solve_batch_on_devices(chain: Chain, T_target, q0=None, config=None, *, devices,
                           chunk_size: int | None = None, progress=False,
                           **solve_kwargs) -> IKResult:
    """:func:`jaxik.solve_batch` with its pieces spread over ``devices`` (a sequence of
    ``jax.Device``, e.g. ``jax.devices()`` or ``jax.local_devices()``): one thread per device,
    each solving its next piece with :func:`jaxik.solve` on its device. The pieces are
    :func:`jaxik.multistart.api.pieces` of the batch with one worker per device (at most
    ``chunk_size`` targets each, default :data:`jaxik.multistart.api.POOL_CHUNK`), so the
    answer equals ``jaxik.solve_batch(chain, T, ..., chunk_size=chunk_size,
    workers=len(devices))`` on one device, piece for piece. Returns numpy-backed jax arrays on
    the default device, shaped like the targets. ``progress``: True prints a line on stderr per
    finished piece; a callable receives ``dict(done, total, solved)``.

    ``solve_kwargs`` are :func:`jaxik.solve`'s (``seeds``, ``seed``, config overrides, ...).
    Each device compiles its own program on first use.
    """
    devices = list(devices) if devices is not None else []
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise ValueError(f"devices must be a non-empty sequence of jax devices (e.g. "
                         f"jax.devices()), got {devices!r}")
    if len(set(devices)) != len(devices):
        raise ValueError("devices: each device may appear only once")
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(
            chunk_size, (int, np.integer)) or int(chunk_size) < 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if not (progress is False or progress is None or progress is True or callable(progress)):
        raise ValueError(f"progress must be True, False or a callable, got {progress!r}")
    if solve_kwargs.get("workers") is not None:
        raise ValueError("workers: solve_batch_on_devices runs one thread per device; pass "
                         "devices only")
    solve_kwargs.pop("workers", None)
    if not is_concrete(T_target):
        raise ValueError("solve_batch_on_devices schedules work on the host and cannot run "
                         "under jit; use jaxik.solve inside jitted code")
    T = check_targets(T_target)
    lead = tuple(T.shape[:-2])
    T = np.reshape(np.asarray(T), (-1, 4, 4))
    N = T.shape[0]
    if q0 is not None:
        q0 = np.asarray(q0)
        if q0.ndim > 1:
            q0 = q0.reshape(-1, q0.shape[-1])
            if q0.shape[0] != N:
                raise ValueError(f"q0: expected one start per target ({N}) or one (dof,) "
                                 f"start, got shape {q0.shape}")
    if config is not None:
        solve_kwargs = dict(solve_kwargs, config=config)
    if N == 0:
        r = solve(chain, T, q0, **solve_kwargs)
        return jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), r)
    step = int(chunk_size or POOL_CHUNK)
    bounds = pieces(N, step, len(devices))
    queue = list(range(len(bounds)))
    lock = threading.Lock()
    out = [None] * len(bounds)
    state = dict(done=0, solved=0)
    t0 = time.perf_counter()

    def report():
        if not progress:
            return
        info = dict(done=state["done"], total=N, solved=state["solved"])
        if callable(progress) and progress is not True:
            progress(info)
        else:
            rate = info["done"] / max(time.perf_counter() - t0, 1e-9)
            print(f"\rsolve_batch_on_devices: {info['done']}/{N} done, {info['solved']} "
                  f"solved, {rate:,.0f} targets/s   ", end="", file=sys.stderr)

    def worker(dev):
        while True:
            with lock:
                if not queue:
                    return
                i = queue.pop(0)
            a, b = bounds[i]
            qa = None if q0 is None else (q0 if q0.ndim == 1 else q0[a:b])
            with _on(dev):
                r = solve(chain, T[a:b], qa, **solve_kwargs)
                r = jax.tree_util.tree_map(np.asarray, r)   # waits for the device
            with lock:
                out[i] = r
                state["done"] += b - a
                state["solved"] += int(np.sum(r.success))
                report()

    with ThreadPoolExecutor(max_workers=len(devices)) as ex:
        futs = [ex.submit(worker, d) for d in devices]
        for f in futs:
            f.result()
    if progress is True:
        print(file=sys.stderr)
    res = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *out)
    return jax.tree_util.tree_map(lambda x: jax.numpy.asarray(x.reshape(lead + x.shape[1:])),
                                  res)


# ---------------------------------------------------------------------- several processes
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


# jaxik.solve / jaxik.solve_batch hand sharded targets and device lists to this module
DEVICE_HANDLERS.update(is_sharded=is_sharded, solve_sharded=solve_sharded,
                       solve_batch_on_devices=solve_batch_on_devices)
