"""The per-lane problem: joint map, limits, residual and update step of one configured rule.

:class:`Problem` is built at trace time from a chain and a :class:`SolverConfig`; the driver
(:mod:`jaxik.solvers.driver`) calls its pieces inside the iteration loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..rotations import fsum_prod
from . import frames
from .config import SolverConfig
from .joint_maps import JointMap
from .linalg import dsum
from .redundancy import Context, gwpi_weights
from .residual import constrained_parts, resolve_metric
from .update_rules import (clamp_step, halley_step, inverse_step, least_squares_step,
                           manipulability_damping, newton_step, null_space_projection,
                           optimal_step_size, sdls_step, transpose_step)

__all__ = ["Problem", "inward_limits"]


def inward_limits(lower, upper, dtype):
    """The joint limits in ``dtype``, rounded inwards when that dtype is narrower than theirs
    (so a float32 configuration within its float32 limits is also within the exact ones)."""
    lower, upper = jnp.asarray(lower), jnp.asarray(upper)
    lo, hi = lower.astype(dtype), upper.astype(dtype)
    if jnp.dtype(lower.dtype).itemsize > jnp.dtype(dtype).itemsize:
        lo = jnp.where(lo.astype(lower.dtype) < lower, jnp.nextafter(lo, jnp.inf), lo)
        hi = jnp.where(hi.astype(upper.dtype) > upper, jnp.nextafter(hi, -jnp.inf), hi)
    return lo, hi


class Problem:
    """Static per-(chain, config) helpers of one lane, built at trace time: the joint map,
    limits, residual, success criterion and the update step of the configured rule."""

    def __init__(self, chain: Chain, cfg: SolverConfig, dtype):
        self.chain = chain
        self.cfg = cfg
        self.dtype = dtype
        self.metric = resolve_metric(cfg.metric)
        self.parts = constrained_parts(cfg.metric)
        self.jm = JointMap(cfg.joint_map, chain, dtype)
        lim = np.asarray(chain.limited, dtype=bool)
        self.mask = jnp.asarray(lim)
        lower, upper = inward_limits(chain.lower, chain.upper, dtype)
        self.lo = jnp.where(self.mask, lower, 0.0)
        self.hi = jnp.where(self.mask, upper, 0.0)
        kinds = chain.active_kinds
        rev = np.array([k == "revolute" for k in kinds], dtype=bool) & lim
        # limited revolute joints are kept at the representative angle q + 2 pi k that lies
        # in (or closest to) their range: the
        # standard-angle convention of the thesis (Algorithm 1), without which a solution at
        # 200 deg of a +-177 deg joint would be reported out of range
        self.wrap_any = bool(rev.any())
        self.wrap_mask = jnp.asarray(rev)
        free = np.array([k == "revolute" for k in kinds], dtype=bool) & ~lim
        self.unlimited_any = bool(free.any())
        self.unlimited_mask = jnp.asarray(free)
        self.objectives = cfg.all_objectives
        self.obs = cfg.method in ("newton", "lbfgs", "adam")
        self.keeps_pose = bool(self.objectives) or cfg.weighting == "gwpi"
        # the joint-map multipliers are read back from the state by the objectives and GWPI
        # only; GWPI alone keeps its previous gradient (otherwise both are empty arrays, which
        # the lanes carry for nothing)
        self.keeps_a = self.keeps_pose
        self.keeps_gprev = cfg.weighting == "gwpi"
        self.require = cfg.in_range_required
        self.closed_form = cfg.jacobian == "closed_form"
        if cfg.method in ("lbfgs", "adam"):
            if cfg.method == "adam":
                import optax  # only the gradient-descent solvers need it (import time)

                self.tx = optax.adam(cfg.learning_rate)
            else:
                import optax

                self.tx = optax.lbfgs(memory_size=cfg.lbfgs_memory)
        else:
            self.tx = None

    # -------------------------------------------------------------- pieces
    def q_of(self, x):
        q = self.jm.to_q(x)
        if self.cfg.joint_limits == "clamp":
            q = jnp.where(self.mask, jnp.clip(q, self.lo, self.hi), q)
        return q

    def wrap(self, x):
        """Identity map only: each wrapped revolute joint to its best representative angle,
        ``x`` itself when it is in range (exactly: the modulo's rounding would move a joint
        held at its limit by an ulp off it), else the ``x + 2 pi k`` in range or nearest it."""
        if self.jm.mapped or not self.wrap_any:
            return x
        two_pi = 2.0 * np.pi
        lo, hi = self.lo, self.hi
        w = lo + jnp.mod(x - lo, two_pi)            # in [lo, lo + 2 pi)
        below = w - two_pi                          # the representative just below lo
        use_below = (w > hi) & ((w - hi) > (lo - below))
        w = jnp.where(use_below, below, w)
        inside = (x >= lo) & (x <= hi)
        return jnp.where(self.wrap_mask & ~inside, w, x)

    def wrap_unlimited(self, q):
        """Unlimited revolute joints (URDF ``continuous``, full-turn rolls) to (-pi, pi]: the
        returned configuration, whatever turns the iterations took."""
        if not self.unlimited_any:
            return q
        w = np.pi - jnp.mod(np.pi - q, 2.0 * np.pi)
        return jnp.where(self.unlimited_mask, w, q)

    def in_range(self, q):
        return jnp.all(jnp.where(self.mask, (q >= self.lo) & (q <= self.hi), True))

    def penalty(self, q):
        if not self.obs or not self.objectives:
            return jnp.zeros((), q.dtype)
        return sum(o.gain * o.value(self.chain, q) for o in self.objectives)

    def merit_of_x(self, x, T_target):
        """Scalar objective of the optimisation-based methods, ``1/2 |e|^2 + penalties``."""
        q = self.q_of(x)
        e = frames.residual(self.chain, self.cfg, self.metric, q, T_target)
        return 0.5 * dsum(e * e) + self.penalty(q)

    def jac_of_x(self, x, T_target):
        q = self.q_of(x)
        Je = frames.residual_jacobian(self.chain, self.cfg, self.metric, q, T_target,
                                      False)[1]
        return Je * self.jm.multipliers(x)[None, :]

    def evaluate(self, x, T_target):
        """Everything the loop needs at a (virtual) configuration ``x``: the residual and
        its Jacobian from the configured provider (autodiff of the metric, or the closed form
        of :mod:`jaxik.solvers.lm`), the merit, and the success test at this state."""
        cfg = self.cfg
        # every x the driver evaluates is already clamped (start and step, driver._start_x /
        # _propose): with the identity map it is q itself
        q = x if cfg.joint_limits == "clamp" and not self.jm.mapped else self.q_of(x)
        a = self.jm.multipliers(x)
        e, Je, T, J6, pe2, th2, dmin = frames.residual_jacobian(
            self.chain, cfg, self.metric, q, T_target, self.closed_form, clearance=True)
        J = Je * a[None, :] if self.jm.mapped else Je
        if self.obs:
            merit = 0.5 * dsum(e * e) + self.penalty(q)
        else:
            merit = dsum(e * e)
        # the closed form's errors (its position part and rotation vector) give the geodesic
        # criterion without a second pose comparison, against the same margined tolerances
        closed = (pe2, th2) if self.closed_form else None
        reached = frames.reached(cfg, self.parts, T, T_target, self.dtype, closed)
        if closed is not None and cfg.criterion == "geodesic":
            reached = reached & jnp.isfinite(merit)
        inr = self.in_range(q)
        ok = reached & (inr | (not self.require)) & self.clear(dmin)
        return q, a, e, J, T, J6, merit, ok, inr

    def clear(self, dmin):
        """Whether the smallest signed distance ``dmin`` meets the collision constraint's
        margin (True without a constraint)."""
        task = self.cfg.collision
        if task is None:
            return jnp.ones((), bool)
        return dmin >= jnp.asarray(task.margin).astype(self.dtype)

    def held(self, s):
        """The active set of the box constraints (``active_set=True``): joints at a limit
        that the residual's gradient ``J^T e`` pushes further out (descent is ``-J^T e``).
        Without it a clamped joint keeps absorbing its share of every step, so the free
        joints never take the whole correction and the iteration stalls at the limit."""
        g = fsum_prod(s.J, s.e[:, None], axis=0)
        return self.mask & (((s.q <= self.lo) & (g > 0)) | ((s.q >= self.hi) & (g < 0)))

    def context(self, s):
        return Context(self.chain, s.q, s.a, s.T, s.J6, self.lo, self.hi, self.mask)

    def self_motion(self, s):
        """Sum of the objectives' desired corrections (eq. 3.35 / 3.38), or None."""
        if self.obs or not self.objectives:
            return None
        ctx = self.context(s)
        v = None
        for o in self.objectives:
            m = o.motion(ctx)
            v = m if v is None else v + m
        return v

    def damping2(self, s):
        d = self.cfg.effective_damping
        if d == "none":
            return jnp.zeros((), self.dtype)
        if d == "manipulability":
            lam = manipulability_damping(s.J, self.cfg.damping_factor, self.cfg.manip_threshold)
            return lam * lam
        return s.lam * s.lam

    # -------------------------------------------------------------- one step
    def step(self, s, T_target):
        """The correction ``dx`` from the accepted state, plus updated rule state."""
        cfg = self.cfg
        k = cfg.step_size
        method = cfg.method
        gprev, opt = s.gprev, s.opt
        if method == "jt":
            dx = transpose_step(s.J, s.e, k, cfg.stiffness, cfg.step_rule == "optimal")
            v = self.self_motion(s)
            if v is not None:
                dx = dx + least_squares_step(s.J, jnp.zeros_like(s.e), k,
                                             jnp.zeros((), s.e.dtype), v)
        elif method == "ji":
            dx = inverse_step(s.J, s.e, k)
        elif method in ("jpi", "dls"):
            lam2 = self.damping2(s) if method == "dls" or cfg.damping not in (None, "none") \
                else jnp.zeros((), self.dtype)
            hold = self.held(s) if cfg.active_set else None
            if hold is not None:
                s = s._replace(J=jnp.where(hold[None, :], 0.0, s.J))
            winv = None
            if cfg.weighting == "gwpi":
                grad = cfg.gwpi_cost.gradient(self.context(s))
                w, gprev = gwpi_weights(s.a * grad, s.gprev)
                winv = 1.0 / w
            v = self.self_motion(s)
            if cfg.step_rule == "optimal":
                d = least_squares_step(s.J, s.e, jnp.ones((), self.dtype), lam2, None, winv)
                k = optimal_step_size(s.J, s.e, d)
            dx = least_squares_step(s.J, s.e, k, lam2, v, winv, cfg.projector)
            if hold is not None:
                dx = jnp.where(hold, 0.0, dx)
        elif method == "sdls":
            dx = sdls_step(s.J, s.e, k, cfg.sdls_gamma_max)
            v = self.self_motion(s)
            if v is not None:
                dx = dx + null_space_projection(s.J, v, jnp.zeros((), self.dtype))
        elif method == "halley":
            lam2 = self.damping2(s)
            dx, _, _ = halley_step(lambda x: self.jac_of_x(x, T_target), s.x, s.J, s.e, k, lam2)
            v = self.self_motion(s)
            if v is not None:
                proj = lam2 if cfg.projector == "dls" else jnp.zeros_like(lam2)
                dx = dx + null_space_projection(s.J, v, proj)
        elif method == "newton":
            lam2 = self.damping2(s)
            dx = newton_step(lambda x: self.merit_of_x(x, T_target), s.x, k, lam2)
        elif method in ("lbfgs", "adam"):
            f = lambda x: self.merit_of_x(x, T_target)  # noqa: E731
            value, grad = jax.value_and_grad(f)(s.x)
            if method == "adam":
                upd, opt = self.tx.update(grad, s.opt, s.x)
            else:
                upd, opt = self.tx.update(grad, s.opt, s.x, value=value, grad=grad, value_fn=f)
            dx = upd
        else:  # pragma: no cover - validated in config
            raise ValueError(method)
        dx = clamp_step(dx, cfg.max_step)
        return dx, gprev, opt
