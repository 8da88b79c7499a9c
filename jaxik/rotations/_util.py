"""Shared helpers of :mod:`jaxik.rotations`: dtype handling, shape checks and a norm
with a finite gradient at the origin (not part of the public API)."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["as_float", "dtype_eps", "check_last", "safe_norm", "transpose"]


def as_float(x):
    """As a jax array of a floating dtype (integers become the default float)."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def dtype_eps(x) -> float:
    return float(jnp.finfo(x.dtype).eps)


def check_last(x, shape: tuple, name: str):
    x = as_float(x)
    if x.ndim < len(shape) or tuple(x.shape[x.ndim - len(shape):]) != shape:
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(x.shape)}")
    return x


def fsum(x, axis=-1):
    """Sum over a short axis as a fixed chain of elementwise additions.

    XLA's CPU reductions pick their summation order from the shape of the whole (batched)
    array, so ``jnp.sum`` over 3 entries can round differently in a batch of 8 and one of
    1,000; elementwise adds give every lane the same bits whatever its batch."""
    x = jnp.moveaxis(x, axis, 0)
    if x.shape[0] == 0:
        return jnp.zeros(x.shape[1:], x.dtype)
    acc = x[0]
    for i in range(1, x.shape[0]):
        acc = acc + x[i]
    return acc


def matmul(A, B):
    """``A @ B`` for small matrices ``(..., m, k) @ (..., k, n)`` in a fixed summation order
    (see :func:`fsum`)."""
    return fsum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def safe_norm(v, axis=-1):
    """Euclidean norm with a finite (zero) gradient at the origin."""
    n2 = fsum(v * v, axis=axis)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def transpose(R):
    return jnp.swapaxes(R, -1, -2)
