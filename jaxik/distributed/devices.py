"""Chunks of a host batch on several devices: :func:`solve_batch_on_devices`, the scheduler of
:func:`jaxik.solve_batch` with one thread per device."""

from __future__ import annotations

from ..chain import Chain
from ..multistart.api import solve_batch
from ..solvers.result import IKResult

__all__ = ["solve_batch_on_devices"]


def solve_batch_on_devices(chain: Chain, T_target, q0=None, config=None, *, devices,
                           **solve_kwargs) -> IKResult:
    """:func:`jaxik.solve_batch` with its pieces spread over ``devices`` (a sequence of
    ``jax.Device``, e.g. ``jax.devices()`` or ``jax.local_devices()``): one thread per device,
    each solving its next piece on its device. The answer is the one device's answer, target
    for target (it does not depend on how the batch is split). ``solve_kwargs`` are
    :func:`jaxik.solve_batch`'s (``seeds``, ``seed``, ``chunk_size``, ``progress``, config
    overrides, ...; not ``workers``). Each device compiles its own program on first use."""
    return solve_batch(chain, T_target, q0, config, devices=devices, **solve_kwargs)
