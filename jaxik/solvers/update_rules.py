"""Joint update rules (thesis 3.1-3.2 and 2.0.7-2.0.8), each computing the correction
``dtheta`` of one iteration for one lane from the current state.

Notation: ``e`` residual (m,), ``J`` error Jacobian with respect to the iterated (virtual)
joints (m, n) (``J_e A`` under a joint-space mapping), ``k`` step size (eq. 3.7), ``lam``
damping factor, ``v`` the desired self-motion (null-space term, eq. 3.34-3.35).

* Jacobian transpose, eq. 2.8 with stiffness K: ``dq = -k J^T K e``;
* Jacobian inverse, eq. 3.9: ``dq = -k J^-1 e``;
* pseudo-inverse, eq. 3.22 / 3.34: ``dq = -k J^+ e + (I - J^+ J) v``;
* damped least squares, eq. 3.27-3.28 / 3.40-3.41:
  ``dq = -k J^T (J J^T + lam^2 I)^-1 e + (I - J^# J) v`` with ``J^# = J^+`` (eq. 3.40) or the
  DLS inverse ``J^*`` (Chiaverini, eq. 3.41);
* gradient-weighted pseudo-inverse, eq. 3.45-3.46 and its DLS form (3.3.2.1):
  ``dq = -k W^-1 J^T (J W^-1 J^T + lam^2 I)^-1 e + (I - J^* J) v``;
* selectively damped least squares (Buss & Kim 2005, cited in 2.0.10);
* Halley's method for systems (1.2.5.1, 6.5), see :func:`halley_step`;
* Newton's method on ``g = 1/2 |e|^2`` with the exact Hessian (2.0.8, eq. 3.3), see
  :func:`newton_step`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .linalg import damped_solve, dsum, manipulability, matmul_small

__all__ = [
    "transpose_step",
    "inverse_step",
    "least_squares_step",
    "null_space_projection",
    "sdls_step",
    "halley_step",
    "newton_step",
    "optimal_step_size",
    "clamp_step",
    "manipulability_damping",
]


def optimal_step_size(J, e, d):
    """Minimiser of the linearised residual ``|e + k J d|^2`` over k:
    ``k = -(e . J d) / |J d|^2`` (0 when ``J d = 0``)."""
    Jd = matmul_small(J, d)
    den = dsum(Jd * Jd)
    num = -dsum(e * Jd)
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)


def transpose_step(J, e, k, stiffness, optimal: bool):
    """Jacobian transpose (eq. 2.8): ``dq = -k J^T K e`` with K = diag(stiffness)."""
    Ke = stiffness * e
    d = -dsum(J * Ke[:, None], axis=0)
    if optimal:
        k = optimal_step_size(J, e, d)
    return k * d


def inverse_step(J, e, k):
    """Jacobian inverse (eq. 3.9): ``dq = -k J^-1 e`` (square J)."""
    return -k * jnp.linalg.solve(J, e)


def null_space_projection(J, v, lam2, winv=None):
    """``(I - J^# J) v`` with ``J^# = W^-1 J^T (J W^-1 J^T + lam2 I)^-1``."""
    return v - damped_solve(J, matmul_small(J, v), lam2, winv)


def least_squares_step(J, e, k, lam2, v=None, winv=None, projector: str = "pinv"):
    """Pseudo-inverse / DLS / weighted update with an optional self-motion ``v``.

    ``lam2 = 0``: pseudo-inverse (eq. 3.22, 3.34); ``lam2 > 0``: DLS (eq. 3.28); ``winv``: the
    weighted forms (eq. 3.46, 3.3.2.1). The self-motion is projected with ``I - J^+ J``
    (``projector="pinv"``, eq. 3.34 / 3.40) or ``I - J^* J`` with the unweighted DLS inverse
    (``"dls"``, Chiaverini eq. 3.41, and the GWPI combination of 3.3.2.1)."""
    if v is None:
        return -damped_solve(J, k * e, lam2, winv)
    if winv is None and projector == "dls":
        # one factorisation: -k J* e + v - J* J v = v - J* (k e + J v)
        return v - damped_solve(J, k * e + matmul_small(J, v), lam2)
    primary = -damped_solve(J, k * e, lam2, winv)
    proj_lam2 = lam2 if projector == "dls" else jnp.zeros_like(lam2)
    return primary + null_space_projection(J, v, proj_lam2)


def _clamp_max_abs(w, d):
    m = jnp.max(jnp.abs(w))
    return jnp.where(m > d, w * (d / jnp.where(m > 0, m, 1.0)), w)


def sdls_step(J, e, k, gamma_max):
    """Selectively damped least squares (Buss & Kim, "Selectively damped least squares for
    inverse kinematics", J. Graphics Tools 10(3), 2005).

    With ``J = U S V^T`` and the desired residual change ``-k e``: for each singular triple
    ``alpha_i = u_i . (-k e)``, ``N_i = sum_blocks |u_i[block]|``,
    ``M_i = sigma_i^-1 sum_j |v_ji| rho_j`` (``rho_j = sum_blocks |J[block, j]|``),
    ``gamma_i = gamma_max min(1, N_i / M_i)``, ``phi_i = ClampMaxAbs(sigma_i^-1 alpha_i v_i,
    gamma_i)``, and ``dq = ClampMaxAbs(sum_i phi_i, gamma_max)``. The residual rows are
    grouped into blocks of three (one block per position / orientation part) when the size
    is a multiple of three, else each row is a block."""
    m, n = J.shape
    U, s, Vt = jnp.linalg.svd(J, full_matrices=False)   # U (m,r) s (r,) Vt (r,n)
    r = s.shape[0]
    bs = 3 if m % 3 == 0 else 1
    nb = m // bs
    Ub = U.reshape(nb, bs, r)
    N = dsum(jnp.sqrt(dsum(Ub * Ub, axis=1)), axis=0)              # (r,)
    Jb = J.reshape(nb, bs, n)
    rho = dsum(jnp.sqrt(dsum(Jb * Jb, axis=1)), axis=0)            # (n,)
    tol = jnp.finfo(J.dtype).eps * max(m, n) * jnp.max(s)
    ok = s > tol
    sinv = jnp.where(ok, 1.0 / jnp.where(ok, s, 1.0), 0.0)
    M = sinv * dsum(jnp.abs(Vt) * rho[None, :], axis=1)              # (r,)
    gamma = gamma_max * jnp.minimum(1.0, N / jnp.where(M > 0, M, 1.0))
    alpha = dsum(U * (-k * e)[:, None], axis=0)                        # (r,)
    phis = (sinv * alpha)[:, None] * Vt                                   # (r, n)
    mx = jnp.max(jnp.abs(phis), axis=1)
    scale = jnp.where(mx > gamma, gamma / jnp.where(mx > 0, mx, 1.0), 1.0)
    phi = dsum(jnp.where(ok[:, None], phis * scale[:, None], 0.0), axis=0)
    return _clamp_max_abs(phi, gamma_max)


def halley_step(jac_fn, x, J, e, k, lam2):
    """Halley's method for systems of equations.

    Implemented form (Halley's method for ``F(x) = 0`` in the tensor form of e.g.
    Gutierrez & Hernandez 2001 / Yamamoto 1988, a member of the Chebyshev-Halley family):

        ``a = -J^+ e``                              (Newton step)
        ``dq = -k (J + 1/2 (D J)[a])^+ e``           (Halley step)

    which is ``x - [I - 1/2 L_F]^-1 J^-1 F`` with ``L_F = J^-1 F''[J^-1 F]`` written without
    inverses. ``(D J)[a] = d/dt J(x + t a)`` is the directional derivative of the error
    Jacobian along the Newton step (the second-order term), computed exactly by ``jax.jvp``
    of ``jac_fn``. For a redundant system (m < n) both inverses are the pseudo-inverse
    (``lam2 = 0``) or the DLS inverse (``lam2 > 0``). The step solves the second-order Taylor
    model ``e + J dq + 1/2 F''[a, dq] = 0`` (with k = 1), which ``tests/test_solvers.py``
    checks against finite differences."""
    a = -damped_solve(J, e, lam2)
    _, DJa = jax.jvp(jac_fn, (x,), (a,))
    M = J + 0.5 * DJa
    return -damped_solve(M, k * e, lam2), a, DJa


def newton_step(merit_fn, x, k, lam2):
    """Newton's method on the scalar ``g(x) = 1/2 |e(x)|^2 (+ penalties)`` (2.0.8, eq. 3.3):
    ``dq = -k (H + lam^2 I)^-1 grad g`` with the exact Hessian ``H`` from autodiff
    (``H = J^T J + sum_i e_i d^2 e_i``). ``lam2 = 0`` is the undamped Newton step; with
    adaptive damping this is a Levenberg-Marquardt safeguarded Newton method."""
    g = jax.grad(merit_fn)(x)
    H = jax.hessian(merit_fn)(x)
    n = x.shape[0]
    return -k * jnp.linalg.solve(H + lam2 * jnp.eye(n, dtype=x.dtype), g)


def clamp_step(dx, max_step):
    """Scale ``dx`` so that no joint moves more than ``max_step`` (inf: unchanged)."""
    return _clamp_max_abs(dx, max_step)


def manipulability_damping(J, lam0, mu0):
    """Damping factor from the manipulability (eq. 3.29) with ``mu = det(J J^T)`` (eq. 3.24;
    in the virtual space ``det(J_e A^2 J_e^T)``): ``lam0 (1 - mu/mu0)`` below the threshold
    ``mu0``, 0 above it."""
    mu = manipulability(J)
    return jnp.where(mu >= mu0, 0.0, lam0 * (1.0 - mu / mu0))
