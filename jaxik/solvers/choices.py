"""The static choices of a solver configuration: the allowed values, their descriptive and
thesis aliases, and each method's defaults (used by :mod:`jaxik.solvers.config` and
:mod:`jaxik.solvers.tokens`)."""

from __future__ import annotations

__all__ = [
    "METHODS",
    "DAMPINGS",
    "JOINT_LIMITS",
    "PROJECTORS",
    "WEIGHTINGS",
    "STEP_RULES",
    "CRITERIA",
    "JACOBIANS",
    "CLOSED_FORM_METRIC",
    "JACOBIAN_METHODS",
    "OPTIMIZATION_METHODS",
    "USES_DAMPING",
    "default_damping",
    "default_reject_divergent",
    "default_in_range",
    "normalize_choice",
    "METHOD_ALIASES",
    "DAMPING_ALIASES",
    "JOINT_LIMIT_ALIASES",
    "PROJECTOR_ALIASES",
    "WEIGHTING_ALIASES",
    "CRITERION_ALIASES",
]

#: update rules: Jacobian transpose (eq. 2.8), inverse (3.9), pseudo-inverse (3.22), damped
#: least squares (3.27-3.28), selectively damped least squares (Buss & Kim), Halley's method,
#: Newton's method on g = |e|^2 with the exact Hessian (2.0.8, eq. 3.3), optax L-BFGS / Adam.
METHODS = ("jt", "ji", "jpi", "dls", "sdls", "halley", "newton", "lbfgs", "adam")
JACOBIAN_METHODS = ("jt", "ji", "jpi", "dls", "sdls", "halley")
OPTIMIZATION_METHODS = ("newton", "lbfgs", "adam")
#: damping of the least-squares inverse: none (pseudo-inverse), constant (DLS-CDF, eq. 3.27),
#: adaptive (DLS-ADF, 3.2.1.1: divide/multiply by a gain on convergence/divergence),
#: manipulability (eq. 3.29).
DAMPINGS = ("none", "constant", "adaptive", "manipulability")
#: the methods whose inverse takes a damping factor
USES_DAMPING = ("jpi", "dls", "halley", "newton")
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
#: success criterion: per coordinate / per axis (thesis 6.1.10) or distance / rotation angle
CRITERIA = ("thesis", "geodesic")
#: how the error Jacobian is computed: forward-mode autodiff of the metric along the pose
#: derivatives (any metric), or the closed form of :mod:`jaxik.solvers.lm` for the
#: rotation-vector pose residual :data:`CLOSED_FORM_METRIC` (the same Jacobian, cheaper)
JACOBIANS = ("autodiff", "closed_form")
#: the metric key the closed-form Jacobian is written for (``ReOrVe(IDTY)`` with position)
CLOSED_FORM_METRIC = "DiCaCo+ReOrVe(IDTY)"

_METHOD_DEFAULT_DAMPING = {"dls": "adaptive", "newton": "adaptive"}

METHOD_ALIASES = {"jacobian_transpose": "jt", "transpose": "jt", "gradient_descent": "jt",
                  "jacobian_inverse": "ji", "inverse": "ji", "pinv": "jpi",
                  "pseudo_inverse": "jpi", "pseudoinverse": "jpi",
                  "damped_least_squares": "dls", "levenberg_marquardt": "dls",
                  "selectively_damped_least_squares": "sdls", "hessian": "newton",
                  "hessian_newton": "newton", "hbn": "newton", "l-bfgs": "lbfgs",
                  "l_bfgs": "lbfgs"}
DAMPING_ALIASES = {"cdf": "constant", "adf": "adaptive", "maf": "manipulability",
                   "madf": "manipulability", "manip": "manipulability"}
JOINT_LIMIT_ALIASES = {"nm": "none", "no": "none", "off": "none", "vjm(lm)": "vjm_linear",
                       "vjm(tm)": "vjm_trig", "vjm-lm": "vjm_linear", "vjm-tm": "vjm_trig",
                       "linear": "vjm_linear", "trig": "vjm_trig", "trigonometric": "vjm_trig",
                       "vjm": "vjm_trig", "gpm*": "gpm", "clip": "clamp"}
PROJECTOR_ALIASES = {"chiaverini": "dls", "liegeois": "pinv", "pseudo_inverse": "pinv"}
WEIGHTING_ALIASES = {"gwp": "gwpi"}
CRITERION_ALIASES = {"strict": "geodesic"}


def default_damping(method: str) -> str:
    """The damping a method uses when none is named: adaptive for ``dls`` and ``newton``
    (DLS-ADF, 3.2.1.1), ``"none"`` otherwise."""
    return _METHOD_DEFAULT_DAMPING.get(method, "none")


def default_reject_divergent(method: str) -> bool:
    """Whether a residual-increasing step is rejected by default: only for Newton's method."""
    return method == "newton"


def default_in_range(joint_limits: str, weighting: str) -> bool:
    """Whether success needs the joints in range by default: with any joint-limit handling
    and with the gradient-weighted pseudo-inverse."""
    return joint_limits != "none" or weighting == "gwpi"


def normalize_choice(value, aliases: dict, allowed: tuple, what: str) -> str:
    """``value`` (case-insensitive, descriptive or thesis alias) as one of ``allowed``;
    ``ValueError`` naming ``what`` otherwise."""
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a string, got {value!r}")
    v = value.strip().lower()
    v = aliases.get(v, v)
    if v not in allowed:
        raise ValueError(f"{what} must be one of {list(allowed)} (or a thesis alias), got "
                         f"{value!r}")
    return v
