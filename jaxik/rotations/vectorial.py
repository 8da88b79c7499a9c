"""The vectorial parametrizations ``p = p(phi) u`` of thesis 5.2.3 (eq. 5.11-5.14,
5.2.3.1-5.2.3.4): generating functions, their inverses and the maps between rotation matrices
and parametrization vectors (the matrix rebuilt from ``p`` by eq. 5.13)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ._util import as_float, check_last, dtype_eps, fsum, matmul, safe_norm
from .quaternions import quat_from_matrix
from .so3 import log_from_quat, sin_vector, skew

__all__ = ["PARAMETRIZATIONS", "parametrization_name", "generating_function",
           "inverse_generating_function", "vector_from_matrix", "matrix_from_vector"]


#: Generating functions ``p(phi)`` of thesis 5.2.3 (eq. 5.11), all normalized to ``kappa = 1``
#: (eq. 5.12):
#:
#: * ``IDTY``: ``phi`` (5.2.3.1, Euler / principal rotation vector);
#: * ``LIN``: ``sin(phi)`` (5.2.3.2, linear parametrization);
#: * ``RER``: ``2 sin(phi/2)`` (5.2.3.2, reduced Euler-Rodrigues);
#: * ``CGR``: ``2 tan(phi/2)`` (5.2.3.3, eq. 5.14 with c = 2, Cayley-Gibbs-Rodrigues);
#: * ``WM``: ``4 tan(phi/4)`` (Wiener-Milenkovic);
#: * ``BaTr``: ``(6 (phi - sin phi))^(1/3)`` (5.2.3.4, Bauchau-Trainelli);
#: * ``EXP``: ``exp(phi) - 1``. The thesis uses ``EXP`` in Table 6.12 without defining it; this
#:   is the "exponential" generating function of the author's MAGIKS software. It meets
#:   ``kappa = 1`` but is not odd, so it is defined for ``phi`` in ``[0, pi]`` with the axis
#:   oriented so that ``phi >= 0`` (as every other parametrization here). It differs from
#:   ``IDTY`` by the scaling ``|p| = e^phi - 1`` (stretching large angles: ``|p| = 22.1`` at pi).
PARAMETRIZATIONS = ("IDTY", "LIN", "RER", "CGR", "WM", "BaTr", "EXP")

_PARAM_ALIASES = {
    "idty": "IDTY", "identity": "IDTY", "euler": "IDTY",
    "lin": "LIN", "linear": "LIN",
    "rer": "RER", "reduced_euler_rodrigues": "RER", "reduced-euler-rodrigues": "RER",
    "cgr": "CGR", "cayley_gibbs_rodrigues": "CGR", "cayley-gibbs-rodrigues": "CGR",
    "gibbs": "CGR", "rodrigues": "CGR",
    "wm": "WM", "wiener_milenkovic": "WM", "wiener-milenkovic": "WM", "milenkovic": "WM",
    "batr": "BaTr", "bauchau_trainelli": "BaTr", "bauchau-trainelli": "BaTr",
    "exp": "EXP", "exponential": "EXP",
}


def parametrization_name(name: str) -> str:
    """Canonical key (one of :data:`PARAMETRIZATIONS`) for a name or alias."""
    if isinstance(name, str):
        key = _PARAM_ALIASES.get(name.strip().lower())
        if key is not None:
            return key
    raise ValueError(f"unknown vectorial parametrization {name!r}; known: "
                     f"{list(PARAMETRIZATIONS)} (aliases: {sorted(_PARAM_ALIASES)})")


# S(phi) = 6 (phi - sin phi) / phi^3 = sum_k (-1)^k 6 phi^(2k) / (2k + 3)!
_BATR_SERIES = tuple((-1) ** k * 6.0 / math.factorial(2 * k + 3) for k in range(8))


def _batr_S(phi):
    """``6 (phi - sin phi) / phi^3`` (in ``[0.85, 1]`` for phi in [0, pi]): series below 0.5,
    where the direct form loses digits to cancellation."""
    p2 = phi * phi
    series = jnp.zeros_like(phi)
    for c in reversed(_BATR_SERIES):
        series = series * p2 + c
    small = phi < 0.5
    ps = jnp.where(small, 1.0, phi)
    direct = 6.0 * (ps - jnp.sin(ps)) / (ps * ps * ps)
    return jnp.where(small, series, direct)


def _sinc_half(phi):
    """``sin(phi/2) / (phi/2)``, finite with finite derivative at 0."""
    h = 0.5 * phi
    small = h * h < dtype_eps(phi)
    hs = jnp.where(small, 1.0, h)
    return jnp.where(small, 1.0 - h * h / 6.0, jnp.sin(hs) / hs)


def generating_function(param: str, phi):
    """``p(phi)`` of :data:`PARAMETRIZATIONS` (thesis eq. 5.11-5.14), elementwise."""
    key = parametrization_name(param)
    phi = as_float(phi)
    if key == "IDTY":
        return phi
    if key == "LIN":
        return jnp.sin(phi)
    if key == "RER":
        return 2.0 * jnp.sin(0.5 * phi)
    if key == "CGR":
        return 2.0 * jnp.tan(0.5 * phi)
    if key == "WM":
        return 4.0 * jnp.tan(0.25 * phi)
    if key == "BaTr":
        return phi * jnp.cbrt(_batr_S(jnp.abs(phi)))
    return jnp.expm1(phi)  # EXP


def _batr_inverse(p):
    """Solve ``(6 (phi - sin phi))^(1/3) = p`` for ``phi >= 0`` (no closed form): Newton on
    ``F(phi) = phi S(phi)^(1/3)`` with ``F' = sinc_half(phi)^2 / S^(2/3)`` from the series start
    ``p (1 + p^2 / 60)``; the last step carries the implicit-function derivative
    ``d phi / d p = 1 / F'``."""
    def F(phi):
        return phi * jnp.cbrt(_batr_S(phi))

    def dF(phi):
        return _sinc_half(phi) ** 2 / jnp.cbrt(_batr_S(phi)) ** 2

    p_sg = jax.lax.stop_gradient(p)
    phi = p_sg * (1.0 + p_sg * p_sg / 60.0)
    for _ in range(7):
        phi = jnp.clip(phi - (F(phi) - p_sg) / dF(phi), 0.0, 2.0 * math.pi)
    phi = jax.lax.stop_gradient(phi)
    return phi - (F(phi) - p) / jax.lax.stop_gradient(dF(phi))


def inverse_generating_function(param: str, p):
    """``phi = p^{-1}(|p|)`` in ``[0, pi]`` (``LIN``: ``[0, pi/2]``, as ``sin`` is not injective
    on ``[0, pi]``; ``|p|`` beyond the range of ``p`` on ``[0, pi]`` is clipped for ``LIN`` (1)
    and ``RER`` (2)). Differentiable, with finite derivatives at the clip points."""
    key = parametrization_name(param)
    p = as_float(p)
    if key == "IDTY":
        return p
    if key == "LIN":
        inside = p < 1.0
        return jnp.where(inside, jnp.arcsin(jnp.where(inside, p, 0.0)), 0.5 * math.pi)
    if key == "RER":
        inside = p < 2.0
        return jnp.where(inside, 2.0 * jnp.arcsin(0.5 * jnp.where(inside, p, 0.0)), math.pi)
    if key == "CGR":
        return 2.0 * jnp.arctan(0.5 * p)
    if key == "WM":
        return 4.0 * jnp.arctan(0.25 * p)
    if key == "BaTr":
        return _batr_inverse(p)
    return jnp.log1p(p)  # EXP


def _ratio(key: str, n, small):
    """``r(n) = p^{-1}(n) / n`` with a Taylor branch for ``n^2 < eps`` (``r(0) = 1``)."""
    n2 = n * n
    series = {
        "IDTY": 1.0 + 0.0 * n,
        "LIN": 1.0 + n2 / 6.0,
        "RER": 1.0 + n2 / 24.0,
        "CGR": 1.0 - n2 / 12.0,
        "WM": 1.0 - n2 / 48.0,
        "BaTr": 1.0 + n2 / 60.0,
        "EXP": 1.0 - 0.5 * n + n2 / 3.0,
    }[key]
    ns = jnp.where(small, 1.0, n)
    return jnp.where(small, series, inverse_generating_function(key, ns) / ns)


def vector_from_matrix(R, param: str):
    """Orientation vector ``p = p(phi) u`` of eq. 5.11 for a generating function of
    :data:`PARAMETRIZATIONS`, with ``phi`` in ``[0, pi]``.

    Each form is computed without a division by ``phi`` or ``sin phi``, from the canonical
    quaternion ``(eta, eps) = (cos(phi/2), sin(phi/2) u)``:
    ``LIN = vee(R)``, ``RER = 2 eps``, ``CGR = 2 eps / eta``, ``WM = 4 eps / (1 + eta)``,
    ``IDTY = log R``, ``BaTr = S(phi)^(1/3) log R``, ``EXP = (e^phi - 1)/phi log R``.

    Singularities: ``CGR`` is infinite at a half turn; ``eta`` is clamped at ``sqrt(eps)`` so the
    value is large but finite (see :func:`jaxik.metrics` ``singular`` flags). At a half turn all
    forms except ``LIN`` jump between ``+p`` and ``-p`` (the two equivalent axes), the genuine
    branch cut of a 3-parameter representation.
    """
    key = parametrization_name(param)
    R = check_last(R, (3, 3), "R")
    if key == "LIN":
        return sin_vector(R)
    q = quat_from_matrix(R)
    w, v = q[..., 0], q[..., 1:]
    if key == "RER":
        return 2.0 * v
    if key == "CGR":
        tiny = math.sqrt(dtype_eps(q))
        return 2.0 * v / jnp.where(w > tiny, w, tiny)[..., None]
    if key == "WM":
        return 4.0 * v / (1.0 + w)[..., None]
    omega = log_from_quat(q)
    if key == "IDTY":
        return omega
    phi = safe_norm(omega)
    if key == "BaTr":
        return jnp.cbrt(_batr_S(phi))[..., None] * omega
    # EXP: (e^phi - 1) / phi
    small = phi * phi < dtype_eps(phi)
    ps = jnp.where(small, 1.0, phi)
    g = jnp.where(small, 1.0 + 0.5 * phi + phi * phi / 6.0, jnp.expm1(ps) / ps)
    return g[..., None] * omega


def matrix_from_vector(p, param: str):
    """Rotation matrix from an orientation vector by thesis eq. 5.13:
    ``R = I + nu^2/epsilon (p x) + nu^2/2 (p x)^2`` with ``nu = 2 sin(phi/2) / p(phi)`` and
    ``epsilon = 2 tan(phi/2) / p(phi)``, ``phi = p^{-1}(|p|)``.

    Evaluated as ``nu^2/epsilon = nu cos(phi/2)`` and ``nu = sinc(phi/2) phi/|p|`` with
    ``phi/|p|`` on a Taylor branch near ``p = 0`` (every ``nu`` tends to ``1/kappa = 1``), so the
    value and the Jacobian are finite at the identity. ``LIN`` only covers ``phi <= pi/2`` and
    ``RER`` saturates at ``|p| = 2`` (phi = pi)."""
    key = parametrization_name(param)
    p = check_last(p, (3,), "p")
    n2 = fsum(p * p, -1)
    small = n2 < dtype_eps(p)
    n = safe_norm(p)
    r = _ratio(key, n, small)
    phi = n * r
    nu = _sinc_half(phi) * r
    c1 = nu * jnp.cos(0.5 * phi)  # nu^2 / epsilon
    c2 = 0.5 * nu * nu
    K = skew(p)
    eye = jnp.eye(3, dtype=p.dtype)
    return eye + c1[..., None, None] * K + c2[..., None, None] * matmul(K, K)
