"""The lanes of the restart pool (:mod:`jaxik.multistart.pool`): what one lane carries and
one Levenberg-Marquardt iteration of every live lane (:mod:`jaxik.solvers.lm`), apart from the
scheduling that decides which trial a lane runs.

A lane runs one trial: it evaluates its candidate configuration ``qc``, accepts it when the
residual fell (always on the trial's first iteration), adapts the damping (divided by the
gain on acceptance, multiplied otherwise) and takes the active-set step from the accepted
configuration. It ends on success (the true pose error within the tolerances less their
rounding margin), after ``max_iters`` iterations, when the damping reaches ``damping_max``,
or when it stalls (:data:`SLOW_LIMIT` iterations in a row that do not cut the squared
residual by :data:`SLOW_RATIO`). A lane's arithmetic depends on its own arrays only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..metrics import success as _success
from ..solvers import lm
from ..solvers.linalg import dsum

__all__ = ["LANE_KEYS", "ROUND_ITERS", "SLOW_RATIO", "SLOW_LIMIT", "empty_lanes",
           "lm_iteration", "run_round"]

#: LM iterations between two refills of the lanes
ROUND_ITERS = 3
#: a trial has stalled (a local minimum) after SLOW_LIMIT iterations in a row that did not
#: cut the squared residual by the factor SLOW_RATIO
SLOW_RATIO = 0.8
SLOW_LIMIT = 3
#: the per-lane arrays one iteration reads and writes
LANE_KEYS = ("qc", "q", "e", "J", "m", "lam", "bq", "bm", "it", "live", "slow", "succ", "ended",
             "Rt", "pt")


def empty_lanes(P: int, n: int, dtype, lam0) -> dict:
    """The arrays of ``P`` idle lanes of a ``n``-joint chain (:data:`LANE_KEYS`): candidate
    ``qc`` and accepted ``q`` configurations, residual ``e``, Jacobian ``J``, merit ``m``,
    damping ``lam``, best visited ``bq`` / ``bm``, iterations ``it``, flags, and the target's
    rotation ``Rt`` and position ``pt``."""
    i32 = jnp.int32
    return dict(
        it=jnp.zeros((P,), i32), qc=jnp.zeros((P, n), dtype), q=jnp.zeros((P, n), dtype),
        e=jnp.zeros((P, 6), dtype), J=jnp.zeros((P, 6, n), dtype),
        m=jnp.full((P,), jnp.inf, dtype), lam=jnp.full((P,), lam0, dtype),
        Rt=jnp.zeros((P, 3, 3), dtype), pt=jnp.zeros((P, 3), dtype),
        bq=jnp.zeros((P, n), dtype), bm=jnp.full((P,), jnp.inf, dtype),
        live=jnp.zeros((P,), bool), slow=jnp.zeros((P,), i32), succ=jnp.zeros((P,), bool),
        ended=jnp.zeros((P,), bool))


def lm_iteration(chain, cfg, dtype, lo, hi, wrap_mask):
    """``iterate(i, lanes) -> lanes``: one LM iteration of every live lane (a ``fori_loop``
    body), for ``cfg`` (a configuration :mod:`jaxik.solvers.lm` computes) and the enforced
    bounds ``lo``, ``hi`` and wrapped joints ``wrap_mask`` of
    :func:`jaxik.multistart.pool_bank.limits`."""
    ee = cfg.ee
    ipt = jnp.asarray(cfg.max_iters, jnp.int32)
    lam0 = jnp.asarray(cfg.damping_factor, dtype)
    G = jnp.asarray(cfg.damping_gain, dtype)
    lmin = jnp.asarray(cfg.damping_min, dtype)
    lmax = jnp.asarray(cfg.damping_max, dtype)
    # the criterion's own tolerances less its rounding margin (jaxik.metrics.success)
    m_p, m_r = _success.error_margin(dtype)
    ptol = jnp.asarray(cfg.pos_tol, dtype)
    rtol2 = jnp.maximum(jnp.asarray(cfg.rot_tol, dtype) - m_r, 0.0) ** 2
    ev = jax.vmap(lambda q, R, p: lm.evaluate(chain, q, R, p, ee))
    stp = jax.vmap(lm.bounded_step, in_axes=(0, 0, 0, 0, None, None))
    i32 = jnp.int32

    def iterate(_, c):
        """One LM iteration of every live lane (lanes in a trial that has not ended)."""
        live = c["live"]
        ec, Jc, mc, pe2, th2 = ev(c["qc"], c["Rt"], c["pt"])
        fresh = c["it"] == 0
        acc = live & jnp.isfinite(mc) & (fresh | (mc < c["m"]))
        lam = jnp.where(fresh, lam0, jnp.where(acc, jnp.maximum(c["lam"] / G, lmin),
                                               jnp.minimum(c["lam"] * G, lmax)))
        lam = jnp.where(live, lam, c["lam"])
        q = jnp.where(acc[:, None], c["qc"], c["q"])
        e = jnp.where(acc[:, None], ec, c["e"])
        J = jnp.where(acc[:, None, None], Jc, c["J"])
        m = jnp.where(acc, mc, c["m"])
        better = acc & (mc < c["bm"])
        it = c["it"] + live.astype(i32)
        scale = jnp.maximum(1.0, jnp.sqrt(dsum(c["pt"] * c["pt"])))
        ptol2 = jnp.maximum(ptol - m_p * scale, 0.0) ** 2
        success = acc & (pe2 <= ptol2) & (th2 <= rtol2)
        slow = jnp.where(live & ~fresh & ~(acc & (mc < SLOW_RATIO * c["m"])), c["slow"] + 1, 0)
        ended = live & ~success & ((it >= ipt) | (lam >= lmax) | (slow >= SLOW_LIMIT))
        live = live & ~success & ~ended
        qn = lm.project(q + stp(J, e, lam, q, lo, hi), lo, hi, wrap_mask)
        return dict(c, qc=jnp.where(live[:, None], qn, c["qc"]), q=q, e=e, J=J, m=m, lam=lam,
                    bq=jnp.where(better[:, None], q, c["bq"]), bm=jnp.where(better, mc, c["bm"]),
                    it=it, live=live, slow=slow, succ=c["succ"] | success,
                    ended=c["ended"] | ended)

    return iterate


def run_round(iterate, s) -> dict:
    """:data:`ROUND_ITERS` iterations of the lanes of state ``s``; only the lane arrays are
    carried (and returned)."""
    lanes = {k: s[k] for k in LANE_KEYS}
    return jax.lax.fori_loop(0, ROUND_ITERS, iterate, lanes)
