"""The public :func:`solve`: targets sharded over several devices go to
:func:`jaxik.distributed.solve_sharded`, every other call to :func:`jaxik.multistart.solve`.
This module sits above both, so neither needs to know the other."""

from __future__ import annotations

import functools

import jax

from .chain import Chain
from .distributed import is_sharded, solve_sharded
from .multistart import api
from .solvers.config import SolverConfig
from .solvers.result import IKResult

__all__ = ["solve"]


@functools.wraps(api.solve)
def solve(chain: Chain, T_target, q0=None, config: SolverConfig | str | None = None,
          **kwargs) -> IKResult:
    if isinstance(T_target, jax.Array) and not isinstance(T_target, jax.core.Tracer) and \
            len(T_target.sharding.device_set) > 1 and is_sharded(T_target):
        return solve_sharded(chain, T_target, q0, config, **kwargs)
    return api.solve(chain, T_target, q0, config, **kwargs)


solve.__doc__ = api.solve.__doc__ + """
    Targets sharded over a 1-D mesh of several devices (a ``jax.Array`` with a
    ``NamedSharding`` of its first axis) are solved shard by shard on their devices
    (:func:`jaxik.distributed.solve_sharded`).
    """
