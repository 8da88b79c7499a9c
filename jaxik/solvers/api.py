"""Public entry point :func:`solve` (batched over the targets' leading axes)."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from .config import SolverConfig, make_config
from .driver import IKResult, finalize_lane, init_lane, run_lane, solve_lane
from .residual import metric_size

__all__ = ["solve", "default_q0", "check_targets", "prepare"]

#: incremented each time the jitted core is traced (tests assert no recompiles)
TRACE_COUNT = {"solve": 0, "init": 0, "run": 0, "final": 0, "seeded": 0}


def default_q0(chain: Chain) -> np.ndarray:
    """The thesis's reference start (6.1.11): ``q0 = q_l + 0.3 (q_h - q_l)`` (nominal limits
    for unbounded joints)."""
    if isinstance(chain.lower, jax.core.Tracer) or isinstance(chain.upper, jax.core.Tracer):
        # a chain passed through jit as an argument: the same formula on the traced limits
        lo = jnp.where(jnp.isfinite(chain.lower), chain.lower, -np.pi)
        hi = jnp.where(jnp.isfinite(chain.upper), chain.upper, np.pi)
        return lo + 0.3 * (hi - lo)
    lo, hi = chain.nominal_limits()
    return lo + 0.3 * (hi - lo)


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_targets(T_target, name: str = "T_target"):
    """Validate target poses: shape (..., 4, 4), floating dtype and, when the values are
    concrete, finite with an orthonormal right-handed rotation and last row (0, 0, 0, 1)."""
    T = jnp.asarray(T_target)
    if not jnp.issubdtype(T.dtype, jnp.floating):
        T = T.astype(jnp.result_type(float))
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got shape {tuple(T.shape)}")
    if _is_concrete(T) and T.size:
        A = np.asarray(T, dtype=np.float64)
        finite = np.isfinite(A).all(axis=(-2, -1))
        if not finite.all():
            idx = tuple(int(i) for i in np.argwhere(~finite)[0])
            raise ValueError(f"{name} contains NaN or infinite values (first bad target at "
                             f"index {idx})")
        tol = 1e-6 if T.dtype == jnp.float64 else 1e-4
        R = A[..., :3, :3]
        err = np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max(axis=(-2, -1))
        det = np.linalg.det(R)
        bottom = np.abs(A[..., 3, :] - np.array([0, 0, 0, 1.0])).max(axis=-1)
        bad = (err > tol) | (det < 0) | (bottom > tol)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{name} must hold homogeneous transforms with an orthonormal, right-handed "
                f"rotation block and last row (0, 0, 0, 1); the target at index {idx} is not "
                f"(|R^T R - I| = {float(np.asarray(err)[idx]):.3g}, det = "
                f"{float(np.asarray(det)[idx]):.3g})")
    return T


def prepare(chain: Chain, T_target, q0, config, overrides):
    """Validate and convert the inputs of :func:`solve` / :func:`solve_batch`.

    Returns ``(T (N,4,4), q0 (N,dof), cfg (cast), lead_shape)``."""
    if not isinstance(chain, Chain):
        raise TypeError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    cfg = make_config(config, **overrides)
    T = check_targets(T_target)
    dtype = T.dtype
    lead = T.shape[:-2]
    if q0 is None:
        q0 = jnp.asarray(default_q0(chain), dtype)
    q0 = jnp.asarray(q0)
    if not jnp.issubdtype(q0.dtype, jnp.floating):
        q0 = q0.astype(dtype)
    q0 = q0.astype(dtype)
    if q0.ndim == 0 or q0.shape[-1] != chain.dof:
        raise ValueError(f"q0 must have shape (dof,) or (..., dof) with dof={chain.dof} for "
                         f"chain {chain.name!r}, got shape {tuple(q0.shape)}")
    try:
        q0 = jnp.broadcast_to(q0, lead + (chain.dof,))
    except ValueError:
        raise ValueError(f"q0 of shape {tuple(q0.shape)} does not broadcast to the targets' "
                         f"leading shape {lead} + ({chain.dof},)") from None
    if _is_concrete(q0) and q0.size and not np.isfinite(np.asarray(q0)).all():
        raise ValueError("q0 contains NaN or infinite values")
    cfg.validate(chain, metric_size(cfg.metric))
    cfg = cfg.cast(dtype)
    N = int(np.prod(lead)) if lead else 1
    return T.reshape((N, 4, 4)), q0.reshape((N, chain.dof)), cfg, lead


@jax.jit
def _solve_core(chain, cfg, T, q0):
    TRACE_COUNT["solve"] += 1
    return jax.vmap(lambda t, q: solve_lane(chain, cfg, t, q))(T, q0)


def bank_index(chain, strategy, bank, cfg, seed):
    """The seed index a kdtree ``strategy`` needs (None for the other strategies)."""
    from ..multistart import parse_strategy
    from ..seeded import _as_index

    name, kw = parse_strategy(strategy)
    stages = kw["stages"] if name == "cascade" else [strategy]
    if not any(parse_strategy(st)[0] == "kdtree" for st in stages):
        if bank is not None:
            raise ValueError(f"bank is only used by the kdtree strategy, got seeds={strategy!r}")
        return None
    return _as_index(chain, bank, cfg.ee, seed)


@partial(jax.jit, static_argnames=("strategy", "seed", "round_iters", "iters_per_trial"))
def _seeded_core(chain, cfg, T, q0, index, *, strategy, seed, round_iters, iters_per_trial):
    from ..seeded import seeded_solve

    TRACE_COUNT["seeded"] += 1
    return seeded_solve(chain, cfg, T, q0, strategy, bank=index, seed=seed,
                        round_iters=round_iters, iters_per_trial=iters_per_trial)


@jax.jit
def _init_core(chain, cfg, T, q0):
    TRACE_COUNT["init"] += 1
    return jax.vmap(lambda t, q: init_lane(chain, cfg, t, q))(T, q0)


@jax.jit
def _run_core(chain, cfg, T, state, n_iters):
    TRACE_COUNT["run"] += 1
    return jax.vmap(lambda t, s: run_lane(chain, cfg, t, s, n_iters))(T, state)


@jax.jit
def _final_core(chain, cfg, T, state):
    TRACE_COUNT["final"] += 1
    return jax.vmap(lambda t, s: finalize_lane(chain, cfg, t, s))(T, state)


def solve(chain: Chain, T_target, q0=None, config: SolverConfig | str | None = None, *,
          seeds: str | None = None, bank=None, seed: int = 0, round_iters: int = 5,
          iters_per_trial: int | None = None, **overrides) -> IKResult:
    """Solve inverse kinematics for target poses ``T_target`` of shape ``(..., 4, 4)``.

    ``q0``: start configuration(s), ``(dof,)`` or ``(..., dof)`` broadcasting to the targets;
    default the thesis's ``q_l + 0.3 (q_h - q_l)`` (6.1.11). ``config``: a
    :class:`SolverConfig`, a thesis key such as ``"DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"`` or
    None (DLS-ADF, VJM-TM, DiCaCo+AxInPr(ijk), MNI 60, thesis success criterion);
    ``overrides`` replace config fields (``solve(chain, T, max_iters=100, damping_factor=.3)``).

    Returns an :class:`IKResult` whose fields have the targets' leading shape. Works under
    ``jax.jit`` and ``jax.vmap``; new targets of the same shape and new numeric
    hyperparameters reuse the compiled code. Computes in the targets' dtype (float32 or
    float64; float64 is needed for tolerances below ~1e-5). Invalid inputs raise ValueError
    when concrete; under a caller's jit a non-finite target yields ``success=False`` and
    ``status == Status.INVALID_TARGET`` with a finite ``q``.

    ``seeds``: a multi-start strategy (``"serial:K"``, ``"kdtree:K"``, ``"kdtree:K:parallel"``,
    ``"parallel:K"``, ``"race:KEY1|KEY2"``, ``"stepwise:D"``, see :mod:`jaxik.seeded`),
    traced into the same computation, so it also works under ``jit``. The result is then a
    :class:`jaxik.seeded.SeededResult` (the IKResult fields plus ``trial`` and
    ``n_trials``). ``bank`` (kdtree: a :class:`jaxik.kdtree.SeedIndex` / ``SeedBank``; default
    the RND10000 bank of ``seed``), ``seed`` (random starts), ``round_iters`` (iterations
    between checks that stop a solved target's other trials) and ``iters_per_trial``
    (default: the full MNI for parallel trials, ``MNI // K`` for serial ones) go with it.
    On CPU, :func:`jaxik.solve_batch` with the same ``seeds`` is faster for large batches
    (it compacts finished lanes away on the host).
    """
    T, q0, cfg, lead = prepare(chain, T_target, q0, config, overrides)
    N = T.shape[0]
    Np = pad_size(N)
    if Np != N:
        T = jnp.concatenate([T, jnp.broadcast_to(T[:1], (Np - N, 4, 4))])
        q0 = jnp.concatenate([q0, jnp.broadcast_to(q0[:1], (Np - N,) + q0.shape[1:])])
    if seeds is not None:
        from ..multistart import _check_iters, _nonneg_int, _round_iters

        seed = _nonneg_int(seed, "seed")  # static arguments: checked, never truncated
        res = _seeded_core(chain, cfg, T, q0, bank_index(chain, seeds, bank, cfg, seed),
                           strategy=seeds, seed=seed, round_iters=_round_iters(round_iters),
                           iters_per_trial=_check_iters(iters_per_trial))
        return jax.tree_util.tree_map(lambda x: x[:N].reshape(lead + x.shape[1:]), res)
    res = _solve_core(chain, cfg, T, q0)
    return jax.tree_util.tree_map(lambda x: x[:N].reshape(lead + x.shape[1:]), res)


#: batches are padded to a multiple of this many lanes
LANE_MULTIPLE = 8


def pad_size(n: int) -> int:
    """Padded batch size. XLA's CPU code computes full vector registers and a scalar
    remainder with different (last-bit) arithmetic for transcendental functions, so a lone
    target would otherwise take a different code path from the same target inside a batch.
    Padding to a multiple of 8 keeps every lane on vector code. Bitwise identity across batch
    sizes is still not guaranteed (XLA may block loops differently), and the iterations of a
    target that does not converge quickly amplify last-bit differences: a 1e-14 change of q0
    changes the outcome of ~20 % of PA10 targets under DLS-ADF/VJM-TM, a chaotic regime that
    is a property of the method, not of the batching. Lanes never interact (a permuted batch
    gives bitwise permuted results; tested)."""
    return max(LANE_MULTIPLE, -(-n // LANE_MULTIPLE) * LANE_MULTIPLE)
