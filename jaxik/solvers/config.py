"""Solver configuration: static algorithm choices plus array hyperparameters.

:class:`SolverConfig` is a pytree. Its *static* fields (method, damping mode, joint-limit
handling, metric key, criterion ...) decide which computation is traced and are part of the
jit cache key; its *array* fields (maximum number of iterations, step size, damping factor
and gain, tolerances, objective gains ...) are leaves, so changing them never recompiles.

Configs are built as typed objects (``SolverConfig(method="dls", damping="adaptive",
joint_limits="vjm_trig")``) or from the thesis's test keys with :func:`parse_config`, e.g.
``parse_config("DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60")`` (thesis chapter 6 naming).
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "SolverConfig",
    "parse_config",
    "make_config",
    "METHODS",
    "DAMPINGS",
    "JOINT_LIMITS",
    "PROJECTORS",
    "WEIGHTINGS",
    "STEP_RULES",
    "JACOBIAN_METHODS",
    "OPTIMIZATION_METHODS",
]

#: update rules: Jacobian transpose (eq. 2.8), inverse (3.9), pseudo-inverse (3.22), damped
#: least squares (3.27-3.28), selectively damped least squares (Buss & Kim), Halley's method,
#: Newton's method on g = |e|^2 with the exact Hessian (2.0.8, eq. 3.3), optax L-BFGS / Adam.
METHODS = ("jt", "ji", "jpi", "dls", "sdls", "halley", "newton", "lbfgs", "adam")
JACOBIAN_METHODS = ("jt", "ji", "jpi", "dls", "sdls", "halley")
OPTIMIZATION_METHODS = ("newton", "lbfgs", "adam")
#: damping of the least-squares inverse: none (pseudo-inverse), constant (DLS-CDF, eq. 3.27),
#: adaptive (DLS-ADF, 3.2.1.1: divide/multiply by a gain on convergence/divergence, divergent
#: steps rejected), manipulability (eq. 3.29).
DAMPINGS = ("none", "constant", "adaptive", "manipulability")
#: joint-limit handling: none, gradient projection of the mid-range cost (3.3.1.2), virtual
#: joint-space mapping linear / trigonometric (3.3.3, eq. 3.49 / 3.50), clamping to the range.
JOINT_LIMITS = ("none", "gpm", "vjm_linear", "vjm_trig", "clamp")
#: null-space projector of the self-motion term: I - J^+ J (eq. 3.34, 3.40) or the DLS form
#: I - J^* J of Chiaverini (eq. 3.41).
PROJECTORS = ("pinv", "dls")
#: joint weighting of the inverse: none, or the gradient-weighted pseudo-inverse (3.3.2).
WEIGHTINGS = ("none", "gwpi")
#: step size: constant k (eq. 3.7, 3.22) or the minimiser of the linearised residual
#: |e + k J dq|^2 along the direction (useful for the Jacobian transpose).
STEP_RULES = ("constant", "optimal")

_METHOD_DEFAULT_DAMPING = {"dls": "adaptive", "newton": "adaptive"}
_USES_DAMPING = ("jpi", "dls", "halley", "newton")


def _static(default):
    return field(default=default, metadata=dict(static=True))


@dataclass(frozen=True)
class SolverConfig:
    """Everything that defines one IK solver run (see module docstring).

    Static choices
    --------------
    method: one of :data:`METHODS` (default ``"dls"``).
    damping: one of :data:`DAMPINGS`, or None for the method's default (``"adaptive"`` for
        dls and newton, ``"none"`` otherwise). Only jpi/dls/halley/newton use damping.
    joint_limits: one of :data:`JOINT_LIMITS` (default ``"vjm_trig"``).
    require_in_range: whether success also needs every limited joint in range. None: True
        except for ``joint_limits="none"``; ``False`` with ``"gpm"`` is the thesis's GPM*
        (stop as soon as the pose is reached), ``True`` is GPM (keep iterating until the joints
        are also in range).
    projector: null-space projector, :data:`PROJECTORS`.
    weighting: :data:`WEIGHTINGS`; ``"gwpi"`` weights joints by the gradient of
        ``weight_cost`` (default Zghal's cost, eq. 3.37).
    step_rule: :data:`STEP_RULES`.
    metric: residual key understood by ``jaxik.metrics.get`` or a metric object.
    criterion: ``"thesis"`` (6.1.10, per coordinate / per axis) or ``"geodesic"``.
    ee: end-effector index.
    lbfgs_memory: memory size of ``optax.lbfgs``.
    reject_divergent: reject steps that increase the residual (see :attr:`accepts_steps`).

    Array hyperparameters
    ---------------------
    max_iters (MNI, 6.1.9), step_size (k, eq. 3.7), damping_factor (lambda or lambda_0),
    damping_gain (G, 3.2.1.1), damping_min / damping_max (bounds of the adaptive factor),
    manip_threshold (mu_0 of eq. 3.29), pos_tol (m), rot_tol (rad), stiffness (K of the
    Jacobian transpose, scalar or one weight per residual row), max_step (largest joint change
    per iteration, inf = none), gpm_gain (gain of the implicit mid-range objective of
    ``joint_limits="gpm"``), learning_rate (Adam), sdls_gamma_max (SDLS clamp), objectives
    (tuple of :mod:`jaxik.solvers.redundancy` objectives), weight_cost (GWPI cost).
    """

    # ---- arrays (pytree leaves)
    max_iters: Any = 60
    step_size: Any = 1.0
    damping_factor: Any = 0.4
    damping_gain: Any = 2.0
    damping_min: Any = 1e-12
    damping_max: Any = 1e6
    manip_threshold: Any = 1e-3
    pos_tol: Any = 0.01
    rot_tol: Any = math.radians(1.0)
    stiffness: Any = 1.0
    max_step: Any = math.inf
    gpm_gain: Any = 1.0
    learning_rate: Any = 0.05
    sdls_gamma_max: Any = math.pi / 4
    objectives: tuple = ()
    weight_cost: Any = None
    # ---- static choices
    method: str = _static("dls")
    damping: Any = _static(None)
    joint_limits: str = _static("vjm_trig")
    require_in_range: Any = _static(None)
    projector: str = _static("pinv")
    weighting: str = _static("none")
    step_rule: str = _static("constant")
    metric: Any = _static("DiCaCo+AxInPr(ijk)")
    criterion: str = _static("thesis")
    ee: int = _static(0)
    lbfgs_memory: int = _static(10)
    reject_divergent: Any = _static(None)

    def __post_init__(self):
        # normalise the static choices only (this also runs when jax rebuilds the pytree
        # with tracers or placeholders as leaves, so array fields are never touched here)
        s = object.__setattr__
        s(self, "method", _norm(self.method, _METHOD_ALIASES, METHODS, "method"))
        if self.damping is not None:
            s(self, "damping", _norm(self.damping, _DAMPING_ALIASES, DAMPINGS, "damping"))
        s(self, "joint_limits", _norm(self.joint_limits, _JL_ALIASES, JOINT_LIMITS,
                                      "joint_limits"))
        s(self, "projector", _norm(self.projector, _PROJ_ALIASES, PROJECTORS, "projector"))
        s(self, "weighting", _norm(self.weighting, {"gwp": "gwpi"}, WEIGHTINGS, "weighting"))
        s(self, "step_rule", _norm(self.step_rule, {}, STEP_RULES, "step_rule"))
        s(self, "criterion", _norm(self.criterion, {"strict": "geodesic"}, ("thesis", "geodesic"),
                                   "criterion"))
        if isinstance(self.objectives, list):
            s(self, "objectives", tuple(self.objectives))

    # ------------------------------------------------------------------ derived
    @property
    def effective_damping(self) -> str:
        if self.damping is not None:
            return self.damping
        return _METHOD_DEFAULT_DAMPING.get(self.method, "none")

    @property
    def in_range_required(self) -> bool:
        if self.require_in_range is not None:
            return bool(self.require_in_range)
        return self.joint_limits != "none" or self.weighting == "gwpi"

    @property
    def joint_map(self) -> str:
        return {"vjm_linear": "linear", "vjm_trig": "trig"}.get(self.joint_limits, "identity")

    @property
    def accepts_steps(self) -> bool:
        """Whether a step that increases the residual is rejected (the state reverts and, with
        adaptive damping, lambda is multiplied by G). None: only for Newton's method. DLS-ADF
        without rejection (the default) divides/multiplies lambda by G after a
        converging/diverging step and always moves (3.2.1.1); with rejection it is MAGIKS's
        variant, a monotone Levenberg-Marquardt scheme, which on PA10 with VJM(TM) gets
        caught in local minima far more often (72% vs 91% success, measured)."""
        if self.reject_divergent is None:
            return self.method == "newton"
        return bool(self.reject_divergent)

    @property
    def all_objectives(self) -> tuple:
        objs = tuple(self.objectives)
        if self.joint_limits == "gpm":
            from .redundancy import JointMidrange

            objs = (JointMidrange(gain=self.gpm_gain),) + objs
        return objs

    @property
    def gwpi_cost(self):
        if self.weight_cost is not None:
            return self.weight_cost
        from .redundancy import ZghalCost

        return ZghalCost()

    def replace(self, **changes) -> "SolverConfig":
        """A copy with fields replaced (thesis-style strings accepted for the choices)."""
        return dataclasses.replace(self, **changes)

    @property
    def name(self) -> str:
        """A thesis-style key describing this configuration."""
        alg = {"jt": "JT", "ji": "JI", "jpi": "JPI", "sdls": "SDLS", "lbfgs": "LBFGS",
               "adam": "ADAM"}.get(self.method)
        if alg is None:
            d = {"none": "", "constant": "(CDF)", "adaptive": "(ADF)",
                 "manipulability": "(MAF)"}[self.effective_damping]
            alg = {"dls": "DLS", "halley": "HALLEY", "newton": "NEWTON"}[self.method] + d
        jl = {"none": "NM", "gpm": "GPM" if self.in_range_required else "GPM*",
              "vjm_linear": "VJM(LM)", "vjm_trig": "VJM(TM)", "clamp": "CLAMP"}[self.joint_limits]
        parts = [alg, jl]
        if self.weighting == "gwpi":
            parts.append("GWPI")
        if self.projector == "dls":
            parts.append("CHIAVERINI")
        metric = self.metric if isinstance(self.metric, str) else getattr(
            self.metric, "name", type(self.metric).__name__)
        parts.append(str(metric))
        try:
            parts.append(f"MNI{int(self.max_iters)}")
        except Exception:  # traced
            pass
        return "-".join(parts)

    # ------------------------------------------------------------------ validation
    def validate(self, chain, metric_size: int) -> None:
        """Raise ValueError for combinations that cannot run on ``chain``."""
        n = chain.dof
        if self.method == "ji" and metric_size != n:
            raise ValueError(
                f"config: the Jacobian inverse (JI, eq. 3.9) needs a square error Jacobian, but "
                f"the metric {self.metric!r} has {metric_size} rows and chain {chain.name!r} "
                f"has {n} joints; use JPI or DLS")
        if self.damping is not None and self.method not in _USES_DAMPING \
                and self.damping != "none":
            raise ValueError(f"config: damping={self.damping!r} does not apply to method "
                             f"{self.method!r} (only {_USES_DAMPING})")
        if self.method in OPTIMIZATION_METHODS:
            if self.joint_limits == "gpm" or self.weighting == "gwpi":
                raise ValueError(
                    f"config: {self.joint_limits.upper()}/{self.weighting.upper()} needs a "
                    f"Jacobian-based update rule; the optimisation-based method "
                    f"{self.method!r} takes objectives as weighted penalty terms instead")
            if self.projector == "dls":
                raise ValueError("config: the Chiaverini projector needs a Jacobian-based rule")
        if self.method == "newton" and self.damping == "manipulability":
            raise ValueError("config: Newton's method supports damping none/constant/adaptive")
        if self.weighting == "gwpi" and self.method not in ("jpi", "dls"):
            raise ValueError("config: the gradient-weighted pseudo-inverse (3.3.2) applies to "
                             "JPI and DLS only")
        if self.ee < 0 or self.ee >= chain.n_ee:
            raise ValueError(f"config: end-effector index {self.ee} out of range for chain "
                             f"{chain.name!r} with {chain.n_ee} end-effector(s)")
        try:
            mni = int(self.max_iters)
        except Exception:
            mni = None
        if mni is not None and mni < 0:
            raise ValueError(f"config: max_iters must be >= 0, got {mni}")

    def cast(self, dtype) -> "SolverConfig":
        """All array leaves as jax arrays of ``dtype`` (``max_iters`` as int32), so that
        repeated calls with new values hit the same compiled code."""
        def conv(x):
            if x is None:
                return None
            a = jnp.asarray(x)
            if jnp.issubdtype(a.dtype, jnp.floating) or jnp.issubdtype(a.dtype, jnp.integer) \
                    or a.dtype == jnp.bool_:
                return a.astype(dtype)
            return a
        rest = jax.tree_util.tree_map(conv, dataclasses.replace(self, max_iters=0))
        return dataclasses.replace(rest, max_iters=jnp.asarray(self.max_iters, jnp.int32))


_DATA = [f.name for f in dataclasses.fields(SolverConfig) if not f.metadata.get("static")]
_META = [f.name for f in dataclasses.fields(SolverConfig) if f.metadata.get("static")]
jax.tree_util.register_dataclass(SolverConfig, data_fields=_DATA, meta_fields=_META)


# ---------------------------------------------------------------------- names
_METHOD_ALIASES = {"jacobian_transpose": "jt", "transpose": "jt", "gradient_descent": "jt",
                   "jacobian_inverse": "ji", "inverse": "ji", "pinv": "jpi",
                   "pseudo_inverse": "jpi", "pseudoinverse": "jpi",
                   "damped_least_squares": "dls", "levenberg_marquardt": "dls",
                   "selectively_damped_least_squares": "sdls", "hessian": "newton",
                   "hessian_newton": "newton", "l-bfgs": "lbfgs", "l_bfgs": "lbfgs"}
_DAMPING_ALIASES = {"cdf": "constant", "adf": "adaptive", "maf": "manipulability",
                    "madf": "manipulability", "manip": "manipulability"}
_JL_ALIASES = {"nm": "none", "no": "none", "off": "none", "vjm(lm)": "vjm_linear",
               "vjm(tm)": "vjm_trig", "vjm-lm": "vjm_linear", "vjm-tm": "vjm_trig",
               "linear": "vjm_linear", "trig": "vjm_trig", "trigonometric": "vjm_trig",
               "vjm": "vjm_trig", "gpm*": "gpm", "clip": "clamp"}
_PROJ_ALIASES = {"chiaverini": "dls", "liegeois": "pinv", "pseudo_inverse": "pinv"}


def _norm(value, aliases, allowed, what):
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a string, got {value!r}")
    v = value.strip().lower()
    v = aliases.get(v, v)
    if v not in allowed:
        raise ValueError(f"{what} must be one of {list(allowed)} (or a thesis alias), got "
                         f"{value!r}")
    return v


def _split_key(key: str) -> list[str]:
    """Split a thesis key on '-' outside parentheses."""
    out, depth, cur = [], 0, ""
    for ch in key:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        if ch == "-" and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [t.strip() for t in out if t.strip()]


_ALG = re.compile(r"(?i)^(JT|JI|JPI|DLS|SDLS|HALLEY|NEWTON|HBN|LBFGS|ADAM)(?:\((CDF|ADF|MAF|MADF)\))?$")
_NUM = r"([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)"


def parse_config(key: str | None = None, **overrides) -> SolverConfig:
    """Build a :class:`SolverConfig` from a thesis-style key plus keyword overrides.

    The key is a '-'-separated list of tokens (order free, case-insensitive):

    * algorithm: ``JT``, ``JI``, ``JPI``, ``DLS`` / ``DLS(CDF)`` (constant damping),
      ``DLS(ADF)``, ``DLS(MAF)`` (eq. 3.29), ``SDLS``, ``HALLEY`` (optionally with a damping
      suffix), ``NEWTON``, ``LBFGS``, ``ADAM``;
    * joint limits: ``NM`` (none), ``GPM``, ``GPM*``, ``VJM(LM)``, ``VJM(TM)``, ``CLAMP``,
      ``GWPI`` (weighted pseudo-inverse), ``CHIAVERINI`` (DLS null-space projector);
    * ``MNI60`` (maximum iterations), ``DF0.4`` (initial/constant damping factor), ``G2``
      (damping gain), ``K0.5`` (step size), ``STRICT`` (geodesic 1e-6 m / 1e-6 rad), ``THESIS``;
    * anything else is the metric key; an orientation key alone (``AxInPr(ijk)``) means
      ``DiCaCo+AxInPr(ijk)``, as in the thesis's test keys where DiCaCo is the position metric.
    """
    kw: dict[str, Any] = {}
    if key:
        if not isinstance(key, str):
            raise ValueError(f"config key must be a string, got {key!r}")
        for tok in _split_key(key):
            t = tok.upper()
            m = _ALG.match(tok)
            if m:
                alg = m.group(1).lower()
                alg = "newton" if alg == "hbn" else alg
                kw["method"] = alg
                suf = (m.group(2) or "").lower()
                if alg == "dls":
                    kw["damping"] = _DAMPING_ALIASES.get(suf, "constant")
                elif suf:
                    kw["damping"] = _DAMPING_ALIASES[suf]
                continue
            if t in ("GPM", "GPM*"):
                kw["joint_limits"] = "gpm"
                kw["require_in_range"] = t == "GPM"
                continue
            if t in ("VJM(LM)", "VJM(TM)", "NM", "CLAMP", "NONE"):
                kw["joint_limits"] = _JL_ALIASES.get(t.lower(), t.lower())
                continue
            if t in ("GWPI", "GWPI(DLS)"):
                kw["weighting"] = "gwpi"
                continue
            if t in ("CHIAVERINI", "CHI"):
                kw["projector"] = "dls"
                continue
            if t == "STRICT":
                kw.update(criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6)
                continue
            if t == "THESIS":
                kw.update(criterion="thesis", pos_tol=0.01, rot_tol=math.radians(1.0))
                continue
            mm = re.fullmatch(r"(?i)MNI(\d+)", tok)
            if mm:
                kw["max_iters"] = int(mm.group(1))
                continue
            mm = re.fullmatch(r"(?i)(DF|IDF|G|DFG|K)" + _NUM, tok)
            if mm:
                name = {"DF": "damping_factor", "IDF": "damping_factor", "G": "damping_gain",
                        "DFG": "damping_gain", "K": "step_size"}[mm.group(1).upper()]
                kw[name] = float(mm.group(2))
                continue
            kw["metric"] = _metric_key(tok)
    kw.update(overrides)
    if "metric" in kw and isinstance(kw["metric"], str):
        kw["metric"] = _metric_key(kw["metric"])
    if isinstance(kw.get("joint_limits"), str) and kw["joint_limits"].strip().upper() == "GPM*":
        kw.setdefault("require_in_range", False)
    return SolverConfig(**kw)


def _metric_key(tok: str) -> str:
    t = tok.strip()
    low = t.lower()
    if "+" in t or low.startswith(("dicaco", "eucdis", "eudi", "pos")):
        return t
    return "DiCaCo+" + t


def make_config(config=None, **overrides) -> SolverConfig:
    """Normalise what a user passes as ``config``: None (defaults), a key string, or a
    :class:`SolverConfig`; keyword overrides are applied on top."""
    if config is None:
        return parse_config(None, **overrides)
    if isinstance(config, str):
        return parse_config(config, **overrides)
    if isinstance(config, SolverConfig):
        if not overrides:
            return config
        if isinstance(overrides.get("metric"), str):
            overrides["metric"] = _metric_key(overrides["metric"])
        return dataclasses.replace(config, **overrides)
    raise ValueError(f"config must be None, a thesis key string or a SolverConfig, got "
                     f"{type(config).__name__}")
