"""Sharded targets: :func:`solve_sharded` solves a ``jax.Array`` whose first axis is split
over a 1-D mesh of devices, shard by shard, in one compiled SPMD program (``jax.shard_map``
over :func:`jaxik.multistart.solve`); the result's arrays are sharded the same way. Under
:func:`jaxik.distributed.initialize` a mesh may span the devices of every process, and each
process computes its addressable shards."""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from ..chain import Chain
from ..memo import Memo, count_trace
from ..multistart.api import solve
from ..solvers.inputs import check_targets
from ..solvers.result import IKResult

__all__ = ["solve_sharded", "is_sharded"]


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


_PROGRAMS = Memo(32)


def _program(mesh, axis: str, q_spec, kw_items):
    """The jitted ``shard_map`` of :func:`jaxik.solve` for this mesh and these keyword
    arguments (kept while the keyword values are hashable, so a second call does not trace
    again)."""
    key = (mesh, axis, q_spec, kw_items)
    cacheable = _hashable(key)
    hit = _PROGRAMS.get(key) if cacheable else None
    if hit is not None:
        return hit
    kw = dict(kw_items)
    spec = PartitionSpec(axis)

    def local(chain, T, q0):
        count_trace("distributed.sharded")
        return solve(chain, T, q0, **kw)

    in_specs = (PartitionSpec(), spec, q_spec)
    fn = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=spec,
                               check_vma=False))
    return _PROGRAMS.put(key, fn) if cacheable else fn


def solve_sharded(chain: Chain, T_target, q0=None, config=None, **solve_kwargs) -> IKResult:
    """Solve sharded targets on their devices: ``T_target`` is a ``jax.Array`` ``(N, ..., 4,
    4)`` whose first axis a ``NamedSharding`` splits over a 1-D mesh (``N`` a multiple of the
    mesh size). Every device solves its shard (:func:`jaxik.solve` with the same arguments, in
    one compiled SPMD program for the mesh); the returned :class:`~jaxik.IKResult` has the same
    leading shape and every array is sharded the same way (``q`` adds the joint axis,
    unsharded).

    Each shard's answer is :func:`jaxik.solve` of that shard alone, which for every target
    is its answer in any batch (the lowest-numbered successful trial of its own trials).
    ``q0``: None,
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
