"""Error Jacobians by autodiff (thesis 3.61) and the task Jacobian (eq. 3.60).

* :func:`error_jacobian` ``J_e = d e(fk(q), y) / d q`` for any metric and chain: ``jax.jacfwd`` of
  ``metric(fk(chain, q), T_target)``, never a hand-derived table per metric;
* :func:`task_jacobian` ``J_t = d e / d y`` w.r.t. the target pose (eq. 3.60), so that
  ``de/dt = J_e dq/dt + J_t dy/dt`` (eq. 3.59) for trajectory tracking;
* :func:`pose_jacobian`: ``d e`` w.r.t. a perturbation of the actual or the target pose, as a
  twist or as the 12 entries of the ``3 x 4`` block.

Twist convention (that of :func:`jaxik.jacobian`): a pose is perturbed as
``T(delta) = [exp(delta_w) R, p + delta_v]`` with ``delta = (delta_v, delta_w)``, linear part
first, both in the world frame. Hence ``error_jacobian == pose_jacobian(..., of="actual")
@ jaxik.jacobian(chain, q)`` (the chain rule of eq. 3.61).

Multi-frame metrics (:class:`MultiFrame`) take ``ee`` as a sequence of end-effectors (default:
all of the chain's, when their number matches) and targets ``(..., n, 4, 4)``; to use a task
point, add it as an end-effector with a tool offset (``Chain.with_end_effectors``).

All functions broadcast over leading axes of ``q`` (..., dof) and the poses, run one jitted,
vmapped core (no recompile for new values of the same shapes) and work in the caller's dtype.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import rotations as rot
from ..chain import Chain
from ..kinematics import check_q, fk
from .base import Metric, check_poses
from .registry import get

__all__ = ["residual", "error_jacobian", "error_and_jacobian", "task_jacobian",
           "pose_jacobian"]


def _metric(metric) -> Metric:
    return get(metric)


def _ees(chain: Chain, metric: Metric, ee):
    n = metric.n_frames
    if n == 1:
        if isinstance(ee, (list, tuple)):
            raise ValueError(f"ee must be a single end-effector for the single-frame metric "
                             f"{metric.key!r}, got {ee!r}")
        return (chain.ee_index(0 if ee is None else ee),)
    if ee is None:
        if chain.n_ee != n:
            raise ValueError(f"ee must list {n} end-effectors for {metric.key!r} (chain "
                             f"{chain.name!r} has {chain.n_ee}: {list(chain.ee_names)})")
        return tuple(range(n))
    if not isinstance(ee, (list, tuple)) or len(ee) != n:
        raise ValueError(f"ee must be a sequence of {n} end-effectors for {metric.key!r}, "
                         f"got {ee!r}")
    return tuple(chain.ee_index(e) for e in ee)


def _frames(chain, q, ees, multi):
    if not multi:
        return fk(chain, q, ees[0])
    return jnp.stack([fk(chain, q, e) for e in ees], -3)


def _batched(fn, lead, *args):
    """Map ``fn`` over the flattened leading batch ``lead`` of every argument."""
    if lead == ():
        return fn(*args)
    n = int(np.prod(lead))
    flat = [a.reshape((n,) + a.shape[len(lead):]) for a in args]
    out = jax.vmap(fn)(*flat)
    return jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), out)


def _prepare(metric, chain, q, T_target, ee):
    metric = _metric(metric)
    q = check_q(chain, q)
    ees = _ees(chain, metric, ee)
    multi = metric.n_frames > 1
    tail = (metric.n_frames, 4, 4) if multi else (4, 4)
    T = jnp.asarray(T_target)
    if T.ndim < len(tail) or tuple(T.shape[T.ndim - len(tail):]) != tail:
        want = "(..., " + ", ".join(str(s) for s in tail) + ")"
        raise ValueError(f"T_target must have shape {want} for {metric.key!r}, got shape "
                         f"{tuple(T.shape)}")
    dtype = jnp.result_type(q.dtype, T.dtype)
    try:
        lead = tuple(np.broadcast_shapes(q.shape[:-1], T.shape[:T.ndim - len(tail)]))
    except ValueError as err:
        raise ValueError(f"the batch shapes of q {tuple(q.shape)} and T_target "
                         f"{tuple(T.shape)} do not broadcast") from err
    q = jnp.broadcast_to(q.astype(dtype), lead + q.shape[-1:])
    T = jnp.broadcast_to(T.astype(dtype), lead + tail)
    return metric, q, T, ees, multi, lead


@partial(jax.jit, static_argnames=("ees", "multi", "lead", "with_jac"))
def _core(metric, chain, q, T, ees, multi, lead, with_jac):
    def one(qi, Ti):
        def f(x):
            e = metric._evaluate(_frames(chain, x, ees, multi), Ti)
            return e, e
        if not with_jac:
            return f(qi)[0]
        J, e = jax.jacfwd(f, has_aux=True)(qi)
        return e, J
    return _batched(one, lead, q, T)


def residual(metric, chain: Chain, q, T_target, ee=None):
    """``metric(fk(chain, q, ee), T_target)``, ``(..., m)``."""
    metric, q, T, ees, multi, lead = _prepare(metric, chain, q, T_target, ee)
    return _core(metric, chain, q, T, ees=ees, multi=multi, lead=lead, with_jac=False)


def error_and_jacobian(metric, chain: Chain, q, T_target, ee=None):
    """``(e, J_e)``: the residual ``(..., m)`` and the error Jacobian ``(..., m, dof)``
    (thesis eq. 3.61) of ``metric(fk(chain, q, ee), T_target)``, by ``jax.jacfwd``."""
    metric, q, T, ees, multi, lead = _prepare(metric, chain, q, T_target, ee)
    return _core(metric, chain, q, T, ees=ees, multi=multi, lead=lead, with_jac=True)


def error_jacobian(metric, chain: Chain, q, T_target, ee=None):
    """The error Jacobian ``J_e = d e / d q`` ``(..., m, dof)`` (thesis eq. 3.59/3.61) of any
    metric (key or object) on any chain, by forward-mode autodiff through FK."""
    return error_and_jacobian(metric, chain, q, T_target, ee)[1]


# ---------------------------------------------------------------------- pose perturbations
def _perturb_twist(T, d):
    """``[exp(d_w) R, p + d_v]`` for T (4,4) and d (6,)."""
    R = rot.exp(d[3:]) @ T[:3, :3]
    p = T[:3, 3] + d[:3]
    top = jnp.concatenate([R, p[:, None]], -1)
    return jnp.concatenate([top, T[3:]], 0)


def _perturb_matrix(T, d):
    """``T`` with its ``3 x 4`` block shifted by ``d`` (12,), row-major."""
    return T.at[:3, :].add(d.reshape(3, 4))


@partial(jax.jit, static_argnames=("of", "wrt", "lead"))
def _pose_core(metric, Ta, Tt, of, wrt, lead):
    multi = metric.n_frames > 1
    k = 6 if wrt == "twist" else 12
    pert = _perturb_twist if wrt == "twist" else _perturb_matrix

    def one(Ta1, Tt1):
        n = metric.n_frames

        def f(d):
            d = d.reshape(n, k)
            def move(T):
                if not multi:
                    return pert(T, d[0])
                return jnp.stack([pert(T[i], d[i]) for i in range(n)])
            if of == "target":
                return metric._evaluate(Ta1, move(Tt1))
            return metric._evaluate(move(Ta1), Tt1)
        return jax.jacfwd(f)(jnp.zeros((n * k,), Ta1.dtype))
    return _batched(one, lead, Ta, Tt)


def pose_jacobian(metric, T_actual, T_target, of: str = "target", wrt: str = "twist"):
    """Derivative of ``metric(T_actual, T_target)`` w.r.t. a perturbation of one pose.

    ``of``: ``"target"`` (the task Jacobian of eq. 3.60) or ``"actual"``. ``wrt``:
    ``"twist"`` (6 columns per frame, ``(v, w)`` in the world frame, see the module
    docstring) or ``"matrix"`` (12 columns per frame: the entries of ``T[:3, :4]``
    row-major, the thesis's redundant ``p = 12`` parametrization). Returns ``(..., m, 6 n)``
    or ``(..., m, 12 n)`` for ``n`` frames."""
    metric = _metric(metric)
    if of not in ("target", "actual"):
        raise ValueError(f"of must be 'target' or 'actual', got {of!r}")
    if wrt not in ("twist", "matrix"):
        raise ValueError(f"wrt must be 'twist' or 'matrix', got {wrt!r}")
    Ta, Tt = check_poses(T_actual, T_target, metric.n_frames)
    lead = tuple(Ta.shape[:Ta.ndim - (2 if metric.n_frames == 1 else 3)])
    return _pose_core(metric, Ta, Tt, of=of, wrt=wrt, lead=lead)


def task_jacobian(metric, T_actual, T_target, wrt: str = "twist"):
    """Task Jacobian ``J_t = d e / d y`` (thesis eq. 3.60) w.r.t. the target pose: with the
    target moving at twist ``(v_d, w_d)``, ``de/dt = J_e dq/dt + J_t (v_d, w_d)`` (eq. 3.59).
    Shapes as :func:`pose_jacobian`."""
    return pose_jacobian(metric, T_actual, T_target, of="target", wrt=wrt)
