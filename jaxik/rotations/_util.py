"""Shared helpers of :mod:`jaxik.rotations`: dtype handling, shape checks and a norm
with a finite gradient at the origin (not part of the public API)."""

from __future__ import annotations

import jax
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


def fsum_prod(a, b, axis=-1):
    """``fsum(a * b, axis)`` (broadcasting ``a`` and ``b``) without forming the product
    array: each term is the product of one slice of ``a`` and one of ``b``, added in the same
    order (XLA may fuse a product into its addition, one rounding fewer, so the last bit can
    differ from ``fsum(a * b)``; a given program always rounds the same way). Written as
    ``fsum(a * b)``, XLA materialises the whole broadcast product before summing its slices
    (a (lanes, 7, 6, 6) array per iteration for ``J J^T`` of a 7-joint arm); slice by slice,
    the products fuse into the additions."""
    nd = max(jnp.ndim(a), jnp.ndim(b))
    a = jnp.reshape(a, (1,) * (nd - jnp.ndim(a)) + jnp.shape(a))
    b = jnp.reshape(b, (1,) * (nd - jnp.ndim(b)) + jnp.shape(b))
    ax = axis % nd
    na, nb = a.shape[ax], b.shape[ax]
    if na != nb and 1 not in (na, nb):
        raise ValueError(f"fsum_prod: shapes {a.shape} and {b.shape} do not broadcast along "
                         f"axis {axis}")
    n = max(na, nb)

    def part(x, i):   # a static slice (not a gather)
        return jax.lax.index_in_dim(x, i if x.shape[ax] > 1 else 0, ax, keepdims=False)
    if n == 0:
        rest = jnp.broadcast_shapes(a.shape[:ax] + a.shape[ax + 1:],
                                    b.shape[:ax] + b.shape[ax + 1:])
        return jnp.zeros(rest, jnp.result_type(a, b))
    acc = part(a, 0) * part(b, 0)
    for i in range(1, n):
        acc = acc + part(a, i) * part(b, i)
    return acc


def matmul(A, B):
    """``A @ B`` for small matrices ``(..., m, k) @ (..., k, n)`` in a fixed summation order
    (see :func:`fsum`)."""
    return fsum_prod(A[..., :, :, None], B[..., None, :, :], axis=-2)


def safe_norm(v, axis=-1):
    """Euclidean norm with a finite (zero) gradient at the origin."""
    n2 = fsum(v * v, axis=axis)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def transpose(R):
    return jnp.swapaxes(R, -1, -2)
