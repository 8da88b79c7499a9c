"""Configuration of the kinematic-control laws (thesis 3.4).

:class:`ControlConfig` is a pytree: the choices that decide which computation runs (metric,
inverse, joint map, redundancy objective) are static fields; gains, damping and tolerances are
array leaves, so changing them never recompiles. The thesis's abbreviations are accepted:
``inverse="JPI"`` (pseudo-inverse), ``"DLS"`` (constant damping, 3.2.1), ``"DLS(ADF)"``
(adaptive damping: halved after an accepted step, doubled after a rejected one, as in the
thesis's MAGIKS package); ``joint_map="VJM(TM)"`` (trigonometric virtual joints, eq. 3.50, the
continuous map suited to trajectories) or ``"none"``; ``objective="GPM(Zghal)"`` /
``"zghal"`` (eq. 3.37) or ``"midrange"`` (eq. 3.36) projected on the null space (eq. 3.52).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Optional

import jax

from ..metrics import get as get_metric

__all__ = ["ControlConfig", "INVERSES", "JOINT_MAPS", "OBJECTIVES"]

INVERSES = ("pinv", "dls", "dls_adf")
JOINT_MAPS = ("identity", "trig")
OBJECTIVES = (None, "zghal", "midrange")

_INV_ALIASES = {"jpi": "pinv", "pinv": "pinv", "pseudo-inverse": "pinv", "pseudoinverse": "pinv",
                "dls": "dls", "dls(cdf)": "dls", "dls-cdf": "dls", "dls_cdf": "dls",
                "dls(adf)": "dls_adf", "dls-adf": "dls_adf", "dls_adf": "dls_adf",
                "adf": "dls_adf"}
_MAP_ALIASES = {"none": "identity", "identity": "identity", "vjm(tm)": "trig", "vjm-tm": "trig",
                "vjm_tm": "trig", "trig": "trig", "trigonometric": "trig"}
_OBJ_ALIASES = {"none": None, "gpm(zghal)": "zghal", "zghal": "zghal", "gpm-zghal": "zghal",
                "gpm(midrange)": "midrange", "midrange": "midrange", "mid-range": "midrange",
                "gpm(mr)": "midrange", "liegeois": "midrange"}


def _pick(value, table, name):
    if value is None and None in table.values():
        return None
    if not isinstance(value, str) or value.strip().lower() not in table:
        raise ValueError(f"{name} must be one of {sorted(k for k in table)}, got {value!r}")
    return table[value.strip().lower()]


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    """Kinematic-control settings.

    * ``metric``: pose-metric key (``jaxik.metrics.names()``), default ``"DiCaCo+AxInPr(ijk)"``
      (the thesis's TGS experiments);
    * ``inverse``: ``"JPI"`` / ``"DLS"`` / ``"DLS(ADF)"``; ``damping`` (lambda, for DLS the
      constant value, for DLS(ADF) the start value, kept in ``[damping_min, damping_max]``);
    * ``joint_map``: ``"VJM(TM)"`` or ``"none"``; ``objective``: ``None``, ``"zghal"``,
      ``"midrange"`` with ``objective_gain`` (joint-space speed per unit gradient, 1/s);
    * ``gain``: ``k`` of eq. 3.54/3.55 in 1/s; ``None`` means ``1/dt`` (``kappa = k dt = 1``:
      one full resolved-rate step per sample, i.e. one IK iteration per sample);
    * ``Kp``, ``Kd``: second-order gains of eq. 3.66 (1/s^2, 1/s); ``Kd=None`` is critical
      damping ``2 sqrt(Kp)``;
    * ``feedforward``: weight of the ``J_t ydot`` term of eq. 3.59 (and of the target terms
      of 3.68): 1 (``True``) uses it, 0 (``False``) drops it; an array, so switching does not
      recompile;
    * ``pos_tol`` (m), ``rot_tol`` (rad): the per-sample success criterion (distance and
      rotation angle), default the thesis's 10 mm / 1 degree.
    """

    metric: str = "DiCaCo+AxInPr(ijk)"
    inverse: str = "JPI"
    joint_map: str = "none"
    objective: Optional[str] = None
    feedforward: Any = 1.0
    gain: Any = None
    damping: Any = 0.01
    damping_min: Any = 1e-6
    damping_max: Any = 1.0
    objective_gain: Any = 0.1
    Kp: Any = 100.0
    Kd: Any = None
    pos_tol: Any = 0.01
    rot_tol: Any = math.radians(1.0)

    def __post_init__(self):
        object.__setattr__(self, "inverse", _pick(self.inverse, _INV_ALIASES, "inverse"))
        object.__setattr__(self, "joint_map", _pick(self.joint_map, _MAP_ALIASES, "joint_map"))
        obj = self.objective
        if obj is not None:
            obj = _pick(obj, {k: v for k, v in _OBJ_ALIASES.items() if v}, "objective")
        object.__setattr__(self, "objective", obj)
        if not isinstance(self.metric, str):
            raise ValueError(f"metric must be a metric key string, got {self.metric!r}")
        get_metric(self.metric)  # raises ValueError for unknown keys
        if isinstance(self.feedforward, bool):
            object.__setattr__(self, "feedforward", float(self.feedforward))
        for name in ("damping", "damping_min", "damping_max", "objective_gain", "Kp",
                     "pos_tol", "rot_tol"):
            v = getattr(self, name)
            if isinstance(v, (int, float)) and not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        for name in ("gain", "Kd"):
            v = getattr(self, name)
            if isinstance(v, (int, float)) and not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be finite and > 0 (or None), got {v!r}")

    def replace(self, **kw) -> "ControlConfig":
        return dataclasses.replace(self, **kw)


jax.tree_util.register_dataclass(
    ControlConfig,
    data_fields=["feedforward", "gain", "damping", "damping_min", "damping_max", "objective_gain", "Kp", "Kd",
                 "pos_tol", "rot_tol"],
    meta_fields=["metric", "inverse", "joint_map", "objective"])
