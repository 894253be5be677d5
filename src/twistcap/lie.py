"""Lie-group toolkit: so(3)/se(3) hat and vee, exp and log of SO(3) and SE(3), the adjoint,
Plücker lines and point-to-line distances.

Conventions (fixed once for the whole project, see README "Conventions"):

* float64 everywhere; every function takes any leading batch shape ``(...)``.
* A rotation vector ``phi = theta * omega`` has shape ``(..., 3)``; a rotation matrix ``(..., 3, 3)``.
* A twist ``xi = (v, omega)`` has shape ``(..., 6)``, **translation part first** (Murray, Li and
  Sastry's order, the paper's Eq. 18). Its matrix form is ``[[hat(omega), v], [0, 0]]``.
* A rigid motion ``g`` is a homogeneous ``(..., 4, 4)`` matrix ``[[R, t], [0, 1]]``.
* A Plücker line is the pair ``(n, m)``: unit direction ``n`` and moment ``m = p x n`` for any
  point ``p`` on the line, each ``(..., 3)``.

Numerics follow ``math-notes.md``: the SO(3) log goes through a quaternion by Shepperd's method
and ``atan2`` (never ``arccos`` of the trace), the SE(3) log uses the closed-form ``V^-1``, and every
coefficient that cancels catastrophically near ``theta = 0`` switches to its Taylor series below a
documented switch point (the ``*_SERIES_BELOW`` constants, tested on both sides).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# Below these angles (radians) the closed forms are replaced by Taylor series. Each choice keeps
# both the truncation error of the series and the cancellation error of the closed form below
# about 1e-16 in the quantity that reaches the result.
SINC_SERIES_BELOW = 1e-3  # a = sin t / t, b = (1 - cos t) / t^2, theta / sin(theta / 2)
C_SERIES_BELOW = 5e-2  # c = (t - sin t) / t^3
K_SERIES_BELOW = 5e-2  # k = (1 - (t/2) cot(t/2)) / t^2


def _as_vectors(x: ArrayLike, size: int, name: str) -> Array:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {arr.shape}")
    return arr


def _as_matrices(x: ArrayLike, size: int, name: str) -> Array:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-2:] != (size, size):
        raise ValueError(f"{name} must have shape (..., {size}, {size}), got {arr.shape}")
    return arr


# --------------------------------------------------------------------------- hat and vee


def hat_so3(omega: ArrayLike) -> Array:
    """Skew matrix ``(..., 3, 3)`` of ``omega`` ``(..., 3)``: ``hat(omega) @ p == cross(omega, p)``."""
    w = _as_vectors(omega, 3, "omega")
    out = np.zeros((*w.shape[:-1], 3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def vee_so3(omega_hat: ArrayLike) -> Array:
    """Inverse of :func:`hat_so3`; reads the skew part ``(W - W^T) / 2`` of ``(..., 3, 3)``."""
    W = _as_matrices(omega_hat, 3, "omega_hat")
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def hat_se3(xi: ArrayLike) -> Array:
    """Twist ``(..., 6)`` in (v, omega) order to its ``(..., 4, 4)`` matrix form."""
    x = _as_vectors(xi, 6, "xi")
    out = np.zeros((*x.shape[:-1], 4, 4))
    out[..., :3, :3] = hat_so3(x[..., 3:])
    out[..., :3, 3] = x[..., :3]
    return out


def vee_se3(xi_hat: ArrayLike) -> Array:
    """Inverse of :func:`hat_se3`: ``(..., 4, 4)`` to ``(..., 6)`` in (v, omega) order."""
    X = _as_matrices(xi_hat, 4, "xi_hat")
    return np.concatenate([X[..., :3, 3], vee_so3(X[..., :3, :3])], axis=-1)


# --------------------------------------------------------------------------- coefficients


def _theta(phi: Array) -> tuple[Array, Array]:
    theta2 = np.einsum("...i,...i->...", phi, phi)
    return np.sqrt(theta2), theta2


def _coef_a(theta: Array, theta2: Array) -> Array:
    """sin(t) / t."""
    small = theta < SINC_SERIES_BELOW
    t = np.where(small, 1.0, theta)
    return np.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, np.sin(t) / t)


def _coef_b(theta: Array, theta2: Array) -> Array:
    """(1 - cos t) / t^2, computed as sinc^2(t/2) / 2 to avoid cancellation."""
    small = theta < SINC_SERIES_BELOW
    h = np.where(small, 1.0, 0.5 * theta)
    sinc_half = np.sin(h) / h
    series = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0
    return np.where(small, series, 0.5 * sinc_half * sinc_half)


def _coef_c(theta: Array, theta2: Array) -> Array:
    """(t - sin t) / t^3."""
    small = theta < C_SERIES_BELOW
    t = np.where(small, 1.0, theta)
    t4 = theta2 * theta2
    series = 1.0 / 6.0 - theta2 / 120.0 + t4 / 5040.0 - t4 * theta2 / 362880.0
    return np.where(small, series, (t - np.sin(t)) / (t * t * t))


def _coef_k(theta: Array, theta2: Array) -> Array:
    """(1 - (t/2) cot(t/2)) / t^2, the phi_hat^2 coefficient of V^-1. Finite at t = pi."""
    small = theta < K_SERIES_BELOW
    t = np.where(small, 1.0, theta)
    h = 0.5 * t
    t4 = theta2 * theta2
    series = 1.0 / 12.0 + theta2 / 720.0 + t4 / 30240.0 + t4 * theta2 / 1209600.0
    return np.where(small, series, (1.0 - h * np.cos(h) / np.sin(h)) / (t * t))


# --------------------------------------------------------------------------- SO(3)


def so3_exp(phi: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` from rotation vectors ``(..., 3)`` (Rodrigues, Eq. 7).

    ``R = I + a hat(phi) + b hat(phi)^2`` with ``a = sin t / t``, ``b = (1 - cos t) / t^2``.
    Any length is accepted (rotation vectors longer than pi or 2 pi wrap around).
    """
    p = _as_vectors(phi, 3, "phi")
    theta, theta2 = _theta(p)
    a = _coef_a(theta, theta2)[..., None, None]
    b = _coef_b(theta, theta2)[..., None, None]
    P = hat_so3(p)
    return np.eye(3) + a * P + b * (P @ P)


def rotmat_to_quat(R: ArrayLike) -> Array:
    """Unit quaternions ``(..., 4)`` in (w, x, y, z) order, by Shepperd's method.

    The sign is fixed so that ``w >= 0``; when ``w == 0`` (a half turn) the first non-zero of
    ``x, y, z`` is made positive, so that equal rotations give equal quaternions.
    """
    M = _as_matrices(R, 3, "R")
    batch = M.shape[:-2]
    M = M.reshape(-1, 3, 3)
    r00, r11, r22 = M[:, 0, 0], M[:, 1, 1], M[:, 2, 2]
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([tr, r00, r11, r22], axis=-1), axis=-1)
    q = np.empty((M.shape[0], 4))
    with np.errstate(invalid="ignore", divide="ignore"):
        for case in range(4):
            sel = choice == case
            if not np.any(sel):
                continue
            m = M[sel]
            d = {
                0: 1.0 + m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2],
                1: 1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
                2: 1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
                3: 1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
            }[case]
            s = 0.5 * np.sqrt(d)  # the largest component, >= 1/2
            f = 0.25 / s
            wx = (m[:, 2, 1] - m[:, 1, 2]) * f
            wy = (m[:, 0, 2] - m[:, 2, 0]) * f
            wz = (m[:, 1, 0] - m[:, 0, 1]) * f
            xy = (m[:, 0, 1] + m[:, 1, 0]) * f
            xz = (m[:, 0, 2] + m[:, 2, 0]) * f
            yz = (m[:, 1, 2] + m[:, 2, 1]) * f
            if case == 0:
                q[sel] = np.stack([s, wx, wy, wz], axis=-1)
            elif case == 1:
                q[sel] = np.stack([wx, s, xy, xz], axis=-1)
            elif case == 2:
                q[sel] = np.stack([wy, xy, s, yz], axis=-1)
            else:
                q[sel] = np.stack([wz, xz, yz, s], axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    # Canonical sign: w >= 0, and for w == 0 the first non-zero of x, y, z positive.
    xyz = q[:, 1:]
    first_nz = np.argmax(xyz != 0.0, axis=-1)
    lead = xyz[np.arange(len(q)), first_nz]
    flip = (q[:, 0] < 0.0) | ((q[:, 0] == 0.0) & (lead < 0.0))
    q[flip] *= -1.0
    return q.reshape(*batch, 4)


def quat_to_rotvec(q: ArrayLike) -> Array:
    """Rotation vectors ``(..., 3)`` with norm in [0, pi] from unit quaternions (w, x, y, z)."""
    qq = _as_vectors(q, 4, "q")
    w = qq[..., 0]
    xyz = qq[..., 1:]
    sign = np.where(w < 0.0, -1.0, 1.0)  # q and -q are the same rotation; take the short one
    w = w * sign
    xyz = xyz * sign[..., None]
    s = np.linalg.norm(xyz, axis=-1)
    theta = 2.0 * np.arctan2(s, w)
    small = theta < SINC_SERIES_BELOW
    theta2 = theta * theta
    series = 2.0 + theta2 / 12.0 + 7.0 * theta2 * theta2 / 2880.0  # theta / sin(theta / 2)
    scale = np.where(small, series, theta / np.where(small, 1.0, s))
    return scale[..., None] * xyz


def so3_log(R: ArrayLike) -> Array:
    """Rotation vectors ``(..., 3)``, norm in [0, pi], of rotation matrices ``(..., 3, 3)``.

    Robust at the identity and at half turns: matrix -> quaternion (Shepperd) -> ``2 atan2``.
    At exactly pi the sign of the axis is the quaternion's canonical sign (see
    :func:`rotmat_to_quat`). ``R`` must be a rotation matrix; use :func:`so3_project` first for
    one that has drifted from orthogonality.
    """
    return quat_to_rotvec(rotmat_to_quat(R))


def so3_project(R: ArrayLike) -> Array:
    """Nearest rotation matrix (Frobenius norm) to each ``(..., 3, 3)`` matrix, by SVD."""
    M = _as_matrices(R, 3, "R")
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros_like(M)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


# --------------------------------------------------------------------------- SE(3)


def se3_exp(xi: ArrayLike) -> Array:
    """Rigid motions ``(..., 4, 4)`` from twists ``(..., 6)`` in (v, omega) order (Eq. 6).

    ``R = exp(omega)``, ``t = V v`` with ``V = I + b hat(omega) + c hat(omega)^2``.
    """
    x = _as_vectors(xi, 6, "xi")
    v, w = x[..., :3], x[..., 3:]
    theta, theta2 = _theta(w)
    a = _coef_a(theta, theta2)[..., None, None]
    b = _coef_b(theta, theta2)[..., None, None]
    c = _coef_c(theta, theta2)[..., None, None]
    W = hat_so3(w)
    W2 = W @ W
    out = np.zeros((*x.shape[:-1], 4, 4))
    out[..., :3, :3] = np.eye(3) + a * W + b * W2
    V = np.eye(3) + b * W + c * W2
    out[..., :3, 3] = np.einsum("...ij,...j->...i", V, v)
    out[..., 3, 3] = 1.0
    return out


def se3_log(g: ArrayLike) -> Array:
    """Twists ``(..., 6)`` in (v, omega) order of rigid motions ``(..., 4, 4)`` (Eq. 9-12).

    ``omega = log R`` (norm in [0, pi]) and ``v = V^-1 t`` with the closed form
    ``V^-1 = I - hat(omega)/2 + k hat(omega)^2``. ``R = I`` gives ``(t, 0)`` (Eq. 9).
    """
    G = _as_matrices(g, 4, "g")
    w = so3_log(G[..., :3, :3])
    theta, theta2 = _theta(w)
    k = _coef_k(theta, theta2)[..., None, None]
    W = hat_so3(w)
    Vinv = np.eye(3) - 0.5 * W + k * (W @ W)
    v = np.einsum("...ij,...j->...i", Vinv, G[..., :3, 3])
    return np.concatenate([v, w], axis=-1)


def se3_inverse(g: ArrayLike) -> Array:
    """Inverse ``[[R^T, -R^T t], [0, 1]]`` of rigid motions ``(..., 4, 4)``."""
    G = _as_matrices(g, 4, "g")
    Rt = np.swapaxes(G[..., :3, :3], -1, -2)
    out = np.zeros_like(G)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, G[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def se3_from_rt(R: ArrayLike, t: ArrayLike) -> Array:
    """Rigid motions ``(..., 4, 4)`` from rotations ``(..., 3, 3)`` and translations ``(..., 3)``."""
    RR = _as_matrices(R, 3, "R")
    tt = _as_vectors(t, 3, "t")
    batch = np.broadcast_shapes(RR.shape[:-2], tt.shape[:-1])
    out = np.zeros((*batch, 4, 4))
    out[..., :3, :3] = RR
    out[..., :3, 3] = tt
    out[..., 3, 3] = 1.0
    return out


def se3_adjoint(g: ArrayLike) -> Array:
    """Adjoint ``(..., 6, 6)`` of rigid motions, for twists in (v, omega) order (Eq. 25, 26).

    ``Ad_g xi = vee(g hat(xi) g^-1) = (R v + t x (R omega), R omega)``, i.e.
    ``[[R, hat(t) R], [0, R]]``.
    """
    G = _as_matrices(g, 4, "g")
    R = G[..., :3, :3]
    out = np.zeros((*G.shape[:-2], 6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., :3, 3:] = hat_so3(G[..., :3, 3]) @ R
    return out


def transform_points(g: ArrayLike, points: ArrayLike) -> Array:
    """Apply rigid motions ``(..., 4, 4)`` to points ``(..., 3)`` (broadcasting)."""
    G = _as_matrices(g, 4, "g")
    P = _as_vectors(points, 3, "points")
    return np.einsum("...ij,...j->...i", G[..., :3, :3], P) + G[..., :3, 3]


# --------------------------------------------------------------------------- Plücker lines


def plucker_from_point_direction(point: ArrayLike, direction: ArrayLike) -> tuple[Array, Array]:
    """Plücker lines ``(n, m)`` through ``point`` along ``direction`` (each ``(..., 3)``).

    ``n`` is the normalised direction and ``m = point x n``. A zero or non-finite direction is an
    error, since it defines no line.
    """
    p = _as_vectors(point, 3, "point")
    d = _as_vectors(direction, 3, "direction")
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    bad = ~np.isfinite(norm) | (norm == 0.0)
    if np.any(bad):
        idx = np.argwhere(bad[..., 0])[0]
        raise ValueError(f"direction at index {tuple(idx.tolist())} is zero or not finite")
    n = d / norm
    p, n = np.broadcast_arrays(p, n)
    return n, np.cross(p, n)


def plucker_from_points(p: ArrayLike, q: ArrayLike) -> tuple[Array, Array]:
    """Plücker lines ``(n, m)`` through two points ``p`` and ``q`` (each ``(..., 3)``), ``n``
    pointing from ``p`` to ``q``. Coincident points are an error."""
    pp = _as_vectors(p, 3, "p")
    qq = _as_vectors(q, 3, "q")
    return plucker_from_point_direction(pp, qq - pp)


def point_line_residual(points: ArrayLike, n: ArrayLike, m: ArrayLike) -> Array:
    """``X x n - m`` ``(..., 3)``: zero iff X lies on the line; its norm is the distance."""
    X = _as_vectors(points, 3, "points")
    return np.cross(X, _as_vectors(n, 3, "n")) - _as_vectors(m, 3, "m")


def point_line_distance(points: ArrayLike, n: ArrayLike, m: ArrayLike) -> Array:
    """Distance ``(...)`` from points to Plücker lines with unit direction ``n``."""
    return np.linalg.norm(point_line_residual(points, n, m), axis=-1)
