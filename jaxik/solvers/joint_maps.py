"""Virtual joint-space mapping (thesis 3.3.3, eq. 3.47-3.50).

The solver iterates on virtual joints ``theta`` (unbounded) and the actual joints are
``q_j = f_j(theta_j)``, so the returned ``q`` can never leave ``[q_l, q_h]``:

* ``identity``: ``q = theta`` (no mapping; also used for every joint whose range is not
  enforced, ``Chain.limited[j] == False``);
* ``linear`` (eq. 3.49): ``q = alpha theta + beta``, ``alpha = (q_h - q_l) / (2 pi)``,
  ``beta = (q_h + q_l) / 2``; after each update ``theta`` is brought back to ``[-pi, pi]``
  (the standard angle of Algorithm 1), which is the discontinuity the thesis mentions;
* ``trig`` (eq. 3.50): ``q = alpha cos(theta) + beta``, ``alpha = (q_h - q_l) / 2``.

The Jacobian multipliers ``a_j = df_j/dtheta_j`` (the diagonal matrix ``A`` of the virtual
error Jacobian ``J_e A``) are ``alpha`` and ``-alpha sin(theta)``. The mapped value is also
clipped to ``[q_l, q_h]`` so that rounding can never report a joint one ulp out of range.
"""

from __future__ import annotations

import numpy as np
import jax.numpy as jnp

__all__ = ["MAPS", "JointMap"]

MAPS = ("identity", "linear", "trig")


class JointMap:
    """Mapping between virtual and actual joints for one chain (built at trace time)."""

    def __init__(self, kind: str, chain, dtype):
        if kind not in MAPS:
            raise ValueError(f"joint map must be one of {MAPS}, got {kind!r}")
        self.kind = kind
        lim = np.asarray(chain.limited, dtype=bool) if chain.dof else np.zeros(0, bool)
        self.mask_np = lim
        self.mapped = kind != "identity" and bool(lim.any())
        lo = jnp.asarray(chain.lower).astype(dtype)
        hi = jnp.asarray(chain.upper).astype(dtype)
        m = jnp.asarray(lim)
        self.mask = m
        # safe finite bounds for the masked arithmetic (unlimited joints are not mapped)
        self.lo = jnp.where(m, lo, 0.0)
        self.hi = jnp.where(m, hi, 0.0)
        self.beta = 0.5 * (self.hi + self.lo)
        if kind == "linear":
            self.alpha = (self.hi - self.lo) / (2.0 * np.pi)
        else:
            self.alpha = 0.5 * (self.hi - self.lo)
        self.dtype = dtype

    # ------------------------------------------------------------------
    def to_q(self, theta):
        """Actual joints ``q = f(theta)`` (eq. 3.47)."""
        if not self.mapped:
            return theta
        if self.kind == "linear":
            v = self.alpha * theta + self.beta
        else:
            v = self.alpha * jnp.cos(theta) + self.beta
        return jnp.where(self.mask, jnp.clip(v, self.lo, self.hi), theta)

    def multipliers(self, theta):
        """Diagonal of ``A``: ``a_j = df_j/dtheta_j`` (1 for unmapped joints)."""
        if not self.mapped:
            return jnp.ones_like(theta)
        if self.kind == "linear":
            a = self.alpha * jnp.ones_like(theta)
        else:
            a = -self.alpha * jnp.sin(theta)
        return jnp.where(self.mask, a, 1.0)

    def normalize(self, theta):
        """Linear map: bring mapped virtual joints back to ``[-pi, pi]`` (Algorithm 1)."""
        if not self.mapped or self.kind != "linear":
            return theta
        w = theta - 2.0 * np.pi * jnp.round(theta / (2.0 * np.pi))
        return jnp.where(self.mask, w, theta)

    def from_q(self, q):
        """Virtual joints for an actual configuration. ``q`` is first clipped into range; for
        the trigonometric map the branch ``theta in (0, pi)`` is taken and kept a few ulps away
        from 0 and pi, where ``a_j = 0`` would freeze the joint."""
        if not self.mapped:
            return q
        qc = jnp.clip(q, self.lo, self.hi)
        safe_alpha = jnp.where(self.mask & (self.alpha > 0), self.alpha, 1.0)
        if self.kind == "linear":
            th = (qc - self.beta) / safe_alpha
        else:
            eps = 64.0 * jnp.finfo(self.dtype).eps
            c = jnp.clip((qc - self.beta) / safe_alpha, -1.0 + eps, 1.0 - eps)
            th = jnp.arccos(c)
        return jnp.where(self.mask, th, q)
