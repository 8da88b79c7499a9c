"""The redundancy Jacobian of the PR2 arm, ``J = d theta / d phi = -E^-1 F`` (thesis 4.5),
by implicit differentiation of the kinematic constraints (A.3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .closed_form import ArmParams, arm_params, bucket, pad_rows, wrist_target

__all__ = ["constraint_residuals", "redundancy_jacobian", "jacobian_single"]


def constraint_residuals(phi, theta, R, p, a0, d2, d4):
    """The kinematic constraints ``e(phi, theta) (6,)`` of (A.3) as corrected in the spec
    (``theta = (theta1 .. theta6)``): zero exactly at the closed-form solutions."""
    px, py, pz = p[0], p[1], p[2]
    r = jnp.sqrt(px * px + py * py)
    psi = jnp.arctan2(px, py)
    rho2 = px * px + py * py + pz * pz
    l2 = d2 * d2 + d4 * d4 - a0 * a0
    alpha = -(d2 / a0) ** 2
    beta = (rho2 - l2) * d2 / (d4 * a0 * a0)
    gamma = (r / d4) ** 2 - ((rho2 - l2) / (2 * a0 * d4)) ** 2
    t1, t2, t3, t4, t5, t6 = [theta[i] for i in range(6)]
    c0, s0 = jnp.cos(phi), jnp.sin(phi)
    c1, s1 = jnp.cos(t1), jnp.sin(t1)
    c2, s2 = jnp.cos(t2), jnp.sin(t2)
    c3, s3 = jnp.cos(t3), jnp.sin(t3)
    s4 = jnp.sin(t4)
    c5, s5 = jnp.cos(t5), jnp.sin(t5)
    c6 = jnp.cos(t6)
    z3 = jnp.stack([-s3 * s2 * s0 + c2 * c1 * c0 * s3 + c3 * c0 * s1,
                    c0 * s3 * s2 + c2 * c1 * s3 * s0 + c3 * s1 * s0,
                    c3 * c1 - c2 * s3 * s1])
    y3 = jnp.stack([-c2 * s0 - c1 * c0 * s2, c2 * c0 - c1 * s2 * s0, s2 * s1])
    a, n = R[:, 2], R[:, 0]
    e1 = 2 * d2 * d4 * c3 + 2 * a0 * r * jnp.sin(phi + psi) - rho2 + l2
    e2 = alpha * c3 ** 2 + beta * c3 - s2 ** 2 * s3 ** 2 + gamma
    e3 = d2 * c1 + d4 * (c3 * c1 - c2 * s3 * s1) - pz
    e4 = c5 - jnp.dot(z3, a)
    e5 = s5 * s4 - jnp.dot(y3, a)
    e6 = c6 * s5 + jnp.dot(z3, n)
    return jnp.stack([e1, e2, e3, e4, e5, e6])


def jacobian_single(R, p, q, P: ArmParams):
    """``J (7,)`` of one solution ``q`` for the wrist pose ``(R, p)`` (no input checks)."""
    f = lambda ph, th: constraint_residuals(ph, th, R, p, P.a0, P.d2, P.d4)  # noqa: E731
    E = jax.jacfwd(f, argnums=1)(q[0], q[1:])
    F = jax.jacfwd(f, argnums=0)(q[0], q[1:])
    J = -jnp.linalg.solve(E, F)
    return jnp.concatenate([jnp.ones((1,), q.dtype), J])


def redundancy_jacobian(T, q, *, chain=None, frame: str = "wrist"):
    """The redundancy Jacobian ``J = d theta / d phi = -E^-1 F`` (4.5) of the solution
    ``q (..., 7)`` (``q[..., 0] = phi``) for targets ``T (..., 4, 4)``: ``(..., 7)`` with
    ``J[..., 0] = 1``. ``E`` and ``F`` are the autodiff derivatives of the constraints
    (A.3), so this is (A.4-A.6) with the corrected ``e51``. Undefined (inf/NaN) at the
    singularities ``theta2 = 0``, ``theta3 = 0``, ``theta5 = 0`` (4.2.2.4)."""
    R, p = wrist_target(T, chain=chain, frame=frame)
    P = arm_params(chain, p.dtype)
    q = jnp.asarray(q, p.dtype)
    if q.shape[-1:] != (7,):
        raise ValueError(f"q must have shape (..., 7), got {q.shape}")
    try:
        lead = jnp.broadcast_shapes(p.shape[:-1], q.shape[:-1])
    except ValueError:
        raise ValueError(f"q of shape {q.shape} does not broadcast against the targets' batch "
                         f"shape {p.shape[:-1]}") from None
    Rb = jnp.broadcast_to(R, lead + (3, 3)).reshape(-1, 3, 3)
    pb = jnp.broadcast_to(p, lead + (3,)).reshape(-1, 3)
    qb = jnp.broadcast_to(q, lead + (7,)).reshape(-1, 7)
    n = qb.shape[0]
    if n == 0:
        return jnp.zeros(lead + (7,), p.dtype)
    B = bucket(n)
    J = _jacobian_batch(pad_rows(Rb, B), pad_rows(pb, B), pad_rows(qb, B), P)
    return J[:n].reshape(lead + (7,))


@jax.jit
def _jacobian_batch(R, p, q, P: ArmParams):
    return jax.vmap(lambda a, b, c: jacobian_single(a, b, c, P))(R, p, q)
