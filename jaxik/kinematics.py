"""Forward kinematics, task points and geometric Jacobians as pure, batched jax functions.

Every function takes ``q`` of shape ``(..., dof)`` (any leading batch shape) and works
unchanged under ``jax.jit``, ``jax.vmap`` and ``jax.grad``/``jax.jacfwd``.

Implementation note. A single configuration is evaluated on (3x3 rotation, 3-vector) pairs with
written-out three-term sums instead of 4x4 ``matmul`` per joint, only the two columns a
``Rot_z`` changes are recomputed, and constant transforms of consecutive rows
(``post_parent @ pre_child``) are pre-multiplied once per call. The batch is mapped with
``vmap``: the chain then compiles to fused element-wise loops over the batch instead of
thousands of tiny batched matrix products (``benchmarks/bench_fk.py`` measures the
difference against that naive formulation).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .chain import FIXED, PRISMATIC, REVOLUTE, Chain

__all__ = [
    "ee_pose_lane",
    "jacobian_lane",
    "link_poses_lane",
    "link_frames_lane", "weighted_points_lane",
    "fk",
    "ee_poses",
    "link_poses",
    "task_points",
    "jacobian",
    "fk_and_jacobian",
    "jacobian_autodiff",
    "check_q",
]


# ---------------------------------------------------------------------- small transforms
# A transform is (R, p) with R (3, 3) and p (3,) for one configuration. Products are written as
# explicit three-term sums of broadcast element-wise products (no matmul/dot): under vmap they
# become fused element-wise loops over the batch, which XLA on CPU runs several times faster
# than a batch of tiny 4x4 matrix products (and compiles in milliseconds).

def _const(T):
    """4x4 array -> (R, p)."""
    return T[:3, :3], T[:3, 3]


def _compose(A, B):
    RA, pA = A
    RB, pB = B
    R = RA[:, 0, None] * RB[None, 0, :] + RA[:, 1, None] * RB[None, 1, :] + RA[:, 2, None] * RB[None, 2, :]
    p = RA[:, 0] * pB[0] + RA[:, 1] * pB[1] + RA[:, 2] * pB[2] + pA
    return R, p


def _apply_point(A, v):
    R, p = A
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2] + p


def _rot_z(A, c, s):
    """A @ Rot_z(angle) given c = cos(angle), s = sin(angle): only two columns change."""
    R, p = A
    return jnp.stack([c * R[:, 0] + s * R[:, 1], c * R[:, 1] - s * R[:, 0], R[:, 2]], axis=1), p


def _trans_z(A, dist):
    """A @ Trans_z(dist): translate along the third column."""
    R, p = A
    return R, p + dist * R[:, 2]


def _cross(a, b):
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _to_matrix(A):
    """(R, p) with any leading batch axes -> (..., 4, 4). Done on the batched arrays (after
    ``vmap``) with scatter-style updates, which measured faster on CPU than concatenation."""
    R, p = A
    T = jnp.zeros(R.shape[:-2] + (4, 4), R.dtype)
    return T.at[..., :3, :3].set(R).at[..., :3, 3].set(p).at[..., 3, 3].set(1)


# ---------------------------------------------------------------------- single configuration
def _params(chain: Chain, dtype):
    pre = jnp.asarray(chain.pre).astype(dtype)
    post = jnp.asarray(chain.post).astype(dtype)
    base = jnp.asarray(chain.base).astype(dtype)
    return pre, post, base


def _joint_frames(chain: Chain, q):
    """For one configuration ``q`` (dof,): per row, the joint frame before its motion
    (``A_i = X_parent @ pre_i``; its z column is the joint axis) and after it
    (``M_i = A_i @ M_i(q)``). The child link frame is ``M_i @ post_i``."""
    pre, post, base = _params(chain, q.dtype)
    qi = chain.q_index
    if chain.has_mimic:
        # one value per moving row: a mimic row follows its leader's q (multiplier, offset)
        mov = [i for i, k in enumerate(chain.kinds) if k != FIXED]
        sel = np.asarray(mov, np.int32)
        q = (q[np.asarray([qi[i] for i in mov], np.int32)]
             * jnp.asarray(chain.mimic_multiplier, q.dtype)[sel]
             + jnp.asarray(chain.mimic_offset, q.dtype)[sel])
        qi = tuple(mov.index(i) if i in mov else -1 for i in range(chain.n_rows))
    # sin/cos of all joints in one vectorised call (contiguous under vmap), not per column
    cq, sq = jnp.cos(q), jnp.sin(q)
    A, M = [], []
    for i, (kind, parent) in enumerate(zip(chain.kinds, chain.parents)):
        if parent < 0:
            Ai = _const(base @ pre[i])
        else:
            Ai = _compose(M[parent], _const(post[parent] @ pre[i]))
        if kind == REVOLUTE:
            Mi = _rot_z(Ai, cq[qi[i]], sq[qi[i]])
        elif kind == PRISMATIC:
            Mi = _trans_z(Ai, q[qi[i]])
        else:
            Mi = Ai
        A.append(Ai)
        M.append(Mi)
    return A, M, post, base


def _ee_single(chain: Chain, q, ee: int, frames=None):
    A, M, post, base = frames if frames is not None else _joint_frames(chain, q)
    tools = jnp.asarray(chain.tools).astype(q.dtype)
    row = chain.ee_rows[ee]
    if row < 0:
        return _const(base @ tools[ee])
    return _compose(M[row], _const(post[row] @ tools[ee]))


def _jacobian_single(chain: Chain, q, ee: int, frames=None):
    frames = frames if frames is not None else _joint_frames(chain, q)
    A = frames[0]
    T = _ee_single(chain, q, ee, frames)
    pe = T[1]
    row = chain.ee_rows[ee]
    on_path = set(chain.ancestors(row)) if row >= 0 else set()
    zero = jnp.zeros(6, dtype=pe.dtype)
    cols = [zero] * chain.dof
    qi = chain.q_index
    mult = jnp.asarray(chain.mimic_multiplier, q.dtype) if chain.has_mimic else None
    for i, kind in enumerate(chain.kinds):
        if kind == FIXED or i not in on_path:
            continue
        R, o = A[i]
        z = R[:, 2]
        if kind == REVOLUTE:
            col = jnp.concatenate([_cross(z, pe - o), z])
        else:
            col = jnp.concatenate([z, jnp.zeros_like(z)])
        if chain.is_mimic(i):  # d(q_i)/d(q_leader) = multiplier: a share of the leader's column
            col = mult[i] * col
        cols[qi[i]] = col if cols[qi[i]] is zero else cols[qi[i]] + col
    if not cols:
        return jnp.zeros((6, 0), q.dtype), T
    return jnp.stack(cols, axis=-1), T


# ---------------------------------------------------------------------- batching
def ee_pose_lane(chain: Chain, q, ee: int = 0):
    """End-effector pose ``(4, 4)`` of one configuration ``q (dof,)`` (no batch axes, no
    input checks): the building block the solvers ``vmap`` over lanes."""
    return _to_matrix(_ee_single(chain, q, ee))


def jacobian_lane(chain: Chain, q, ee: int = 0):
    """``(J (6, dof), T (4, 4))`` of one configuration: geometric Jacobian (eq. 2.5, linear
    rows first) and end-effector pose, without batch axes or input checks."""
    J, Tl = _jacobian_single(chain, q, ee)
    return J, _to_matrix(Tl)


def joint_frames_lane(chain: Chain, q):
    """The joint frames of one configuration ``q (dof,)``, computed once for
    :func:`link_frames_lane` and :func:`jaxik.collision.point_jacobians_lane` (an opaque
    value)."""
    return _joint_frames(chain, q)


def link_frames_lane(chain: Chain, q, rows=None, frames=None):
    """World ``(R (3, 3), p (3,))`` of the child link frame of each row in ``rows`` (default
    all; ``-1``: the base frame) for one configuration ``q (dof,)``, as a list (no batch axes,
    no input checks). Only the rows asked for and their ancestors are computed. ``frames``
    from :func:`joint_frames_lane` avoids computing the joint frames again."""
    _, M, post, base = frames if frames is not None else _joint_frames(chain, q)
    rows = range(chain.n_rows) if rows is None else rows
    return [_const(base) if i < 0 else _compose(M[i], _const(post[i])) for i in rows]


def weighted_points_lane(chain: Chain, q, rows, weights, points):
    """``(S (3,), J (3, dof))`` for one configuration: the weighted sum ``S = sum_k w_k p_k``
    of points ``points[k]`` (3,) fixed in the child link frame of row ``rows[k]`` (static;
    ``-1``: the base frame) and its Jacobian ``dS/dq``, in closed form: the column of joint
    ``j`` is ``z_j x (S_j - W_j o_j)`` (revolute) or ``W_j z_j`` (prismatic), with ``S_j``,
    ``W_j`` the weighted sum and total weight of the points past ``j`` and ``o_j``, ``z_j``
    its origin and axis (a mimic row adds its multiplier times that to its leader's column).
    The centre of mass is this with the link masses (:func:`jaxik.com.com_lane`)."""
    A, M, post, base = _joint_frames(chain, q)
    w = jnp.asarray(weights).astype(q.dtype)
    pts = jnp.asarray(points).astype(q.dtype)
    P = []
    for k, r in enumerate(rows):
        F = _const(base) if r < 0 else _compose(M[r], _const(post[r]))
        P.append(_apply_point(F, pts[k]))
    zero = jnp.zeros(3, q.dtype)
    S = sum((w[k] * P[k] for k in range(len(rows))), zero)
    # the weighted sum and weight of the points past each row, accumulated from the leaves
    # up (a parent row always comes before its children): one pass over the rows
    n = chain.n_rows
    sub_S, sub_W = [None] * n, [None] * n
    for k, r in enumerate(rows):
        if r >= 0:
            sub_S[r] = w[k] * P[k] if sub_S[r] is None else sub_S[r] + w[k] * P[k]
            sub_W[r] = w[k] if sub_W[r] is None else sub_W[r] + w[k]
    for i in range(n - 1, -1, -1):
        p = chain.parents[i]
        if p >= 0 and sub_S[i] is not None:
            sub_S[p] = sub_S[i] if sub_S[p] is None else sub_S[p] + sub_S[i]
            sub_W[p] = sub_W[i] if sub_W[p] is None else sub_W[p] + sub_W[i]
    cols = [zero] * chain.dof
    qi = chain.q_index
    mult = jnp.asarray(chain.mimic_multiplier, q.dtype) if chain.has_mimic else None
    for i, kind in enumerate(chain.kinds):
        if kind == FIXED or sub_S[i] is None:
            continue
        R, o = A[i]
        z = R[:, 2]
        if kind == REVOLUTE:
            col = _cross(z, sub_S[i] - sub_W[i] * o)
        else:
            col = sub_W[i] * z
        if chain.is_mimic(i):
            col = mult[i] * col
        cols[qi[i]] = col if cols[qi[i]] is zero else cols[qi[i]] + col
    J = jnp.stack(cols, axis=-1) if cols else jnp.zeros((3, 0), q.dtype)
    return S, J


def link_poses_lane(chain: Chain, q):
    """World poses ``(n_rows, 4, 4)`` of every row's child link frame for one configuration
    ``q (dof,)`` (no batch axes, no input checks)."""
    Ts = link_frames_lane(chain, q)
    return _to_matrix((jnp.stack([R for R, _ in Ts]), jnp.stack([p for _, p in Ts])))


def _map_batch(fn, q):
    """Apply a single-configuration ``fn`` over the leading axes of ``q`` (..., dof)."""
    if q.ndim == 1:
        return fn(q)
    lead = q.shape[:-1]
    flat = q.reshape((-1, q.shape[-1]))
    out = jax.vmap(fn)(flat)
    return jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), out)


def check_q(chain: Chain, q, name: str = "q"):
    """Validate and convert a joint array: shape ``(..., dof)``, floating dtype, and (when the
    values are concrete, i.e. not inside a caller's ``jit``) finite."""
    if not isinstance(chain, Chain):
        raise TypeError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if q is None or isinstance(q, (str, bytes)):
        raise ValueError(f"{name} must be an array of numbers of shape (..., {chain.dof}), "
                         f"got {q!r}")
    if not isinstance(q, (jax.Array, np.ndarray)):  # lists, scalars, other array types
        try:
            q = np.asarray(q)
        except Exception as exc:  # ragged nested lists and the like
            raise ValueError(f"{name} must be an array of numbers of shape (..., {chain.dof}) "
                             f"({exc})") from None
    if np.dtype(q.dtype).kind not in "biuf":
        raise ValueError(f"{name} must hold real numbers, got dtype {q.dtype}")
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
    if q.ndim == 0 or q.shape[-1] != chain.dof:
        raise ValueError(f"{name} must have shape (..., {chain.dof}) for chain {chain.name!r} "
                         f"(dof={chain.dof}), got shape {tuple(q.shape)}")
    if not isinstance(q, jax.core.Tracer):
        finite = np.isfinite(np.asarray(q))
        if not finite.all():
            idx = np.argwhere(~finite)[0]
            raise ValueError(f"{name} contains NaN or infinite values (first at index "
                             f"{tuple(int(i) for i in idx)})")
    return q


# ---------------------------------------------------------------------- jitted cores
@partial(jax.jit, static_argnums=2)
def _fk_core(chain, q, ee):
    return _to_matrix(_map_batch(lambda x: _ee_single(chain, x, ee), q))


@jax.jit
def _ee_poses_core(chain, q):
    def one(x):
        fr = _joint_frames(chain, x)
        Ts = [_ee_single(chain, x, e, fr) for e in range(chain.n_ee)]
        return jnp.stack([R for R, _ in Ts]), jnp.stack([p for _, p in Ts])
    return _to_matrix(_map_batch(one, q))


@jax.jit
def _link_poses_core(chain, q):
    return _map_batch(lambda x: link_poses_lane(chain, x), q)


@jax.jit
def _points_core(chain, q):
    def one(x):
        _, M, post, base = _joint_frames(chain, x)
        pts = jnp.asarray(chain.points).astype(x.dtype)
        out = []
        for k, row in enumerate(chain.point_rows):
            frame = _const(base) if row < 0 else _compose(M[row], _const(post[row]))
            out.append(_apply_point(frame, pts[k]))
        return jnp.stack(out) if out else jnp.zeros((0, 3), x.dtype)
    return _map_batch(one, q)


@partial(jax.jit, static_argnums=2)
def _jac_core(chain, q, ee):
    return _map_batch(lambda x: _jacobian_single(chain, x, ee)[0], q)


@partial(jax.jit, static_argnums=2)
def _fk_jac_core(chain, q, ee):
    def one(x):
        J, T = _jacobian_single(chain, x, ee)
        return T, J
    T, J = _map_batch(one, q)
    return _to_matrix(T), J


@partial(jax.jit, static_argnums=2)
def _jac_ad_core(chain, q, ee):
    def one(x):
        f = lambda y: _to_matrix(_ee_single(chain, y, ee))  # noqa: E731
        T = f(x)
        dT = jax.jacfwd(f)(x)  # (4, 4, dof)
        lin = dT[:3, 3, :]
        S = jnp.einsum("ijk,lj->ilk", dT[:3, :3, :], T[:3, :3])  # dR R^T, skew per column
        ang = jnp.stack([S[2, 1], S[0, 2], S[1, 0]])
        return jnp.concatenate([lin, ang], axis=0)
    return _map_batch(one, q)


# ---------------------------------------------------------------------- public API
def fk(chain: Chain, q, ee=0):
    """End-effector pose in the world frame, ``(..., 4, 4)`` (base and tool transforms
    included). ``ee`` selects the end-effector of a tree by index or name."""
    return _fk_core(chain, check_q(chain, q), chain.ee_index(ee))


def ee_poses(chain: Chain, q):
    """Poses of all end-effectors, ``(..., n_ee, 4, 4)``."""
    return _ee_poses_core(chain, check_q(chain, q))


def link_poses(chain: Chain, q):
    """World poses of every row's child link frame, ``(..., n_rows, 4, 4)`` (fixed rows
    included; for a DH chain row i is DH frame i)."""
    return _link_poses_core(chain, check_q(chain, q))


def task_points(chain: Chain, q):
    """World positions of the chain's task points, ``(..., n_points, 3)``."""
    return _points_core(chain, check_q(chain, q))


def jacobian(chain: Chain, q, ee=0):
    """Geometric Jacobian of end-effector ``ee``, ``(..., 6, dof)``: linear velocity rows
    first, then angular velocity (thesis eq. 2.5), both in the world frame, the linear part
    taken at the end-effector origin."""
    return _jac_core(chain, check_q(chain, q), chain.ee_index(ee))


def fk_and_jacobian(chain: Chain, q, ee=0):
    """``(fk(chain, q, ee), jacobian(chain, q, ee))`` computed in one pass."""
    return _fk_jac_core(chain, check_q(chain, q), chain.ee_index(ee))


def jacobian_autodiff(chain: Chain, q, ee=0):
    """The geometric Jacobian obtained by ``jax.jacfwd`` of :func:`fk`: linear rows are
    ``d p / d q``, angular rows ``vee(dR/dq R^T)``. Agrees with :func:`jacobian`."""
    return _jac_ad_core(chain, check_q(chain, q), chain.ee_index(ee))
