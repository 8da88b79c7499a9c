"""The thesis-key language of solver configurations, one token table used both ways.

A key is a ``-``-separated list of tokens, e.g. ``"DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"``
(thesis chapter 6 naming). Token order does not matter and solver tokens are case-insensitive.
Every token sets some fields of a :class:`~jaxik.solvers.SolverConfig`:

============================  ======================================================
``JT`` ``JI`` ``JPI`` ``SDLS``  method (``HBN`` = ``NEWTON``); ``JPI``, ``DLS``, ``HALLEY``,
``DLS`` ``HALLEY`` ``NEWTON``   ``NEWTON`` take a damping suffix ``(NONE)``, ``(CDF)``
``LBFGS`` ``ADAM``              (constant, eq. 3.27), ``(ADF)`` (adaptive, 3.2.1.1) or ``(MAF)``
                              (manipulability, eq. 3.29). Without a suffix a method uses its
                              default damping: ``DLS`` is ``DLS(ADF)``, as for
                              ``SolverConfig(method="dls")``.
``NM`` ``GPM`` ``GPM*``         joint limits: none, gradient projection (success needs the joints
``VJM(LM)`` ``VJM(TM)``         in range / GPM*: the pose alone), virtual joint-space mapping
``CLAMP``                       linear / trigonometric, clamping.
``GWPI``                        gradient-weighted pseudo-inverse (3.3.2).
``CHIAVERINI``                  the DLS null-space projector (eq. 3.41).
``THESIS``                      criterion ``"thesis"`` at 10 mm / 1 degree (6.1.10).
``STRICT``                      criterion ``"geodesic"`` at 1e-6 m / 1e-6 rad.
``GEODESIC``                    criterion ``"geodesic"`` (tolerances unchanged).
``MNI60``                       max_iters (a whole number).
``K0.5`` ``DF0.4`` ``G2``       step_size, damping_factor (alias ``IDF``), damping_gain (``DFG``).
``PTOL0.005`` ``RTOL0.01``      pos_tol (m), rot_tol (rad).
a metric key                  any key :func:`jaxik.metrics.get` accepts (``AxInPr(ijk)``,
                              ``DiCaCo+ReOrVe(CGR)``, ...).
============================  ======================================================

**Metric keys.** A metric key that names no position part is the orientation part of a pose
task: ``"AxInPr(ijk)"`` means ``DiCaCo+AxInPr(ijk)``, as in the thesis's test keys. This rule
holds wherever a metric is given as a string (keys, ``SolverConfig(metric=...)``,
``replace``, keyword overrides); an orientation-only task needs a metric *object*
(``jaxik.metrics.get("AxInPr(ijk)")``), which is used as given.

**Errors.** A token that is none of the above raises ``ValueError`` listing the nearest valid
tokens; two tokens that set the same field to different values (two algorithms, two joint-limit
modes, two metrics, ``STRICT`` with ``THESIS``, ``MNI`` twice with different values, ...) raise a
``ValueError`` naming both.

:func:`render` is the inverse: every config whose fields the tokens can express has a canonical
key with ``parse_key(render(cfg))`` giving back ``cfg``'s fields.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
from typing import Any, NamedTuple


from .. import metrics as _metrics
from .choices import USES_DAMPING, default_damping
from .validation import concrete

__all__ = ["Token", "TOKENS", "NUMERIC_TOKENS", "split_key", "parse_key", "render",
           "metric_from_text", "token_names"]


class Token(NamedTuple):
    """One fixed token: its canonical spelling, its family and the fields it sets."""
    text: str
    family: str
    fields: tuple  # ((field, value), ...)


_ALG_TEXT = {"jt": "JT", "ji": "JI", "jpi": "JPI", "dls": "DLS", "sdls": "SDLS",
             "halley": "HALLEY", "newton": "NEWTON", "lbfgs": "LBFGS", "adam": "ADAM"}
_SUFFIX = {"none": "(NONE)", "constant": "(CDF)", "adaptive": "(ADF)",
           "manipulability": "(MAF)"}
_THESIS_TOL = (0.01, math.radians(1.0))
_STRICT_TOL = (1e-6, 1e-6)


def _build():
    tokens, aliases = [], {}
    for method, base in _ALG_TEXT.items():
        # damping None = the method's default (normalised that way by SolverConfig)
        tokens.append(Token(base, "algorithm", (("method", method), ("damping", None))))
        if method in USES_DAMPING:
            for damping, suf in _SUFFIX.items():
                if method == "newton" and damping == "manipulability":
                    continue
                d = None if damping == default_damping(method) else damping
                tokens.append(Token(base + suf, "algorithm", (("method", method), ("damping", d))))
                if damping == "manipulability":
                    aliases[base + "(MADF)"] = base + suf
    for t in [t.text for t in tokens if t.text.startswith("NEWTON")]:
        aliases["HBN" + t[len("NEWTON"):]] = t
    for text, jl, rir in (("NM", "none", None), ("GPM", "gpm", None), ("GPM*", "gpm", False),
                          ("VJM(LM)", "vjm_linear", None), ("VJM(TM)", "vjm_trig", None),
                          ("CLAMP", "clamp", None)):
        tokens.append(Token(text, "joint limits", (("joint_limits", jl),
                                                   ("require_in_range", rir))))
    aliases["NONE"] = "NM"
    tokens.append(Token("GWPI", "weighting", (("weighting", "gwpi"),)))
    aliases["GWPI(DLS)"] = "GWPI"
    tokens.append(Token("CHIAVERINI", "projector", (("projector", "dls"),)))
    aliases["CHI"] = "CHIAVERINI"
    tokens.append(Token("THESIS", "criterion", (("criterion", "thesis"),
                                                ("pos_tol", _THESIS_TOL[0]),
                                                ("rot_tol", _THESIS_TOL[1]))))
    tokens.append(Token("STRICT", "criterion", (("criterion", "geodesic"),
                                                ("pos_tol", _STRICT_TOL[0]),
                                                ("rot_tol", _STRICT_TOL[1]))))
    tokens.append(Token("GEODESIC", "criterion", (("criterion", "geodesic"),)))
    return tuple(tokens), aliases


#: every fixed token (canonical spellings)
TOKENS, _ALIASES = _build()
_BY_TEXT = {t.text: t for t in TOKENS}
_BY_TEXT.update({a: _BY_TEXT[c] for a, c in _ALIASES.items()})
#: numeric tokens: prefix -> (field, example); ``IDF`` and ``DFG`` are aliases
NUMERIC_TOKENS = {"MNI": ("max_iters", "MNI60"), "K": ("step_size", "K0.5"),
                  "DF": ("damping_factor", "DF0.4"), "G": ("damping_gain", "G2"),
                  "PTOL": ("pos_tol", "PTOL0.005"), "RTOL": ("rot_tol", "RTOL0.01")}
_NUM_ALIASES = {"IDF": "DF", "DFG": "G"}
_NUMBER = r"(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_NUMERIC_RE = re.compile(r"(?i)^(MNI|K|DF|IDF|G|DFG|PTOL|RTOL)(" + _NUMBER + r"|inf|nan)$")
# canonical token per (method, damping) / (joint_limits, require_in_range): a method whose
# default damping is not "none" is written with its suffix (DLS(ADF), NEWTON(ADF))
_ALG_RENDER, _JL_RENDER = {}, {}
for _t in TOKENS:
    _f = dict(_t.fields)
    if _t.family == "algorithm":
        k = (_f["method"], _f["damping"])
        bare = _t.text == _ALG_TEXT[_f["method"]]
        if k not in _ALG_RENDER or (not bare and default_damping(_f["method"]) != "none"):
            _ALG_RENDER[k] = _t.text
    elif _t.family == "joint limits":
        _JL_RENDER[(_f["joint_limits"], _f["require_in_range"])] = _t.text


def token_names() -> list:
    """Every fixed token, the numeric token forms and every base metric key: the spellings
    suggested for an unknown token."""
    return ([t.text for t in TOKENS] + [ex for _, ex in NUMERIC_TOKENS.values()]
            + list(_metrics.names()))


def split_key(key: str) -> list:
    """Split a key on ``-`` outside parentheses; a ``-`` inside a number's exponent
    (``PTOL1e-06``) does not split."""
    out, depth, cur = [], 0, ""
    for i, ch in enumerate(key):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        exponent = (ch == "-" and 2 <= len(cur) and cur[-1] in "eE" and cur[-2] in "0123456789."
                    and i + 1 < len(key) and key[i + 1].isdigit())
        if ch == "-" and depth == 0 and not exponent:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [t.strip() for t in out if t.strip()]


@functools.lru_cache(maxsize=None)
def metric_from_text(text: str):
    """The metric of a metric key with the pose-task rule: a key with no position part gets
    ``DiCaCo`` in front (``"AxInPr(ijk)"`` -> ``DiCaCo+AxInPr(ijk)``). Raises ``ValueError``
    for unknown keys (from :func:`jaxik.metrics.get`)."""
    m = _metrics.get(text)
    parts = m.parts if isinstance(m, _metrics.Combined) else (m,)
    if not any(isinstance(p, _metrics.PositionMetric) for p in parts):
        m = _metrics.get("DiCaCo") + m
    return m


def _nearest(tok: str) -> list:
    cands = token_names()
    upper = {c.upper(): c for c in cands}
    close = difflib.get_close_matches(tok.upper(), list(upper), n=5, cutoff=0.5)
    return [upper[c] for c in close]


def _read(tok: str, key: str):
    """``(text, fields)`` of one token, or ValueError."""
    t = _BY_TEXT.get(tok.upper())
    if t is not None:
        return t.text, dict(t.fields)
    m = _NUMERIC_RE.match(tok)
    if m:
        prefix = _NUM_ALIASES.get(m.group(1).upper(), m.group(1).upper())
        field, example = NUMERIC_TOKENS[prefix]
        num = m.group(2)
        if prefix == "MNI":
            if not num.isdigit():
                raise ValueError(f"config key {key!r}: token {tok!r} must give max_iters as a "
                                 f"whole number of iterations, e.g. {example!r}")
            return tok, {field: int(num)}
        return tok, {field: float(num)}
    try:
        return tok, {"metric": metric_from_text(tok)}
    except ValueError:
        pass
    bad = [p for p in tok.split("+") if not _is_metric(p)] if "+" in tok else []
    if bad and len(bad) < len(tok.split("+")):
        raise ValueError(f"config key {key!r}: token {tok!r} has the unknown metric part "
                         f"{bad[0]!r}; nearest valid tokens: {_nearest(bad[0])}")
    raise ValueError(f"config key {key!r}: unknown token {tok!r}; nearest valid tokens: "
                     f"{_nearest(tok)}")


def _is_metric(text: str) -> bool:
    try:
        _metrics.get(text)
    except ValueError:
        return False
    return True


def parse_key(key: str) -> dict:
    """The fields a key sets (see the module docstring); order-free, conflicts raise."""
    if not isinstance(key, str):
        raise ValueError(f"config key must be a string, got {type(key).__name__}")
    fields: dict[str, Any] = {}
    source: dict[str, str] = {}
    for tok in split_key(key):
        text, sets = _read(tok, key)
        for name, value in sets.items():
            if name in fields and not _same(fields[name], value):
                raise ValueError(f"config key {key!r}: conflicting tokens {source[name]!r} and "
                                 f"{text!r} (both set {name})")
            fields[name] = value
            source.setdefault(name, text)
    return fields


def _same(a, b) -> bool:
    try:
        return bool(a == b) and type(a) is type(b)
    except Exception:  # noqa: BLE001 - arrays of several entries
        return a is b


# ---------------------------------------------------------------------- rendering
class _Unrepresentable(ValueError):
    def __init__(self, msg):
        super().__init__(f"config has no thesis key: {msg}")


def _number(cfg, name, strict):
    try:
        a = concrete(getattr(cfg, name))
    except TypeError:
        a = None
    if a is None or a.ndim != 0:
        if strict:
            raise _Unrepresentable(f"{name}={getattr(cfg, name)!r} is not a concrete scalar")
        return None
    return a.item()


def _fmt(v) -> str:
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


def _close(a, b, strict) -> bool:
    return a == b if strict else math.isclose(a, b, rel_tol=1e-6)


def _metric_text(metric):
    """The shortest key that parses back to ``metric``, or None."""
    if not isinstance(metric, _metrics.Metric):
        return None
    cands = [metric.key]
    if isinstance(metric, _metrics.Combined) and len(metric.parts) > 1 \
            and metric.parts[0] == _metrics.get("DiCaCo"):
        cands.insert(0, "+".join(p.key for p in metric.parts[1:]))
    for text in cands:
        try:
            if _same(metric_from_text(text), metric):
                return text
        except (ValueError, TypeError):
            continue
    return None


def render(cfg, strict: bool = True) -> str:
    """The canonical key of ``cfg``: algorithm, joint limits, ``GWPI``, ``CHIAVERINI``,
    metric, ``MNI``, then the numeric tokens and the criterion where they differ from the
    defaults. ``strict=True`` raises ``ValueError`` naming a field no token expresses (custom
    objectives, a metric object with no key, a traced value, ...); ``strict=False`` leaves such
    fields out and compares numbers to 1e-6 (a readable description)."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    parts = []

    def fail(name, why):
        if strict:
            raise _Unrepresentable(f"{name}={getattr(cfg, name)!r} {why}")

    alg = _ALG_RENDER.get((cfg.method, cfg.damping))
    if alg is None:
        fail("damping", f"has no token for method {cfg.method!r}")
        alg = _ALG_TEXT[cfg.method]
    parts.append(alg)
    jl = _JL_RENDER.get((cfg.joint_limits, cfg.require_in_range))
    if jl is None:
        fail("require_in_range", f"has no token with joint_limits={cfg.joint_limits!r}")
        jl = _JL_RENDER[(cfg.joint_limits, None)]
    parts.append(jl)
    if cfg.weighting == "gwpi":
        parts.append("GWPI")
    if cfg.projector == "dls":
        parts.append("CHIAVERINI")
    mt = _metric_text(cfg.metric)
    if mt is None:
        fail("metric", "has no key that parses back to it (in keys a metric with no position "
                       "part means DiCaCo+<metric>)")
        mt = "<" + str(getattr(cfg.metric, "key", type(cfg.metric).__name__)) + ">"
    parts.append(mt)
    mni = _number(cfg, "max_iters", strict)
    if mni is not None:
        if float(mni) != int(mni):
            fail("max_iters", "is not a whole number")
        parts.append(f"MNI{int(mni)}")
    for prefix in ("K", "DF", "G"):
        name = NUMERIC_TOKENS[prefix][0]
        v = _number(cfg, name, strict)
        if v is not None and not _close(v, defaults[name], strict):
            parts.append(prefix + _fmt(v))
    pos, rot = _number(cfg, "pos_tol", strict), _number(cfg, "rot_tol", strict)
    if cfg.criterion == "geodesic" and None not in (pos, rot) \
            and _close(pos, _STRICT_TOL[0], strict) and _close(rot, _STRICT_TOL[1], strict):
        parts.append("STRICT")
    else:
        if cfg.criterion == "geodesic":
            parts.append("GEODESIC")
        for prefix, v, d in (("PTOL", pos, _THESIS_TOL[0]), ("RTOL", rot, _THESIS_TOL[1])):
            if v is not None and not _close(v, d, strict):
                parts.append(prefix + _fmt(v))
    for name in ("step_rule", "ee", "com", "lbfgs_memory", "reject_divergent", "weight_cost",
                 "jacobian", "active_set", "stall_exit"):
        if getattr(cfg, name) != defaults[name]:
            fail(name, "has no token")
    if tuple(cfg.objectives) != ():
        fail("objectives", "have no token")
    if getattr(cfg, "collision", None) is not None:
        fail("collision", "has no token (pass collision= to the solver)")
    for name in ("damping_min", "damping_max", "manip_threshold", "stiffness", "max_step",
                 "gpm_gain", "learning_rate", "sdls_gamma_max", "stall_ratio", "stall_limit"):
        v = _number(cfg, name, strict)
        if v is not None and not _close(v, defaults[name], strict):
            fail(name, "has no token")
    return "-".join(parts)
