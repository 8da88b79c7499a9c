"""Solver configuration: static algorithm choices plus array hyperparameters.

:class:`SolverConfig` is a pytree. Its *static* fields (method, damping mode, joint-limit
handling, criterion ...) decide which computation is traced and are part of the jit cache key;
its *data* fields (maximum number of iterations, step size, damping factor and gain,
tolerances, objective gains, and the metric, itself a pytree whose arrays such as the weights
of :class:`jaxik.metrics.Weighted` are leaves) never recompile when their values change.

Configs are built as typed objects (``SolverConfig(method="dls", damping="adaptive",
joint_limits="vjm_trig")``) or from the thesis's test keys with :func:`parse_config`, e.g.
``parse_config("DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60")`` (the key language is
:mod:`jaxik.solvers.tokens`); :meth:`SolverConfig.to_key` gives a config's canonical key back,
and a typed config and its key build the same solver.

Numeric hyperparameters are checked when the config is built (:mod:`jaxik.solvers.validation`)
if they are concrete; under a caller's ``jit`` (traced values) nothing is checked.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from . import tokens as _tokens
from .choices import (CLOSED_FORM_METRIC, CRITERIA, CRITERION_ALIASES, DAMPING_ALIASES, DAMPINGS,
                      JACOBIAN_METHODS, JACOBIANS, JOINT_LIMIT_ALIASES, JOINT_LIMITS, METHOD_ALIASES,
                      METHODS, OPTIMIZATION_METHODS, PROJECTOR_ALIASES, PROJECTORS, STEP_RULES,
                      USES_DAMPING, WEIGHTING_ALIASES, WEIGHTINGS, default_damping,
                      default_in_range, default_reject_divergent, normalize_choice)
from .metric_field import metric_value as _metric_value
from .redundancy import JointMidrange, ZghalCost
from . import casting as _casting
from . import validation as _validation
from .validation import check_hyperparameters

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

_DEFAULT_METRIC = "DiCaCo+AxInPr(ijk)"


def _static(default):
    return field(default=default, metadata=dict(static=True))


@dataclass(frozen=True)
class SolverConfig:
    """Everything that defines one IK solver run (see module docstring).

    Static choices
    --------------
    method: one of :data:`METHODS` (default ``"dls"``).
    damping: one of :data:`DAMPINGS`, or None for the method's default (``"adaptive"`` for
        dls and newton, ``"none"`` otherwise); the method's default given by name is stored as
        None, so ``SolverConfig(method="dls")``, ``damping="adaptive"`` and the keys ``DLS`` and
        ``DLS(ADF)`` are one config. Only jpi/dls/halley/newton use damping.
    joint_limits: one of :data:`JOINT_LIMITS` (default ``"vjm_trig"``); ``"GPM*"`` is ``"gpm"``
        with ``require_in_range=False``.
    require_in_range: whether success also needs every limited joint in range. None: True
        except for ``joint_limits="none"`` without GWPI; ``False`` with ``"gpm"`` is the
        thesis's GPM* (stop as soon as the pose is reached), ``True`` is GPM (keep iterating
        until the joints are also in range). A value equal to the default is stored as None.
    projector: null-space projector, :data:`PROJECTORS`.
    weighting: :data:`WEIGHTINGS`; ``"gwpi"`` weights joints by the gradient of
        ``weight_cost`` (default Zghal's cost, eq. 3.37).
    step_rule: :data:`STEP_RULES`.
    criterion: ``"thesis"`` (6.1.10, per coordinate / per axis) or ``"geodesic"``.
    ee: end-effector index (the entry points ``jaxik.solve(..., ee=name)`` also take a name and
        look it up on the chain); a tuple of indices solves those tips at once (a whole-body
        task, :mod:`jaxik.solvers.frames`: targets ``(..., n_tips, 4, 4)``, the metric a
        :class:`~jaxik.metrics.MultiFrame` with one part per tip).
    com: the task also constrains the centre of mass (:func:`jaxik.center_of_mass`): the
        entry points take its target as ``com=`` (``solve(chain, T, com=[x, y, nan])``).
    lbfgs_memory: memory size of ``optax.lbfgs``.
    reject_divergent: reject steps that increase the residual (see :attr:`accepts_steps`).
    jacobian: how the error Jacobian is computed, :data:`JACOBIANS`: ``"autodiff"`` (any
        metric) or ``"closed_form"`` (the rotation-vector pose residual
        ``DiCaCo+ReOrVe(IDTY)`` only, :mod:`jaxik.solvers.lm`: the same Jacobian in one pass of
        the geometric Jacobian and a 3x3 product).
    active_set: with ``joint_limits="clamp"`` (JPI/DLS), hold the joints that sit at a limit
        and that the residual's gradient pushes further out (their Jacobian columns removed
        from the step), so the free joints take the whole correction.
    stall_exit: end a trial early when it stalls: ``stall_limit`` iterations in a row that
        do not cut the merit by the factor ``stall_ratio``, or (adaptive damping) the damping
        factor reaching ``damping_max``; the lane's status is then ``Status.STALLED``. The
        restart strategy's next trial starts sooner.

    Metric (a pytree child)
    -----------------------
    metric: a key understood by :func:`jaxik.metrics.get` or a metric object. A key is resolved
        when the config is built and ``cfg.metric`` is always the metric object; a key with no
        position part is the orientation part of a pose task (``"AxInPr(ijk)"`` means
        ``DiCaCo+AxInPr(ijk)``, here as in thesis keys, ``replace`` and overrides); pass a
        metric object (``jaxik.metrics.get("AxInPr(ijk)")``) for an orientation-only task.
        The metric's arrays (the weights of :class:`jaxik.metrics.Weighted`) are leaves of the
        config: new weights of the same shape never recompile.
    collision: None, or a :class:`jaxik.solvers.collision_task.CollisionTask` (the entry
        points build it from ``collision=``, ``world=``, ``margin=``): success then also needs
        the robot's spheres ``margin`` clear of themselves and the world, and the residual
        gains the constraint's hinge rows. Its arrays (sphere centres and radii, the world,
        the margin) are leaves: new values never recompile.

    Array hyperparameters
    ---------------------
    max_iters (MNI, 6.1.9, a whole number >= 0), step_size (k, eq. 3.7), damping_factor
    (lambda or lambda_0), damping_gain (G > 1, 3.2.1.1), damping_min / damping_max (bounds of
    the adaptive factor), manip_threshold (mu_0 of eq. 3.29), pos_tol (m), rot_tol (rad),
    stiffness (K of the Jacobian transpose, scalar or one weight per residual row), max_step
    (largest joint change per iteration, inf = none), gpm_gain (gain of the implicit mid-range
    objective of ``joint_limits="gpm"``), learning_rate (Adam), sdls_gamma_max (SDLS clamp),
    objectives (tuple of :mod:`jaxik.solvers.redundancy` objectives), weight_cost (GWPI cost),
    stall_ratio (in (0, 1]) and stall_limit (a whole number >= 1) of the stall exit.
    Concrete values out of range raise ``ValueError`` naming the field
    (:func:`jaxik.solvers.validation.check_hyperparameters`); traced values are not checked.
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
    stall_ratio: Any = 0.8
    stall_limit: Any = 3
    objectives: tuple = ()
    weight_cost: Any = None
    metric: Any = _DEFAULT_METRIC
    collision: Any = None
    # ---- static choices
    method: str = _static("dls")
    damping: Any = _static(None)
    joint_limits: str = _static("vjm_trig")
    require_in_range: Any = _static(None)
    projector: str = _static("pinv")
    weighting: str = _static("none")
    step_rule: str = _static("constant")
    criterion: str = _static("thesis")
    ee: Any = _static(0)
    com: bool = _static(False)
    lbfgs_memory: int = _static(10)
    reject_divergent: Any = _static(None)
    jacobian: str = _static("autodiff")
    active_set: bool = _static(False)
    stall_exit: bool = _static(False)

    def __post_init__(self):
        # this also runs when jax rebuilds the pytree with tracers or placeholders as
        # leaves: only static choices are normalised, and only concrete numbers are checked
        s = object.__setattr__
        method = normalize_choice(self.method, METHOD_ALIASES, METHODS, "method")
        s(self, "method", method)
        if self.damping is not None:
            d = normalize_choice(self.damping, DAMPING_ALIASES, DAMPINGS, "damping")
            s(self, "damping", None if d == default_damping(method) else d)
        gpm_star = isinstance(self.joint_limits, str) and \
            self.joint_limits.strip().upper() == "GPM*"
        s(self, "joint_limits", normalize_choice(self.joint_limits, JOINT_LIMIT_ALIASES,
                                                 JOINT_LIMITS, "joint_limits"))
        s(self, "projector", normalize_choice(self.projector, PROJECTOR_ALIASES, PROJECTORS,
                                              "projector"))
        s(self, "weighting", normalize_choice(self.weighting, WEIGHTING_ALIASES, WEIGHTINGS,
                                              "weighting"))
        s(self, "step_rule", normalize_choice(self.step_rule, {}, STEP_RULES, "step_rule"))
        s(self, "jacobian", normalize_choice(self.jacobian, {"closed": "closed_form"},
                                             JACOBIANS, "jacobian"))
        for name in ("active_set", "stall_exit"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"config: {name} must be True or False, got {v!r}")
            s(self, name, bool(v))
        s(self, "criterion", normalize_choice(self.criterion, CRITERION_ALIASES, CRITERIA,
                                              "criterion"))
        rir = self.require_in_range
        if rir is None and gpm_star:
            rir = False
        if rir is not None:
            rir = bool(rir)
            if rir == default_in_range(self.joint_limits, self.weighting):
                rir = None
        s(self, "require_in_range", rir)
        rd = self.reject_divergent
        if rd is not None:
            rd = bool(rd)
            if rd == default_reject_divergent(method):
                rd = None
        s(self, "reject_divergent", rd)
        if isinstance(self.objectives, list):
            s(self, "objectives", tuple(self.objectives))
        s(self, "metric", _metric_value(self.metric))
        if isinstance(self.ee, str):
            raise ValueError(f"config: ee must be an end-effector index >= 0, got {self.ee!r}; "
                             f"a config does not know the chain: pass the name to the solver "
                             f"(jaxik.solve(chain, T, ee={self.ee!r}), solve_batch, "
                             f"control.track), which looks it up on the chain as jaxik.fk does")
        s(self, "ee", _validation.normalize_ee(self.ee))
        if not isinstance(self.com, (bool, np.bool_)):
            raise ValueError(f"config: com must be True or False, got {self.com!r}")
        s(self, "com", bool(self.com))
        if not _validation.CASTING[0]:  # a cast of a checked config needs no second check
            check_hyperparameters(self)

    # ------------------------------------------------------------------ derived
    @property
    def effective_damping(self) -> str:
        """The damping used: ``damping``, or the method's default when None."""
        if self.damping is not None:
            return self.damping
        return default_damping(self.method)

    @property
    def in_range_required(self) -> bool:
        if self.require_in_range is not None:
            return bool(self.require_in_range)
        return default_in_range(self.joint_limits, self.weighting)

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
            return default_reject_divergent(self.method)
        return bool(self.reject_divergent)

    @property
    def all_objectives(self) -> tuple:
        objs = tuple(self.objectives)
        if self.joint_limits == "gpm":
            objs = (JointMidrange(gain=self.gpm_gain),) + objs
        return objs

    @property
    def gwpi_cost(self):
        if self.weight_cost is not None:
            return self.weight_cost
        return ZghalCost()

    def replace(self, **changes) -> "SolverConfig":
        """A copy with fields replaced (thesis-style strings accepted for the choices, metric
        keys as in the constructor). Unknown field names raise ``ValueError``."""
        _check_names(changes)
        return dataclasses.replace(self, **changes)

    def to_key(self) -> str:
        """The canonical thesis key of this config (:func:`jaxik.solvers.tokens.render`):
        ``parse_config(cfg.to_key()) == cfg``. Raises ``ValueError`` naming a field that no
        token expresses (objectives, a metric object without a key, ...)."""
        return _tokens.render(self, strict=True)

    @property
    def name(self) -> str:
        """A thesis-style key describing this configuration: :meth:`to_key` where the config
        has one, otherwise the key of the fields tokens express (never raises)."""
        return _tokens.render(self, strict=False)

    # ------------------------------------------------------------------ validation
    def validate(self, chain, metric_size: int) -> None:
        """Raise ValueError for combinations that cannot run on ``chain``."""
        n = chain.dof
        if self.method == "ji" and metric_size != n:
            raise ValueError(
                f"config: the Jacobian inverse (JI, eq. 3.9) needs a square error Jacobian, but "
                f"the metric {self.metric!r} has {metric_size} rows and chain {chain.name!r} "
                f"has {n} joints; use JPI or DLS")
        if self.damping is not None and self.method not in USES_DAMPING \
                and self.damping != "none":
            raise ValueError(f"config: damping={self.damping!r} does not apply to method "
                             f"{self.method!r} (only {USES_DAMPING})")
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
        if self.jacobian == "closed_form" and not isinstance(self.ee, tuple) and \
                getattr(self.metric, "key", None) != CLOSED_FORM_METRIC:
            raise ValueError(f"config: jacobian='closed_form' is written for the metric "
                             f"{CLOSED_FORM_METRIC!r} only, got {self.metric!r}; use "
                             f"jacobian='autodiff'")
        if self.active_set and (self.joint_limits != "clamp" or
                                self.method not in ("jpi", "dls")):
            raise ValueError(f"config: active_set=True holds joints at their limits in the "
                             f"JPI/DLS step with joint_limits='clamp', got method="
                             f"{self.method!r}, joint_limits={self.joint_limits!r}")
        for ee in (self.ee if isinstance(self.ee, tuple) else (self.ee,)):
            if ee < 0 or ee >= chain.n_ee:
                raise ValueError(f"config: end-effector index {ee} out of range for chain "
                                 f"{chain.name!r} with {chain.n_ee} end-effector(s)")
        if isinstance(self.ee, tuple) or self.com:
            _validation.check_whole_body(self, chain)
        check_hyperparameters(self)

    def cast(self, dtype) -> "SolverConfig":
        """All array leaves as arrays of ``dtype`` (``max_iters`` as int32), the metric's
        floating-point leaves (weights) included, so that repeated calls with new values hit
        the same compiled code (:func:`jaxik.solvers.casting.cast_config`)."""
        return _casting.cast_config(self, dtype)


_FIELDS = [f.name for f in dataclasses.fields(SolverConfig)]
_DATA = [f.name for f in dataclasses.fields(SolverConfig) if not f.metadata.get("static")]
_META = [f.name for f in dataclasses.fields(SolverConfig) if f.metadata.get("static")]
jax.tree_util.register_dataclass(SolverConfig, data_fields=_DATA, meta_fields=_META)


def _check_names(kw: dict) -> None:
    for name in kw:
        if name not in _FIELDS:
            close = difflib.get_close_matches(name, _FIELDS, n=3, cutoff=0.5)
            hint = f"; did you mean {close}?" if close else ""
            raise ValueError(f"config: unknown field {name!r}{hint} (fields: {_FIELDS})")


def parse_config(key: str | None = None, **overrides) -> SolverConfig:
    """Build a :class:`SolverConfig` from a thesis-style key plus keyword overrides.

    The key is a '-'-separated list of tokens in any order (see :mod:`jaxik.solvers.tokens`
    for the table), e.g. ``"DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"``: algorithm (``DLS`` alone
    is ``DLS(ADF)``, the typed default; ``DLS(CDF)`` is constant damping), joint limits,
    ``GWPI``, ``CHIAVERINI``, the criterion (``THESIS``, ``STRICT``, ``GEODESIC``), numbers
    (``MNI60``, ``K0.5``, ``DF0.4``, ``G2``, ``PTOL0.005``, ``RTOL0.01``) and one metric key
    (with no position part it means ``DiCaCo+<key>``). Unknown tokens raise ``ValueError``
    listing the nearest valid ones; two tokens setting one field differently raise naming
    both. Keyword overrides replace what the key sets."""
    fields = {} if key is None or key == "" else _tokens.parse_key(key)
    _check_names(overrides)
    fields.update(overrides)
    return SolverConfig(**fields)


def make_config(config=None, **overrides) -> SolverConfig:
    """Normalise what a user passes as ``config``: None (defaults), a key string, or a
    :class:`SolverConfig`; keyword overrides are applied on top (metric keys follow the same
    rule everywhere, see :class:`SolverConfig`)."""
    if config is None or isinstance(config, str):
        return parse_config(config, **overrides)
    if isinstance(config, SolverConfig):
        return config.replace(**overrides) if overrides else config
    raise ValueError(f"config must be None, a thesis key string or a SolverConfig, got "
                     f"{type(config).__name__}")
