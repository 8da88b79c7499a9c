"""Input checks and conversion shared by every IK entry point.

Targets are validated once here: shape ``(..., 4, 4)``, finite, a rotation block that is
orthonormal and right-handed up to :data:`ORTHONORMAL_TOL` (re-orthonormalised to the nearest
rotation, so poses written to a file with 6 decimals are accepted) and last row
``(0, 0, 0, 1)``. With concrete values a bad target raises a ValueError naming its index; under
a caller's ``jit`` the same test turns it into a NaN pose that the solver reports as
``Status.INVALID_TARGET`` with ``success=False`` (:func:`sanitize_targets`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..memo import Memo, ObjectMemo
from ..chain import Chain
from ..metrics import MultiFrame
from ..metrics.success import check_tolerances
from . import frames
from .config import SolverConfig, make_config
from .residual import metric_size

__all__ = ["ORTHONORMAL_TOL", "check_targets", "sanitize_targets", "orthonormalize",
           "default_q0", "prepare", "clean_targets", "is_concrete", "check_int", "run_dtype", "bucket_size"]

#: largest |R^T R - I| (and |last row - (0, 0, 0, 1)|) accepted in a target; rotations within
#: it are replaced by the nearest rotation matrix
ORTHONORMAL_TOL = 1e-4


def is_concrete(*xs) -> bool:
    """True when no argument is a jax tracer (values known: checks can run on the host)."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def check_int(v, name: str, minimum: int = 0) -> int:
    """A Python/numpy integer >= ``minimum`` (bools and floats refused, never truncated)."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return int(v)


def _cross(a, b, xp=jnp):
    return xp.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def orthonormalize(R, iterations: int = 3, xp=jnp):
    """The nearest rotation to ``R (..., 3, 3)`` by the polar Newton iteration
    ``R <- (R + R^-T) / 2`` (quadratic: 1e-4 -> 1e-8 -> 1e-16); ``R^-T`` from the cofactors.
    ``xp``: the array module (``jax.numpy``, or ``numpy`` for concrete host arrays)."""
    if xp is np:
        return _orthonormalize_np(R, iterations)
    for _ in range(iterations):
        c0, c1, c2 = R[..., :, 0], R[..., :, 1], R[..., :, 2]
        k12 = _cross(c1, c2, xp)
        cof = xp.stack([k12, _cross(c2, c0, xp), _cross(c0, c1, xp)], axis=-1)
        p = c0 * k12
        det = (p[..., 0] + p[..., 1] + p[..., 2])[..., None, None]
        det = xp.where(det == 0, 1.0, det)
        R = 0.5 * (R + cof / det)
    return R


_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])
_EYE3, _LAST_ROW = np.eye(3), np.array([0.0, 0.0, 0.0, 1.0])


def _orthonormalize_np(R, iterations):
    """:func:`orthonormalize` for numpy arrays with the same floating-point operations in
    the same order (so the same bits), the three cofactor columns ``c1 x c2``, ``c2 x c0``,
    ``c0 x c1`` taken at once by index permutations: a few numpy calls per iteration instead
    of a few dozen (the per-call cost that dominates a single target; ``take`` with index
    arrays measured twice as fast as fancy indexing with lists on one target)."""
    for _ in range(iterations):
        P, Q = R.take(_NEXT, axis=-1), R.take(_AFTER, axis=-1)
        cof = P.take(_NEXT, axis=-2) * Q.take(_AFTER, axis=-2) - \
            P.take(_AFTER, axis=-2) * Q.take(_NEXT, axis=-2)
        p = R[..., :, 0] * cof[..., :, 0]
        det = (p[..., 0] + p[..., 1] + p[..., 2])[..., None, None]
        det = np.where(det == 0, 1.0, det)
        R = 0.5 * (R + cof / det)
    return R


def _rigidity_error(T, xp=jnp):
    """``(|R^T R - I|, det R, |last row - (0, 0, 0, 1)|)`` of finite targets ``T``."""
    R = T[..., :3, :3]
    RtR = (R[..., :, :, None] * R[..., :, None, :]).sum(axis=-3)
    err = xp.max(xp.abs(RtR - xp.eye(3, dtype=T.dtype)), axis=(-2, -1))
    c0, c1, c2 = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    p = c0 * _cross(c1, c2, xp)
    det = p[..., 0] + p[..., 1] + p[..., 2]
    bottom = xp.max(xp.abs(T[..., 3, :] - xp.asarray([0, 0, 0, 1], T.dtype)), axis=-1)
    return err, det, bottom


def sanitize_targets(T):
    """``T (..., 4, 4)`` -> (cleaned targets, valid mask). Valid targets get the nearest
    rotation and an exact last row; invalid ones (non-finite, |R^T R - I| or the last row off
    by more than :data:`ORTHONORMAL_TOL`, or a reflection) become all-NaN, which the solver
    reports as ``Status.INVALID_TARGET``. Pure jax, usable under ``jit``; concrete targets are
    cleaned with numpy on the host and come back as numpy arrays (the same element-wise
    operations, without the dispatch cost of one small device computation per operation)."""
    xp = np if is_concrete(T) else jnp
    if xp is np:
        T = np.asarray(T)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        ok = xp.isfinite(T)
        # finiteness of the targets as given; the rigidity test runs on a NaN-free copy
        finite = xp.all(ok, axis=(-2, -1))
        err, det, bottom = _rigidity_error(xp.where(ok, T, 0.0), xp)
        valid = finite & (err <= ORTHONORMAL_TOL) & (det > 0) & (bottom <= ORTHONORMAL_TOL)
        R = orthonormalize(xp.where(valid[..., None, None], T[..., :3, :3],
                                    xp.eye(3, dtype=T.dtype)), xp=xp)
    top = xp.concatenate([R, T[..., :3, 3:4]], axis=-1)
    last = xp.broadcast_to(xp.asarray([0, 0, 0, 1], T.dtype), T.shape[:-2] + (1, 4))
    clean = xp.concatenate([top, last], axis=-2)
    clean = xp.where(valid[..., None, None], clean, xp.nan).astype(T.dtype)
    return clean, valid


def _real_array(x, name):
    """``x`` as a real floating jax array, or a ValueError naming the argument."""
    if x is None or isinstance(x, (str, bytes)):
        raise ValueError(f"{name} must be an array of numbers, got {x!r}")
    if not isinstance(x, jax.core.Tracer):
        try:
            a = np.asarray(x)
        except Exception as exc:  # ragged nested lists and the like
            raise ValueError(f"{name} must be an array of numbers ({exc})") from None
        if a.dtype.kind not in "biuf":
            raise ValueError(f"{name} must hold real numbers, got dtype {a.dtype}")
    elif not (jnp.issubdtype(x.dtype, jnp.floating) or jnp.issubdtype(x.dtype, jnp.integer)
              or x.dtype == jnp.bool_):
        raise ValueError(f"{name} must hold real numbers, got dtype {x.dtype}")
    if isinstance(x, jax.core.Tracer):
        x = jnp.asarray(x)
        if not jnp.issubdtype(x.dtype, jnp.floating):
            x = x.astype(jnp.result_type(float))
        return x
    # concrete: a host array of the dtype jax would use (float64 only with x64 enabled); the
    # jitted solver takes it as it is, without a separate device copy per argument
    a = np.asarray(x)
    if not np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.dtype(jnp.result_type(float)))
    return a.astype(jax.dtypes.canonicalize_dtype(a.dtype), copy=False)


def run_dtype(x) -> np.dtype:
    """The floating dtype jax computes with ``x`` in, as :func:`check_targets` converts it:
    integers and booleans become jax's default float, and float64 becomes float32 when x64
    is off (``np.float64`` targets then solve in float32, at float32's tolerances). Anything
    without a dtype counts as jax's default float."""
    dt = getattr(x, "dtype", None)
    if dt is None:
        try:
            dt = np.asarray(x).dtype
        except (TypeError, ValueError):
            dt = None
    if dt is None or not np.issubdtype(np.dtype(dt), np.floating):
        return np.dtype(jnp.result_type(float))
    return np.dtype(jax.dtypes.canonicalize_dtype(dt))


def check_targets(T_target, name: str = "T_target"):
    """Validate target poses: shape (..., 4, 4) and a floating dtype; when the values are
    concrete also finite with an orthonormal right-handed rotation (within
    :data:`ORTHONORMAL_TOL`) and last row (0, 0, 0, 1), raising a ValueError naming the
    first bad target. Returns the targets as an array (numpy when concrete; not yet
    re-orthonormalised)."""
    T = _real_array(T_target, name)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got shape {tuple(T.shape)}")
    if is_concrete(T) and T.size:
        A = np.asarray(T, dtype=np.float64)
        if not np.isfinite(A).all():
            finite = np.isfinite(A).all(axis=(-2, -1))
            idx = tuple(int(i) for i in np.argwhere(~finite)[0])
            raise ValueError(f"{name} contains NaN or infinite values (first bad target at "
                             f"index {idx})")
        # a few numpy calls whatever the batch (a single pose pays their fixed cost only)
        R = A[..., :3, :3]
        err = np.abs(np.matmul(np.swapaxes(R, -1, -2), R) - _EYE3).max(axis=(-2, -1))
        det = np.linalg.det(R)
        bottom = np.abs(A[..., 3, :] - _LAST_ROW).max(axis=-1)
        bad = (err > ORTHONORMAL_TOL) | (det <= 0) | (bottom > ORTHONORMAL_TOL)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{name} must hold homogeneous transforms with an orthonormal, right-handed "
                f"rotation block and last row (0, 0, 0, 1) (up to {ORTHONORMAL_TOL:g}); the "
                f"target at index {idx} is not (|R^T R - I| = {float(err[idx]):.3g}, det = "
                f"{float(det[idx]):.3g}, last row off by {float(bottom[idx]):.3g})")
    return T


def default_q0(chain: Chain):
    """The thesis's reference start (6.1.11): ``q0 = q_l + 0.3 (q_h - q_l)`` (nominal limits
    for unbounded joints). Works for a chain whose limits are traced."""
    if not is_concrete(chain.lower, chain.upper):
        lo = jnp.where(jnp.isfinite(chain.lower), chain.lower, -np.pi)
        hi = jnp.where(jnp.isfinite(chain.upper), chain.upper, np.pi)
        return lo + 0.3 * (hi - lo)
    hit = _Q0.get(chain)
    if hit is None:
        lo, hi = chain.nominal_limits()
        hit = _Q0.put(chain, (), lo + 0.3 * (hi - lo))
        hit.flags.writeable = False
    return hit


#: the reference start of concrete chains, per chain object
_Q0 = ObjectMemo(64)


_VALID = Memo(256)


def _validated(cfg: SolverConfig, chain: Chain) -> None:
    """``cfg.validate`` for this chain's structure, remembered for hashable configs (a
    repeated call with the same config and robot does not check again)."""
    try:
        key = (cfg, chain.dof, chain.n_ee, bool(chain.body_rows))
        if key in _VALID:
            return
    except TypeError:
        key = None
    cfg.validate(chain, metric_size(cfg.metric))
    if key is not None and is_concrete(cfg):
        _VALID.put(key, True)


def _ee_override(chain: Chain, ee):
    """``ee=`` of an entry point: an index or name, or a sequence of them (several tips)."""
    def one(v):
        if isinstance(v, str):  # an end-effector name, looked up as fk does
            try:
                return chain.ee_index(v)
            except ValueError as exc:
                raise ValueError(f"ee: {exc}") from None
        return v
    if isinstance(ee, (tuple, list)):
        return tuple(one(v) for v in ee)
    return one(ee)


def _whole_body_config(chain: Chain, cfg: SolverConfig, overrides, com, every_tip,
                       default_solver):
    """The config of the task the call asks for: every tip of a chain with several
    end-effectors when ``every_tip`` (the caller gave no :class:`SolverConfig`) and no
    ``ee``; ``com`` given: the centre of mass too; a single-frame metric repeated on every
    tip; with the default solver (``default_solver``) a whole-body task's iteration
    defaults :data:`jaxik.solvers.frames.WHOLE_BODY_DEFAULTS` where ``overrides`` does not
    set them."""
    changes = {}
    if every_tip and "ee" not in overrides and chain.n_ee > 1 and cfg.ee == 0:
        changes["ee"] = tuple(range(chain.n_ee))
    if com is not None:
        changes["com"] = True
    ee = changes.get("ee", cfg.ee)
    if isinstance(ee, tuple) and not getattr(cfg.metric, "wraps", False):
        changes["metric"] = MultiFrame.repeat(cfg.metric, len(ee))
    if default_solver and (isinstance(ee, tuple) or com is not None):
        changes.update({k: v for k, v in frames.WHOLE_BODY_DEFAULTS.items()
                        if k not in overrides})
    return cfg.replace(**changes) if changes else cfg


def _pack_whole_body(cfg: SolverConfig, T, com, lead_tips):
    """Targets ``T (..., k, 4, 4)`` (or ``(..., 4, 4)`` for one tip) and ``com (..., 3)`` as
    the stacks of :mod:`jaxik.solvers.frames`; returns ``(T (..., F, 4, 4), lead)``."""
    k = len(frames.tips(cfg))
    if isinstance(cfg.ee, tuple):
        if T.ndim < 3 or T.shape[-3] != k:
            raise ValueError(f"T_target must have shape (..., {k}, 4, 4) for the {k} tips "
                             f"{lead_tips} (pass ee=<one end-effector> to solve one), got "
                             f"shape {tuple(T.shape)}")
        lead = T.shape[:-3]
    else:
        lead = T.shape[:-2]
        T = T[..., None, :, :]
    if not cfg.com:
        return T, lead
    c = _real_array(com, "com").astype(T.dtype)
    xp = np if isinstance(c, np.ndarray) and isinstance(T, np.ndarray) else jnp
    if c.ndim == 0 or c.shape[-1] != 3:
        raise ValueError(f"com must have shape (3,) or (..., 3), got shape {tuple(c.shape)}")
    try:
        c = xp.broadcast_to(c, lead + (3,))
    except ValueError:
        raise ValueError(f"com of shape {tuple(c.shape)} does not broadcast to the targets' "
                         f"leading shape {lead} + (3,)") from None
    if is_concrete(c) and np.isinf(np.asarray(c)).any():
        raise ValueError("com contains infinite values (NaN components are free; the others "
                         "must be finite)")
    frame = frames.com_target_frame(c, T.dtype, xp)[..., None, :, :]
    return xp.concatenate([T, frame], axis=-3), lead


def prepare(chain: Chain, T_target, q0, config, overrides, com=None, every_tip=False,
            default_solver=False, defer_clean=False):
    """Validate and convert the inputs of an IK entry point.

    Returns ``(T (N,4,4) cleaned, q0 (N,dof), cfg (cast to the targets' dtype), lead)``; for
    a whole-body task (several tips, ``com``: :mod:`jaxik.solvers.frames`) ``T`` is the
    ``(N, F, 4, 4)`` stack of the tips' targets and the centre-of-mass frame.
    ``defer_clean``: concrete single-frame targets come back checked but not yet cleaned (a
    host array; the caller runs :func:`sanitize_targets` on them, inside its compiled
    program or with :func:`clean_targets`). ``every_tip``:
    a chain with several end-effectors solves all of them unless ``ee`` says otherwise;
    ``default_solver``: the caller gave no config (see :func:`_whole_body_config`)."""
    if not isinstance(chain, Chain):
        raise TypeError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if "ee" in overrides:
        overrides = dict(overrides, ee=_ee_override(chain, overrides["ee"]))
    cfg = make_config(config, **overrides)
    if not isinstance(cfg, SolverConfig):  # pragma: no cover - make_config guarantees it
        raise TypeError("config")
    cfg = _whole_body_config(chain, cfg, overrides, com, every_tip, default_solver)
    T = check_targets(T_target)
    dtype = T.dtype
    whole = isinstance(cfg.ee, tuple) or cfg.com
    if whole:
        names = [chain.ee_names[e] for e in (cfg.ee if isinstance(cfg.ee, tuple)
                                             else (cfg.ee,))]
        T, lead = _pack_whole_body(cfg, T, com, names)
    else:
        if com is not None:  # pragma: no cover - com given makes the task whole-body
            raise ValueError("com")
        lead = T.shape[:-2]
    if q0 is None:
        q0 = default_q0(chain)
    q0 = _real_array(q0, "q0").astype(dtype)
    xp = np if isinstance(q0, np.ndarray) else jnp
    if q0.ndim == 0 or q0.shape[-1] != chain.dof:
        raise ValueError(f"q0 must have shape (dof,) or (..., dof) with dof={chain.dof} for "
                         f"chain {chain.name!r}, got shape {tuple(q0.shape)}")
    try:
        q0 = xp.broadcast_to(q0, lead + (chain.dof,))
    except ValueError:
        raise ValueError(f"q0 of shape {tuple(q0.shape)} does not broadcast to the targets' "
                         f"leading shape {lead} + ({chain.dof},)") from None
    if is_concrete(q0) and q0.size and not np.isfinite(np.asarray(q0)).all():
        raise ValueError("q0 contains NaN or infinite values")
    _validated(cfg, chain)
    if is_concrete(cfg.pos_tol, cfg.rot_tol):
        check_tolerances(dtype, cfg.pos_tol, cfg.rot_tol, name="config.")
    cfg = cfg.cast(dtype)
    N = math.prod(lead)
    frame_shape = T.shape[len(lead):]
    T = T.reshape((N,) + frame_shape)
    if N and whole:
        k = frame_shape[0] - int(cfg.com)
        tips, _ = sanitize_targets(T[:, :k])
        # a lane with one bad tip is invalid as a whole (NaN everywhere: INVALID_TARGET)
        tx = np if isinstance(tips, np.ndarray) and isinstance(T, np.ndarray) else jnp
        bad = ~(tx.all(tx.isfinite(tips), axis=(-3, -2, -1)))
        T = tx.concatenate([tips, T[:, k:]], axis=1) if cfg.com else tips
        T = tx.where(bad[:, None, None, None], np.nan, T).astype(dtype)
    elif N and not (defer_clean and isinstance(T, np.ndarray)):
        T, _ = sanitize_targets(T)
    return T, q0.reshape((N, chain.dof)), cfg, lead


def clean_targets(T):
    """The cleaned targets of :func:`sanitize_targets` (for targets :func:`prepare` left
    uncleaned with ``defer_clean``)."""
    return sanitize_targets(T)[0] if T.shape[0] else T


def bucket_size(n: int) -> int:
    """The one padding rule of jaxik's compiled batch programs: ``n`` rows are padded to the
    next size of 1, 2, 8, 32, 128, 512, ... (times four from 8), so few programs cover every
    batch size (the restart pool pads a call's targets to it; the host runner's working sets,
    :func:`jaxik.multistart.host.ladder_fit`, the sizes from 8 up to its block; the analytic
    PR2 solver's batches, the sizes from 8)."""
    if n <= 2:
        return max(int(n), 1)
    b = 8
    while b < n:
        b *= 4
    return b
