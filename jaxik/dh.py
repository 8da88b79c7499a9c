"""DH tables -> :class:`~jaxik.joints.JointSpec` rows (used by :meth:`jaxik.Chain.from_dh` and
the bundled robot files).

A table is a sequence of mappings (or a pandas DataFrame, whose empty cells are missing
values) with the keys of :data:`DH_KEYS`. Every row is checked before anything is built: an
unknown key, a value that is not a number, a NaN or infinite parameter, an inverted or
half-given limit range, limits on a fixed row or an unknown joint type is a ``ValueError`` that
names the row (its index and joint name), the key and the value.
"""

from __future__ import annotations

import numbers
from typing import Mapping

import numpy as np

from . import transforms as tf
from .joints import FIXED, KINDS, PRISMATIC, REVOLUTE, JointSpec, nearest_first

__all__ = ["DH_KEYS", "ANGLE_UNITS", "LENGTH_UNITS", "unit_scale", "scale_translation",
           "dh_joint_specs"]

#: The keys a DH row may have: the four parameters (required) and the optional ones.
DH_KEYS = ("theta", "alpha", "a", "d", "type", "lower", "upper", "name", "link", "limited")
_REQUIRED = ("theta", "alpha", "a", "d")

ANGLE_UNITS = {"deg": np.pi / 180.0, "degree": np.pi / 180.0, "degrees": np.pi / 180.0,
               "rad": 1.0, "radian": 1.0, "radians": 1.0}
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}
_CONVENTIONS = {"standard": "standard", "std": "standard", "dh": "standard",
                "classic": "standard", "classical": "standard",
                "modified": "modified", "craig": "modified", "mdh": "modified"}
_TYPE_ALIASES = {"revolute": REVOLUTE, "r": REVOLUTE, "continuous": REVOLUTE,
                 "prismatic": PRISMATIC, "p": PRISMATIC, "fixed": FIXED, "f": FIXED}
#: Cells that mean "no value" in printed tables (a limit so written is absent).
_PLACEHOLDERS = ("", "-", "\u2013", "\u2014", "none")


def unit_scale(table: Mapping[str, float], unit, what: str) -> float:
    """The factor of ``unit`` in ``table`` (``ValueError`` naming ``what`` otherwise)."""
    if not isinstance(unit, str) or unit.strip().lower() not in table:
        raise ValueError(f"{what} must be one of {nearest_first(unit, table)} (nearest first), "
                         f"got {unit!r}")
    return table[unit.strip().lower()]


def scale_translation(T, s: float, what: str) -> np.ndarray:
    """A float64 copy of the 4x4 ``T`` with its translation multiplied by ``s``."""
    try:
        A = np.array(T, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a 4x4 array of numbers, got {T!r}") from None
    if A.shape != (4, 4):
        raise ValueError(f"{what} must be 4x4, got shape {A.shape}")
    A[:3, 3] *= s
    return A


def _convention(convention) -> str:
    key = str(convention).strip().lower() if isinstance(convention, str) else None
    if key not in _CONVENTIONS:
        raise ValueError(f"convention must be 'standard' or 'modified' (or one of "
                         f"{nearest_first(convention, _CONVENTIONS)}), got {convention!r}")
    return _CONVENTIONS[key]


def _records(rows) -> list[dict]:
    if hasattr(rows, "to_dict") and hasattr(rows, "columns"):  # DataFrame: NaN cells missing
        rows = [{k: v for k, v in r.items()
                 if not (isinstance(v, numbers.Real) and not isinstance(v, bool) and np.isnan(v))}
                for r in rows.to_dict("records")]
    if isinstance(rows, (str, bytes, Mapping)) or not hasattr(rows, "__iter__"):
        raise ValueError(f"rows must be a sequence of mappings (one per joint) or a DataFrame, "
                         f"got {type(rows).__name__}")
    out = []
    for i, r in enumerate(rows):
        if not isinstance(r, Mapping):
            raise ValueError(f"DH row {i} must be a mapping with keys theta, alpha, a, d; got {r!r}")
        out.append(dict(r))
    if not out:
        raise ValueError("DH table (rows) must have at least one row")
    return out


def _number(v, where: str, key: str) -> float:
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{where}: {key} must be a number, got {v!r}")
    try:
        f = float(v.strip() if isinstance(v, str) else v)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key} must be a number, got {v!r}") from None
    if np.isnan(f):
        raise ValueError(f"{where}: {key} must not be NaN"
                         + (" (leave the limit out, or use -inf/inf, for an unlimited joint)"
                            if key in ("lower", "upper") else ""))
    return f


def _limit(v, where: str, key: str):
    """A limit cell: ``None`` when absent (missing, None or a placeholder), else a number."""
    if v is None or (isinstance(v, str) and v.strip().lower() in _PLACEHOLDERS):
        return None
    return _number(v, where, key)


def _flag(v, where: str, key: str) -> bool:
    if isinstance(v, (bool, np.bool_)) or (isinstance(v, numbers.Integral) and v in (0, 1)):
        return bool(v)
    raise ValueError(f"{where}: {key} must be true or false, got {v!r}")


def dh_joint_specs(rows, *, convention: str, angle_unit: str, length_unit: str,
                   prefix: str = "") -> list[JointSpec]:
    """Convert a DH table (see :meth:`jaxik.Chain.from_dh`) to a serial list of
    :class:`~jaxik.joints.JointSpec`; every malformed row is a ``ValueError`` naming it."""
    conv = _convention(convention)
    ka = unit_scale(ANGLE_UNITS, angle_unit, "angle_unit")
    kl = unit_scale(LENGTH_UNITS, length_unit, "length_unit")
    specs = []
    for i, r in enumerate(_records(rows)):
        raw_name = r.get("name")
        nm = f"joint{i + 1}" if raw_name is None or str(raw_name) == "" else str(raw_name)
        where = f"DH row {i} ({nm!r})"
        unknown = [k for k in r if k not in DH_KEYS]
        if unknown:
            k = unknown[0]
            raise ValueError(f"{where}: unknown key {k!r} (value {r[k]!r}); valid keys, nearest "
                             f"first: {nearest_first(k, DH_KEYS)}")
        missing = [k for k in _REQUIRED if k not in r]
        if missing:
            raise ValueError(f"{where} is missing {missing} (theta, alpha, a, d are required)")
        theta, alpha = (_number(r[k], where, k) * ka for k in ("theta", "alpha"))
        a, d = (_number(r[k], where, k) * kl for k in ("a", "d"))
        for k, v in zip(_REQUIRED, (theta, alpha, a, d)):
            if not np.isfinite(v):
                raise ValueError(f"{where}: {k} must be finite, got {r[k]!r}")
        t = r.get("type", REVOLUTE)
        if not isinstance(t, str) or t.strip().lower() not in _TYPE_ALIASES:
            raise ValueError(f"{where}: type must be revolute, prismatic or fixed (valid, nearest "
                             f"first: {nearest_first(t, _TYPE_ALIASES)}), got {t!r}")
        kind = _TYPE_ALIASES[t.strip().lower()]
        limited = _flag(r.get("limited", t.strip().lower() != "continuous"), where, "limited")
        lo, hi = _limit(r.get("lower"), where, "lower"), _limit(r.get("upper"), where, "upper")
        if kind == FIXED:
            if lo is not None or hi is not None:
                raise ValueError(f"{where}: a fixed row has no limits, got lower={r.get('lower')!r}"
                                 f", upper={r.get('upper')!r}")
            lo, hi = -np.inf, np.inf
        else:
            if (lo is None) != (hi is None):
                raise ValueError(f"{where}: give both lower and upper limits or neither (got "
                                 f"lower={r.get('lower')!r}, upper={r.get('upper')!r})")
            unit = ka if kind == REVOLUTE else kl
            lo = -np.inf if lo is None else lo * unit
            hi = np.inf if hi is None else hi * unit
            if lo > hi:
                raise ValueError(f"{where}: lower limit {r.get('lower')!r} is greater than upper "
                                 f"limit {r.get('upper')!r}")
            if lo == np.inf or hi == -np.inf:
                raise ValueError(f"{where}: limits [{r.get('lower')!r}, {r.get('upper')!r}] leave "
                                 f"no value")
        if conv == "standard":
            pre = np.eye(4)
            post = tf.rot_z(theta) @ tf.trans(0, 0, d) @ tf.trans(a, 0, 0) @ tf.rot_x(alpha)
        else:
            pre = tf.rot_x(alpha) @ tf.trans(a, 0, 0)
            post = tf.rot_z(theta) @ tf.trans(0, 0, d)
        link = r.get("link")
        link = f"link{i + 1}" if link is None or str(link) == "" else str(link)
        specs.append(JointSpec(name=prefix + nm, kind=kind, parent=i - 1, pre=pre, post=post,
                               lower=lo, upper=hi, limited=limited, link_name=prefix + link))
    return specs
