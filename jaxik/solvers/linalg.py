"""Small dense linear algebra written out for use inside a vmapped solver loop.

Under ``vmap`` every scalar below becomes a vector over the batch, so a 6x6 Cholesky
factorisation compiles to a few dozen fused element-wise operations instead of a batched
LAPACK call per lane (``benchmarks/bench_solve.py`` measures the difference against
``jnp.linalg.solve``). Matrix products use broadcast-and-reduce for the same reason.

All functions act on a single problem (no batch axes); callers ``vmap`` them.
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.linalg as jsl

from ..rotations import fsum, fsum_prod

__all__ = [
    "matmul_small",
    "gram",
    "chol_factor",
    "chol_solve",
    "dsum",
    "dot",
    "spd_solve",
    "damped_solve",
    "ridge",
]

# beyond this size the unrolled factorisation produces too much code; use LAPACK instead
_UNROLL_MAX = 12


def dsum(x, axis=-1):
    """Sum along ``axis`` in a fixed order (:func:`jaxik.rotations.fsum`): XLA's CPU
    reductions choose their summation order by the shape of the whole (vmapped) array, so
    ``jnp.sum`` could round differently for a batch of 8 lanes and one of 1,000; written as
    elementwise adds, a target's answer does not depend on its batch (tested)."""
    return fsum(x, axis=axis)


def dot(a, b):
    """``a . b`` of two vectors in a fixed summation order (see :func:`dsum`)."""
    return fsum_prod(a, b, axis=-1)


def matmul_small(A, B):
    """``A @ B`` for small matrices as broadcast-multiply-add in a fixed order (fuses well
    under vmap and gives batch-independent bits, see :func:`dsum`)."""
    if B.ndim == 1:
        return fsum_prod(A, B[None, :], axis=-1)
    return fsum_prod(A[:, :, None], B[None, :, :], axis=1)


def gram(J, w=None, rows=True):
    """``J diag(w) J^T`` (``rows=True``, m x m) or ``J^T J`` (``rows=False``, n x n)."""
    if rows:
        Jw = J if w is None else J * w[None, :]
        return fsum_prod(Jw[:, None, :], J[None, :, :], axis=-1)
    return fsum_prod(J[:, :, None], J[:, None, :], axis=0)


def chol_factor(M):
    """Cholesky factor of a small symmetric positive definite matrix ``M`` (k x k).

    Returns ``(L, inv_diag)``: the lower factor as nested Python lists of scalars and the
    reciprocals of its diagonal. Pivots are clamped to a tiny positive value so a matrix
    that is only semi-definite in floating point still yields finite numbers."""
    k = M.shape[0]
    tiny = jnp.asarray(jnp.finfo(M.dtype).tiny, M.dtype) ** 0.5
    L = [[None] * k for _ in range(k)]
    inv = [None] * k
    for j in range(k):
        s = M[j, j]
        for p in range(j):
            s = s - L[j][p] * L[j][p]
        d = jnp.sqrt(jnp.maximum(s, tiny))
        L[j][j] = d
        inv[j] = 1.0 / d
        for i in range(j + 1, k):
            t = M[i, j]
            for p in range(j):
                t = t - L[i][p] * L[j][p]
            L[i][j] = t * inv[j]
    return L, inv


def chol_solve(factor, b):
    """Solve ``L L^T x = b`` with a factor from :func:`chol_factor`; ``b`` is (k,) or (k, r)."""
    L, inv = factor
    k = len(inv)
    y = [None] * k
    for i in range(k):
        t = b[i]
        for p in range(i):
            t = t - L[i][p] * y[p]
        y[i] = t * inv[i]
    x = [None] * k
    for i in reversed(range(k)):
        t = y[i]
        for p in range(i + 1, k):
            t = t - L[p][i] * x[p]
        x[i] = t * inv[i]
    return jnp.stack(x)


def spd_solve(M, b):
    """Solve ``M x = b`` for a small SPD matrix (written-out Cholesky up to 12x12)."""
    if M.shape[0] == 0:
        return jnp.zeros_like(b)
    if M.shape[0] <= _UNROLL_MAX:
        return chol_solve(chol_factor(M), b)
    return jsl.cho_solve(jsl.cho_factor(M, lower=True), b)


def ridge(M):
    """A tiny regularisation ``16 eps (trace(M)/k + 1)`` that turns the normal equations of
    an undamped pseudo-inverse into a finite computation at exact singularities while leaving
    every non-negligible singular value untouched."""
    k = M.shape[0]
    eps = jnp.finfo(M.dtype).eps
    return 16.0 * eps * (dsum(jnp.diagonal(M)) / max(k, 1) + 1.0)


def damped_solve(J, r, lam2, winv=None, extra=None):
    """Apply the (weighted) damped least-squares inverse to ``r``:

        ``W^-1 J^T (J W^-1 J^T + lam2 I)^-1 r``      (thesis eq. 3.27, weighted: sec. 3.3.2.1)

    ``J`` is (m, n), ``r`` (m,) or (m, s), ``winv`` (n,) the diagonal of ``W^-1`` (None: I).
    When m > n the algebraically identical n x n form ``(J^T J + lam2 W)^-1 J^T r`` is used, so
    the factorised matrix is always the smaller one. ``lam2 = 0`` gives the (weighted)
    pseudo-inverse of eq. 3.21/3.46, regularised by :func:`ridge` only.

    ``extra`` (optional, (n,) or (n, s)): a joint-space vector ``v`` for which
    ``W^-1 J^T (J W^-1 J^T + lam2 I)^-1 (J v)`` is returned as the second output (the
    null-space projection of eq. 3.41 reuses the same factorisation)."""
    m, n = J.shape
    if m <= n:
        M = gram(J, winv, rows=True)
        M = M + (lam2 + ridge(M)) * jnp.eye(m, dtype=J.dtype)
        rhs = r if extra is None else jnp.concatenate(
            [r.reshape(m, -1), matmul_small(J, extra).reshape(m, -1)], axis=1)
        y = spd_solve(M, rhs)
        JTy = matmul_small(J.T, y) if y.ndim > 1 else fsum_prod(J, y[:, None], axis=0)
        out = JTy if winv is None else (winv[:, None] * JTy if JTy.ndim > 1 else winv * JTy)
        if extra is None:
            return out
        k = r.reshape(m, -1).shape[1]
        a, b = out[:, :k], out[:, k:]
        return a.reshape((n,) + r.shape[1:]), b.reshape((n,) + extra.shape[1:])
    # over-determined residual (m > n): n x n normal equations
    w = jnp.ones((n,), J.dtype) if winv is None else 1.0 / winv
    G = gram(J, rows=False)
    M = G + (lam2 * jnp.diag(w)) + ridge(G) * jnp.eye(n, dtype=J.dtype)
    JTr = matmul_small(J.T, r)
    if extra is None:
        return spd_solve(M, JTr)
    rhs = jnp.concatenate([JTr.reshape(n, -1), matmul_small(G, extra).reshape(n, -1)], axis=1)
    y = spd_solve(M, rhs)
    k = JTr.reshape(n, -1).shape[1]
    return y[:, :k].reshape((n,) + r.shape[1:]), y[:, k:].reshape((n,) + extra.shape[1:])


def manipulability(J):
    """``det(J J^T)`` (eq. 3.24; ``det(J^T J)`` when J has fewer columns than rows), as the
    squared product of the Cholesky pivots of the Gram matrix."""
    m, n = J.shape
    _, inv = chol_factor(gram(J, rows=m <= n))
    p = 1.0
    for v in inv:
        p = p * v
    return 1.0 / (p * p)
