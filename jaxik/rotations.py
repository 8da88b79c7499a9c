"""SO(3) helpers as pure jax functions, batched over leading axes.

Every function takes rotation matrices ``(..., 3, 3)``, unit quaternions ``(..., 4)`` (scalar
first: ``(eta, eps_1, eps_2, eps_3)`` as in thesis 5.2.2) or 3-vectors ``(..., 3)`` and works in
the caller's dtype under ``jit``, ``vmap`` and ``grad``/``jacfwd``.

Numerical care. Small-angle and half-turn branches use the "double where" guard: the unused
branch is fed a harmless value, so neither its value nor its derivative can be NaN/inf and
``where`` never multiplies a zero cotangent by an infinite one. Branch thresholds scale with the
dtype (``finfo(dtype).eps``), so float32 and float64 both keep full accuracy.

Thesis references: quaternion extraction (5.2.2, Shepperd's method), Euler-Rodrigues formula
(eq. 5.10), vectorial parametrizations ``p = p(phi) u`` (eq. 5.11-5.14 and 5.2.3.1-5.2.3.4) with
the rotation matrix rebuilt from ``p`` by eq. 5.13, Euler angles (5.2.4).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = [
    "skew",
    "vee",
    "quat_from_matrix",
    "matrix_from_quat",
    "quat_multiply",
    "quat_conjugate",
    "canonical_quat",
    "log",
    "exp",
    "angle_axis_from_matrix",
    "matrix_from_angle_axis",
    "rotation_angle",
    "angle_between",
    "sin_vector",
    "PARAMETRIZATIONS",
    "parametrization_name",
    "generating_function",
    "inverse_generating_function",
    "vector_from_matrix",
    "matrix_from_vector",
    "EULER_SEQUENCES",
    "euler_from_matrix",
    "matrix_from_euler",
    "euler_singular",
]


# ---------------------------------------------------------------------- small utilities
def _float(x):
    """As a jax array of a floating dtype (integers become the default float)."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _eps(x) -> float:
    return float(jnp.finfo(x.dtype).eps)


def _check_last(x, shape: tuple, name: str):
    x = _float(x)
    if x.ndim < len(shape) or tuple(x.shape[x.ndim - len(shape):]) != shape:
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(x.shape)}")
    return x


def _safe_norm(v, axis=-1):
    """Euclidean norm with a finite (zero) gradient at the origin."""
    n2 = jnp.sum(v * v, axis=axis)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def _transpose(R):
    return jnp.swapaxes(R, -1, -2)


def skew(v):
    """The skew-symmetric matrix ``(v x)`` of a 3-vector, ``(..., 3) -> (..., 3, 3)``."""
    v = _check_last(v, (3,), "v")
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1),
                      jnp.stack([z, o, -x], -1),
                      jnp.stack([-y, x, o], -1)], -2)


def vee(S):
    """Inverse of :func:`skew` applied to the skew part of ``S``: ``vee((S - S^T) / 2)``."""
    S = _check_last(S, (3, 3), "S")
    return 0.5 * jnp.stack([S[..., 2, 1] - S[..., 1, 2],
                            S[..., 0, 2] - S[..., 2, 0],
                            S[..., 1, 0] - S[..., 0, 1]], -1)


def sin_vector(R):
    """``axial(R) = sin(phi) u`` (thesis 5.2.3, the relation below eq. 5.10): the linear
    parametrization vector. Smooth everywhere, but it vanishes at a half-turn as well as at
    the identity."""
    return vee(_check_last(R, (3, 3), "R"))


# ---------------------------------------------------------------------- quaternions
def canonical_quat(q):
    """The sign-canonical representative of ``+-q``: ``eta > 0``; when ``eta == 0`` (a half
    turn) the first non-zero vector component is made positive. Gradients pass through the
    (piecewise constant) sign."""
    q = _check_last(q, (4,), "q")
    s = jnp.sign(q[..., 0])
    for i in (1, 2, 3):
        s = jnp.where(s == 0, jnp.sign(q[..., i]), s)
    s = jnp.where(s == 0, 1.0, s).astype(q.dtype)
    return q * s[..., None]


def quat_from_matrix(R, canonical: bool = True):
    """Unit quaternion ``(eta, eps)`` of a rotation matrix by Shepperd's method (thesis 5.2.2).

    The thesis pivots on the largest diagonal element; Shepperd's full method also considers
    the trace, i.e. it picks the largest of ``4 eta^2 = 1 + tr R`` and
    ``4 eps_u^2 = 1 + 2 r_uu - tr R`` so the division is always by a number ``>= 1``. All four
    candidates are computed branch-free with guarded square roots (double where), so values
    and gradients are finite for every rotation, including half turns.

    ``canonical=True`` returns the representative with ``eta >= 0`` (:func:`canonical_quat`).
    """
    R = _check_last(R, (3, 3), "R")
    r = [[R[..., i, j] for j in range(3)] for i in range(3)]
    t = jnp.stack([1 + r[0][0] + r[1][1] + r[2][2],
                   1 + r[0][0] - r[1][1] - r[2][2],
                   1 - r[0][0] + r[1][1] - r[2][2],
                   1 - r[0][0] - r[1][1] + r[2][2]], -1)
    k = jnp.argmax(t, axis=-1)
    # The selected t is >= 1 (the four sum to 4); unselected ones get a harmless argument.
    s = jnp.sqrt(jnp.where(t > 0.25, t, 1.0))
    d = 0.5 / s
    s0, s1, s2, s3 = (s[..., i] for i in range(4))
    d0, d1, d2, d3 = (d[..., i] for i in range(4))
    a = r[2][1] - r[1][2]  # 4 eta eps_1
    b = r[0][2] - r[2][0]  # 4 eta eps_2
    c = r[1][0] - r[0][1]  # 4 eta eps_3
    xy = r[0][1] + r[1][0]
    xz = r[0][2] + r[2][0]
    yz = r[1][2] + r[2][1]
    cands = jnp.stack([
        jnp.stack([0.5 * s0, a * d0, b * d0, c * d0], -1),
        jnp.stack([a * d1, 0.5 * s1, xy * d1, xz * d1], -1),
        jnp.stack([b * d2, xy * d2, 0.5 * s2, yz * d2], -1),
        jnp.stack([c * d3, xz * d3, yz * d3, 0.5 * s3], -1),
    ], -2)
    q = jnp.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    return canonical_quat(q) if canonical else q


def matrix_from_quat(q):
    """Rotation matrix of a quaternion ``(eta, eps)``; a non-unit ``q`` is normalized
    implicitly (the homogeneous form divides by ``|q|^2``)."""
    q = _check_last(q, (4,), "q")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = 2.0 / jnp.sum(q * q, -1)
    return jnp.stack([
        jnp.stack([1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)], -1),
        jnp.stack([s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)], -1),
        jnp.stack([s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)], -1),
    ], -2)


def quat_multiply(a, b):
    """Hamilton product ``a * b`` (scalar first); ``R(a * b) = R(a) @ R(b)``."""
    a = _check_last(a, (4,), "a")
    b = _check_last(b, (4,), "b")
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_conjugate(q):
    """``(eta, -eps)``: the inverse of a unit quaternion."""
    q = _check_last(q, (4,), "q")
    return q * jnp.asarray([1, -1, -1, -1], q.dtype)


# ---------------------------------------------------------------------- log / exp / angle
def _log_from_quat(q):
    """Rotation vector ``phi u`` (``phi`` in ``[0, pi]``) of a canonical unit quaternion."""
    w, v = q[..., 0], q[..., 1:]
    n2 = jnp.sum(v * v, -1)
    small = n2 < _eps(q)
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    w_s = jnp.where(small, w, 1.0)
    # 2 atan2(n, w) / n; Taylor 2/w (1 - n^2 / (3 w^2)) near the identity (w ~ 1 there).
    f = jnp.where(small, 2.0 / w_s * (1.0 - n2 / (3.0 * w_s * w_s)),
                  2.0 * jnp.arctan2(n, w) / n)
    return f[..., None] * v


def log(R):
    """Matrix logarithm as a rotation vector ``phi u`` with ``phi`` in ``[0, pi]`` (the
    identity parametrization of 5.2.3.1). Computed from the canonical Shepperd quaternion,
    ``phi = 2 atan2(|eps|, eta)``, with a Taylor branch at the identity; finite with finite
    gradients everywhere. At a half turn ``u`` and ``-u`` describe the same rotation; the
    canonical quaternion sign picks one (this is the genuine branch cut of the log)."""
    return _log_from_quat(quat_from_matrix(R))


def exp(omega):
    """Rotation matrix of a rotation vector (Euler-Rodrigues formula, eq. 5.10):
    ``R = I + sin(phi)/phi (w x) + (1 - cos phi)/phi^2 (w x)^2`` with ``phi = |w|``; the
    coefficients use Taylor branches near zero and the cancellation-free form
    ``(1 - cos phi) / phi^2 = (sin(phi/2) / (phi/2))^2 / 2``."""
    omega = _check_last(omega, (3,), "omega")
    t2 = jnp.sum(omega * omega, -1)
    small = t2 < _eps(omega)
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    h = 0.5 * t
    A = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    B = jnp.where(small, 0.5 - t2 / 24.0, 0.5 * (jnp.sin(h) / h) ** 2)
    K = skew(omega)
    eye = jnp.eye(3, dtype=omega.dtype)
    return eye + A[..., None, None] * K + B[..., None, None] * (K @ K)


def angle_axis_from_matrix(R):
    """``(phi, u)`` with ``phi`` in ``[0, pi]`` and ``|u| = 1``. At the identity the axis is
    undefined and ``u = (1, 0, 0)`` is returned (with a zero gradient)."""
    q = quat_from_matrix(R)
    v = q[..., 1:]
    n = _safe_norm(v)
    phi = 2.0 * jnp.arctan2(n, q[..., 0])
    ok = n > 0
    ex = jnp.zeros_like(v).at[..., 0].set(1.0)
    u = jnp.where(ok[..., None], v / jnp.where(ok, n, 1.0)[..., None], ex)
    return phi, u


def matrix_from_angle_axis(phi, u):
    """Euler-Rodrigues formula (eq. 5.10) for angle ``phi`` (...,) and axis ``u`` (..., 3)
    (normalized here; a zero axis gives the identity)."""
    phi = _float(phi)
    u = _check_last(u, (3,), "u")
    n = _safe_norm(u)
    un = u / jnp.where(n > 0, n, 1.0)[..., None]
    return exp(phi[..., None] * un)


def rotation_angle(R):
    """Rotation angle ``phi`` in ``[0, pi]`` of ``R``, robustly
    ``atan2(|vee(R - R^T)|, tr(R) - 1)`` (``2 sin phi`` and ``2 cos phi``, from eq. 5.10): no
    ``acos`` loss of accuracy near 0 or pi; the gradient is finite (zero at the identity,
    where the angle has a cone-shaped minimum)."""
    R = _check_last(R, (3, 3), "R")
    s = _safe_norm(2.0 * vee(R))
    c = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0
    return jnp.arctan2(s, c)


def angle_between(R_a, R_b):
    """Angle of the relative rotation ``R_a R_b^T`` (the geodesic distance on SO(3))."""
    R_a = _check_last(R_a, (3, 3), "R_a")
    R_b = _check_last(R_b, (3, 3), "R_b")
    return rotation_angle(R_a @ _transpose(R_b))


# ---------------------------------------------------------------------- vectorial parametrizations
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
    small = h * h < _eps(phi)
    hs = jnp.where(small, 1.0, h)
    return jnp.where(small, 1.0 - h * h / 6.0, jnp.sin(hs) / hs)


def generating_function(param: str, phi):
    """``p(phi)`` of :data:`PARAMETRIZATIONS` (thesis eq. 5.11-5.14), elementwise."""
    key = parametrization_name(param)
    phi = _float(phi)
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
    p = _float(p)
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
    R = _check_last(R, (3, 3), "R")
    if key == "LIN":
        return sin_vector(R)
    q = quat_from_matrix(R)
    w, v = q[..., 0], q[..., 1:]
    if key == "RER":
        return 2.0 * v
    if key == "CGR":
        tiny = math.sqrt(_eps(q))
        return 2.0 * v / jnp.where(w > tiny, w, tiny)[..., None]
    if key == "WM":
        return 4.0 * v / (1.0 + w)[..., None]
    omega = _log_from_quat(q)
    if key == "IDTY":
        return omega
    phi = _safe_norm(omega)
    if key == "BaTr":
        return jnp.cbrt(_batr_S(phi))[..., None] * omega
    # EXP: (e^phi - 1) / phi
    small = phi * phi < _eps(phi)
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
    p = _check_last(p, (3,), "p")
    n2 = jnp.sum(p * p, -1)
    small = n2 < _eps(p)
    n = _safe_norm(p)
    r = _ratio(key, n, small)
    phi = n * r
    nu = _sinc_half(phi) * r
    c1 = nu * jnp.cos(0.5 * phi)  # nu^2 / epsilon
    c2 = 0.5 * nu * nu
    K = skew(p)
    eye = jnp.eye(3, dtype=p.dtype)
    return eye + c1[..., None, None] * K + c2[..., None, None] * (K @ K)


# ---------------------------------------------------------------------- Euler angles
_AX = {"x": 0, "y": 1, "z": 2}
#: The 12 axis sequences; upper case = intrinsic (rotating axes), lower case = extrinsic
#: (fixed axes), the convention of ``scipy.spatial.transform.Rotation``.
EULER_SEQUENCES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX",
                   "XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ")


def _parse_seq(seq: str):
    if not isinstance(seq, str) or len(seq) != 3 or not (seq.isupper() or seq.islower()) \
            or seq.upper() not in EULER_SEQUENCES:
        raise ValueError(f"seq must be one of {list(EULER_SEQUENCES)} (intrinsic) or their "
                         f"lower-case forms (extrinsic), got {seq!r}")
    return seq.isupper(), tuple(_AX[c] for c in seq.lower())


def _elementary(axis: int, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, l = jnp.zeros_like(angle), jnp.ones_like(angle)
    if axis == 0:
        rows = [[l, o, o], [o, c, -s], [o, s, c]]
    elif axis == 1:
        rows = [[c, o, s], [o, l, o], [-s, o, c]]
    else:
        rows = [[c, -s, o], [s, c, o], [o, o, l]]
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def matrix_from_euler(angles, seq: str):
    """Rotation matrix of three Euler angles (..., 3) for axis sequence ``seq`` (5.2.4):
    intrinsic ``"ABC"``: ``R_A(a) R_B(b) R_C(c)``; extrinsic ``"abc"``: ``R_c(c) R_b(b) R_a(a)``."""
    intrinsic, axes = _parse_seq(seq)
    angles = _check_last(angles, (3,), "angles")
    Rs = [_elementary(ax, angles[..., k]) for k, ax in enumerate(axes)]
    return Rs[0] @ Rs[1] @ Rs[2] if intrinsic else Rs[2] @ Rs[1] @ Rs[0]


def _euler_intrinsic(R, axes, tol):
    """Intrinsic angles and the gimbal-lock mask for R = R_i(a) R_j(b) R_k(c)."""
    i, j, k = axes
    proper = i == k
    l = 3 - i - j  # the axis not in {i, j}
    # parity of (i, j, l): e_i x e_j = par e_l
    par = 1.0 if (j - i) % 3 == 1 else -1.0
    Rm = lambda a, b: R[..., a, b]  # noqa: E731
    if proper:
        sb = _safe_norm(jnp.stack([Rm(i, j), Rm(i, l)], -1))
        cb = Rm(i, i)
        b = jnp.arctan2(sb, cb)
        lock = sb < tol
        a_num, a_den = Rm(j, i), -par * Rm(l, i)
        c_num, c_den = Rm(i, j), par * Rm(i, l)
        # lock: c = 0, R[:, j] = R_i(a) e_j = cos a e_j + par sin a e_l
        la_num, la_den = par * Rm(l, j), Rm(j, j)
    else:
        sb = par * Rm(i, k)
        cb = _safe_norm(jnp.stack([Rm(i, i), Rm(i, j)], -1))
        b = jnp.arctan2(sb, cb)
        lock = cb < tol
        a_num, a_den = -par * Rm(j, k), Rm(k, k)
        c_num, c_den = -par * Rm(i, j), Rm(i, i)
        # lock: c = 0, R[:, j] = R_i(a) e_j = cos a e_j + par sin a e_k
        la_num, la_den = par * Rm(k, j), Rm(j, j)
    one = jnp.ones_like(b)
    zero = jnp.zeros_like(b)
    a = jnp.where(lock, jnp.arctan2(la_num, la_den),
                  jnp.arctan2(jnp.where(lock, zero, a_num), jnp.where(lock, one, a_den)))
    c = jnp.where(lock, zero,
                  jnp.arctan2(jnp.where(lock, zero, c_num), jnp.where(lock, one, c_den)))
    return jnp.stack([a, b, c], -1), lock


def _lock_tol(R):
    return math.sqrt(_eps(R))


def euler_from_matrix(R, seq: str):
    """Euler angles (..., 3) of ``R`` for axis sequence ``seq`` (5.2.4), the inverse of
    :func:`matrix_from_euler`: first and last angle in ``(-pi, pi]``, the middle one in
    ``[-pi/2, pi/2]`` (Tait-Bryan) or ``[0, pi]`` (proper Euler).

    Singular at gimbal lock (middle angle at ``+-pi/2`` for Tait-Bryan, at ``0`` or ``pi`` for
    proper Euler sequences): the first and last axes align and only their sum (or
    difference) is defined. Within ``sqrt(eps)`` of the lock the last angle is set to 0 and the
    first one absorbs the rotation (values and gradients stay finite, but the map is
    discontinuous there); :func:`euler_singular` flags that region."""
    intrinsic, axes = _parse_seq(seq)
    R = _check_last(R, (3, 3), "R")
    if intrinsic:
        return _euler_intrinsic(R, axes, _lock_tol(R))[0]
    ang, _ = _euler_intrinsic(R, axes[::-1], _lock_tol(R))
    return ang[..., ::-1]


def euler_singular(R, seq: str, tol=None):
    """Boolean mask (...,): ``R`` is within ``tol`` (default ``sqrt(eps)``, measured as
    ``|cos b|`` / ``|sin b|`` of the middle angle) of gimbal lock for ``seq``."""
    intrinsic, axes = _parse_seq(seq)
    R = _check_last(R, (3, 3), "R")
    tol = _lock_tol(R) if tol is None else tol
    return _euler_intrinsic(R, axes if intrinsic else axes[::-1], tol)[1]
