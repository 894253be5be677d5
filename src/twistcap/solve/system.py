"""The linear system A Delta = b of the linearised point-on-line constraints (Eq. 16-22).

For a constraint "model point X on line (n, m)", linearising ``(X + J_X Delta) x n - m = 0`` gives
three equations of rank two, ``hat(n) J_X Delta = X x n - m``. Stacking all constraints (each
scaled by the square root of its weight) gives ``A Delta = b``.

Two ways to build and solve it, with the same result:

* :func:`normal_equations` never forms ``A``. Every joint block of ``J_X`` for a point on segment
  ``s`` has the form ``C_s - hat(X) D_s`` with ``C_s, D_s`` fixed per segment at the current pose
  (:func:`segment_forms`), and ``hat(n)^T hat(n) = I - n n^T``, so ``A^T A`` and ``A^T b`` are
  small products of per-segment(-pair) 3x3 moments of the constraints. A compiled loop gathers
  the moments in O(constraints); skinned points are exact (pairs of influences give the cross
  terms).
* :func:`dense_system` forms ``A`` (``3M x P``) and ``b`` explicitly, for QR
  (``numpy.linalg.lstsq``) and for tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from twistcap.body.kinematics import Kinematics
from twistcap.body.skeleton import JointKind, Skeleton
from twistcap.lie import hat_so3
from twistcap.solve.constraints import CorrespondenceError, LineConstraints

Array = NDArray[np.float64]
_ROOT, _BALL, _SADDLE = int(JointKind.ROOT), int(JointKind.BALL), int(JointKind.SADDLE)


def segment_forms(skeleton: Skeleton, kin: Kinematics) -> tuple[Array, Array]:
    """``(C, D)``, each ``(J, 3, P)``: the point Jacobian of a point ``X`` on segment ``s`` is
    ``C[s] - hat(X) D[s]``.

    root (v, omega): ``C = [I, 0]``, ``D = [0, I]``; ball joint: ``C = hat(q)``, ``D = I``;
    saddle or revolute axis ``a``: ``C = q x a``, ``D = a`` (``q``, ``a`` at the current pose).
    A segment is moved by its whole chain, so its forms hold the blocks of every ancestor joint.
    """
    J = skeleton.n_joints
    P = skeleton.n_dof
    C = np.zeros((J, 3, P))
    D = np.zeros((J, 3, P))
    _forms_kernel(
        skeleton.kinds, skeleton.dof_offsets, skeleton.parents,
        np.ascontiguousarray(kin.centres_world), np.ascontiguousarray(kin.axes_world), C, D,
    )  # fmt: skip
    return C, D


@numba.njit(cache=True)
def _forms_kernel(kinds, offsets, parents, q, axes, C, D):
    """Fill ``C``, ``D`` (zeros on entry) for :func:`segment_forms`: each joint's block, copied
    into the segment's own forms and those of all its descendants (walking up from each
    segment)."""
    for s in range(kinds.shape[0]):
        j = s
        while j >= 0:
            o = offsets[j]
            kind = kinds[j]
            if kind == _ROOT:  # (v, omega)
                for a in range(3):
                    C[s, a, o + a] = 1.0
                    D[s, a, o + 3 + a] = 1.0
            elif kind == _BALL:  # C = hat(q), D = I
                q0, q1, q2 = q[j, 0], q[j, 1], q[j, 2]
                C[s, 0, o + 1] = -q2
                C[s, 0, o + 2] = q1
                C[s, 1, o + 0] = q2
                C[s, 1, o + 2] = -q0
                C[s, 2, o + 0] = -q1
                C[s, 2, o + 1] = q0
                for a in range(3):
                    D[s, a, o + a] = 1.0
            else:  # saddle (two axes) or revolute (one): C = q x a, D = a
                n_axes = 2 if kind == _SADDLE else 1
                for k in range(n_axes):
                    a0, a1, a2 = axes[j, k, 0], axes[j, k, 1], axes[j, k, 2]
                    C[s, 0, o + k] = q[j, 1] * a2 - q[j, 2] * a1
                    C[s, 1, o + k] = q[j, 2] * a0 - q[j, 0] * a2
                    C[s, 2, o + k] = q[j, 0] * a1 - q[j, 1] * a0
                    D[s, 0, o + k] = a0
                    D[s, 1, o + k] = a1
                    D[s, 2, o + k] = a2
            j = parents[j]


@numba.njit(cache=True)
def _group_kernel(idx, n, m, w, slot, Pbar, cbar):
    """Per model point ``u``: ``Pbar[u] = sum_i w_i (I - n_i n_i^T)`` and
    ``cbar[u] = sum_i w_i n_i x m_i`` over its constraints ``i`` (``slot[i] = u``)."""
    for i in range(idx.shape[0]):
        u = slot[i]
        wi = w[i]
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        Pbar[u, 0, 0] += wi * (1.0 - n0 * n0)
        Pbar[u, 0, 1] -= wi * n0 * n1
        Pbar[u, 0, 2] -= wi * n0 * n2
        Pbar[u, 1, 1] += wi * (1.0 - n1 * n1)
        Pbar[u, 1, 2] -= wi * n1 * n2
        Pbar[u, 2, 2] += wi * (1.0 - n2 * n2)
        cbar[u, 0] += wi * (n1 * m[i, 2] - n2 * m[i, 1])
        cbar[u, 1] += wi * (n2 * m[i, 0] - n0 * m[i, 2])
        cbar[u, 2] += wi * (n0 * m[i, 1] - n1 * m[i, 0])
    _symmetrise(Pbar)


@numba.njit(cache=True)
def _group_plane_kernel(idx, n, m, t, w, slot, Pbar, cbar):
    """As :func:`_group_kernel` with the projector ``P_i = I - n_i n_i^T - t_i t_i^T`` (``t_i``
    the tangent, zero for a plain line) and ``cbar[u] = sum_i w_i P_i n_i x m_i``."""
    for i in range(idx.shape[0]):
        u = slot[i]
        wi = w[i]
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        t0, t1, t2 = t[i, 0], t[i, 1], t[i, 2]
        Pbar[u, 0, 0] += wi * (1.0 - n0 * n0 - t0 * t0)
        Pbar[u, 0, 1] -= wi * (n0 * n1 + t0 * t1)
        Pbar[u, 0, 2] -= wi * (n0 * n2 + t0 * t2)
        Pbar[u, 1, 1] += wi * (1.0 - n1 * n1 - t1 * t1)
        Pbar[u, 1, 2] -= wi * (n1 * n2 + t1 * t2)
        Pbar[u, 2, 2] += wi * (1.0 - n2 * n2 - t2 * t2)
        c0 = n1 * m[i, 2] - n2 * m[i, 1]
        c1 = n2 * m[i, 0] - n0 * m[i, 2]
        c2 = n0 * m[i, 1] - n1 * m[i, 0]
        tc = t0 * c0 + t1 * c1 + t2 * c2
        cbar[u, 0] += wi * (c0 - tc * t0)
        cbar[u, 1] += wi * (c1 - tc * t1)
        cbar[u, 2] += wi * (c2 - tc * t2)
    _symmetrise(Pbar)


@numba.njit(cache=True)
def _symmetrise(Pbar):
    for u in range(Pbar.shape[0]):
        Pbar[u, 1, 0] = Pbar[u, 0, 1]
        Pbar[u, 2, 0] = Pbar[u, 0, 2]
        Pbar[u, 2, 1] = Pbar[u, 1, 2]


@numba.njit(cache=True)
def _moments_kernel(G, pts, segs, wts, uid, Pbar, cbar, M0, M1, M2, me, mxe, Xout):
    """Accumulate the moments of every constrained model point.

    A point ``p`` with influences ``(s_k, w_k, X_k = G_{s_k} X_rest)`` and skinned position
    ``X = sum w_k X_k`` has, summed over its constraints, ``P = sum w_i P_i`` and
    ``sum w_i e_i = P X - sum w_i P_i n_i x m_i`` (``e_i`` the perpendicular error, see
    :func:`_group_kernel`). For each influence
    pair (k, l) with ``c = w_k w_l``: ``M0[s_k, s_l] += c P``, ``M1[s_k, s_l] += c P hat(X_l)``,
    ``M2[s_k, s_l] += c hat(X_k)^T P hat(X_l)``; for each k: ``me[s_k] += w_k sum e``,
    ``mxe[s_k] += w_k X_k x sum e``. ``Xout[u]`` receives the point's position.
    """
    K = segs.shape[1]
    Xk = np.empty((K, 3))
    H = np.empty((3, 3))
    HP = np.empty((3, 3))
    for u in range(uid.shape[0]):
        p = uid[u]
        X0 = 0.0
        X1 = 0.0
        X2 = 0.0
        r0, r1, r2 = pts[p, 0], pts[p, 1], pts[p, 2]
        for k in range(K):
            wk = wts[p, k]
            if wk == 0.0:
                continue
            s = segs[p, k]
            for a in range(3):
                Xk[k, a] = G[s, a, 0] * r0 + G[s, a, 1] * r1 + G[s, a, 2] * r2 + G[s, a, 3]
            X0 += wk * Xk[k, 0]
            X1 += wk * Xk[k, 1]
            X2 += wk * Xk[k, 2]
        Xout[u, 0] = X0
        Xout[u, 1] = X1
        Xout[u, 2] = X2
        P = Pbar[u]
        P00, P01, P02 = P[0, 0], P[0, 1], P[0, 2]
        P11, P12, P22 = P[1, 1], P[1, 2], P[2, 2]
        e0 = P00 * X0 + P01 * X1 + P02 * X2 - cbar[u, 0]
        e1 = P01 * X0 + P11 * X1 + P12 * X2 - cbar[u, 1]
        e2 = P02 * X0 + P12 * X1 + P22 * X2 - cbar[u, 2]
        for k in range(K):
            wk = wts[p, k]
            if wk == 0.0:
                continue
            sk = segs[p, k]
            xa, xb, xc = Xk[k, 0], Xk[k, 1], Xk[k, 2]
            me[sk, 0] += wk * e0
            me[sk, 1] += wk * e1
            me[sk, 2] += wk * e2
            mxe[sk, 0] += wk * (xb * e2 - xc * e1)
            mxe[sk, 1] += wk * (xc * e0 - xa * e2)
            mxe[sk, 2] += wk * (xa * e1 - xb * e0)
            _hat(Xk[k], H)
            # hat(X_k)^T P = -hat(X_k) P
            for a in range(3):
                for b in range(3):
                    HP[a, b] = -(H[a, 0] * P[0, b] + H[a, 1] * P[1, b] + H[a, 2] * P[2, b])
            for l in range(K):
                wl = wts[p, l]
                if wl == 0.0:
                    continue
                sl = segs[p, l]
                c = wk * wl
                _hat(Xk[l], H)
                for a in range(3):
                    for b in range(3):
                        PY = P[a, 0] * H[0, b] + P[a, 1] * H[1, b] + P[a, 2] * H[2, b]
                        HPY = HP[a, 0] * H[0, b] + HP[a, 1] * H[1, b] + HP[a, 2] * H[2, b]
                        M0[sk, a, sl, b] += c * P[a, b]
                        M1[sk, a, sl, b] += c * PY  # P hat(X_l)
                        M2[sk, a, sl, b] += c * HPY  # hat(X_k)^T P hat(X_l)


@numba.njit(cache=True)
def _hat(x, out):
    """``out = hat(x)`` for a 3-vector, in place."""
    out[0, 0] = 0.0
    out[0, 1] = -x[2]
    out[0, 2] = x[1]
    out[1, 0] = x[2]
    out[1, 1] = 0.0
    out[1, 2] = -x[0]
    out[2, 0] = -x[1]
    out[2, 1] = x[0]
    out[2, 2] = 0.0


@dataclass(frozen=True)
class GroupedLines:
    """Constraints summed per model point (they do not depend on the pose): ``point_ids`` ``(U,)``,
    ``Pbar`` ``(U, 3, 3)`` = sum of ``w (I - n n^T - t t^T)``, ``cbar`` ``(U, 3)`` = sum of
    ``w (I - t t^T) n x m`` (``t`` the tangent, or zero)."""

    point_ids: NDArray[np.int64]
    Pbar: Array
    cbar: Array
    slot: NDArray[np.int64]  # (M,) index into point_ids of each constraint


def _unique_points(
    point_index: NDArray[np.int64], n_points: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``np.unique(point_index, return_inverse=True)`` for indices into ``n_points`` points, by a
    table over the points instead of a sort: ``(uid (U,), slot (M,))``, ``uid`` sorted and
    ``uid[slot] == point_index``."""
    idx = np.asarray(point_index, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= n_points):
        bad = int(np.flatnonzero((idx < 0) | (idx >= n_points))[0])
        raise CorrespondenceError(
            f"constraint {bad} is about model point {idx[bad]}, outside [0, {n_points})"
        )
    used = np.zeros(n_points, dtype=np.bool_)
    used[idx] = True
    uid = np.flatnonzero(used)
    rank = np.cumsum(used, dtype=np.int64) - 1  # rank[p]: where point p sits in uid
    return uid.astype(np.int64), rank[idx]


def group_lines(lines: LineConstraints) -> GroupedLines:
    """Sum the constraints of each model point; cached on ``lines``."""
    cached = lines.__dict__.get("_grouped")
    if cached is not None:
        return cached
    uid, slot = _unique_points(lines.point_index, len(lines.points))
    Pbar = np.zeros((uid.size, 3, 3))
    cbar = np.zeros((uid.size, 3))
    if lines.tangent is None:  # plain lines: the experiments' path
        _group_kernel(lines.point_index, lines.n, lines.m, lines.weights, slot, Pbar, cbar)
    else:
        _group_plane_kernel(
            lines.point_index, lines.n, lines.m, lines.tangent, lines.weights, slot, Pbar, cbar
        )
    grouped = GroupedLines(uid.astype(np.int64), Pbar, cbar, slot)
    lines.__dict__["_grouped"] = grouped  # frozen dataclass: cache beside the fields
    return grouped


@dataclass(frozen=True)
class NormalEquations:
    """``A^T A`` ``(P, P)``, ``A^T b`` ``(P,)``, and the constraints' point-line distances
    ``(M,)`` at the linearisation point (metres)."""

    AtA: Array
    Atb: Array
    distances: Array


def normal_equations(
    skeleton: Skeleton, kin: Kinematics, lines: LineConstraints
) -> NormalEquations:
    """``A^T A`` and ``A^T b`` from per-segment moments (see the module docstring)."""
    J = skeleton.n_joints
    P = skeleton.n_dof
    pts = lines.points
    pts.check_segments(J)
    M0 = np.zeros((J, 3, J, 3))
    M1 = np.zeros((J, 3, J, 3))
    M2 = np.zeros((J, 3, J, 3))
    me = np.zeros((J, 3))
    mxe = np.zeros((J, 3))
    G = np.ascontiguousarray(kin.G_world_segment)
    grouped = group_lines(lines)
    X = np.empty((grouped.point_ids.size, 3))
    _moments_kernel(
        G, pts.points_rest, pts.segments, pts.weights,
        grouped.point_ids, grouped.Pbar, grouped.cbar, M0, M1, M2, me, mxe, X,
    )  # fmt: skip
    dist = np.empty(len(lines))
    _distances(X, grouped.slot, lines, dist)
    C, D = segment_forms(skeleton, kin)
    Cf = C.reshape(3 * J, P)
    Df = D.reshape(3 * J, P)
    M0f, M1f, M2f = (x.reshape(3 * J, 3 * J) for x in (M0, M1, M2))
    mixed = Cf.T @ M1f @ Df
    AtA = Cf.T @ M0f @ Cf + Df.T @ M2f @ Df - mixed - mixed.T
    AtA = 0.5 * (AtA + AtA.T)
    Atb = -(Cf.T @ me.ravel()) - Df.T @ mxe.ravel()
    return NormalEquations(AtA, Atb, dist)


def constraint_jacobians(skeleton: Skeleton, kin: Kinematics, lines: LineConstraints) -> Array:
    """``(M, 3, P)`` exact Jacobians of the constrained model points (skinned points included)."""
    C, D = segment_forms(skeleton, kin)
    pts = lines.points
    idx = lines.point_index
    segs = pts.segments[idx]
    wts = pts.weights[idx]
    G = kin.G_world_segment
    out = np.zeros((len(lines), 3, skeleton.n_dof))
    for k in range(segs.shape[1]):
        s = segs[:, k]
        Xk = np.einsum("nab,nb->na", G[s, :3, :3], pts.points_rest[idx]) + G[s, :3, 3]
        Jk = C[s] - hat_so3(Xk) @ D[s]
        out += wts[:, k, None, None] * Jk
    return out


def dense_system(
    skeleton: Skeleton, kin: Kinematics, lines: LineConstraints
) -> tuple[Array, Array]:
    """``A`` ``(3M, P)`` and ``b`` ``(3M,)``, rows scaled by the square roots of the weights; a
    constraint with a tangent ``t`` has its rows projected off ``s = t x n`` (rank one)."""
    Jx = constraint_jacobians(skeleton, kin, lines)
    X = lines.points.positions(kin)[lines.point_index]
    nhat = hat_so3(lines.n)
    s = np.cross(lines.tangents(), lines.n)
    R = np.eye(3) - s[:, :, None] * s[:, None, :]
    sw = np.sqrt(lines.weights)[:, None]
    A = (R @ nhat @ Jx) * sw[:, :, None]
    b = np.einsum("mab,mb->ma", R, np.cross(X, lines.n) - lines.m) * sw
    return A.reshape(-1, skeleton.n_dof), b.ravel()


@numba.njit(cache=True)
def _positions_kernel(G, pts, segs, wts, uid, out):
    """``out[u]``: skinned world position of model point ``uid[u]``."""
    for u in range(uid.shape[0]):
        p = uid[u]
        X0 = 0.0
        X1 = 0.0
        X2 = 0.0
        r0, r1, r2 = pts[p, 0], pts[p, 1], pts[p, 2]
        for k in range(segs.shape[1]):
            wk = wts[p, k]
            if wk == 0.0:
                continue
            s = segs[p, k]
            X0 += wk * (G[s, 0, 0] * r0 + G[s, 0, 1] * r1 + G[s, 0, 2] * r2 + G[s, 0, 3])
            X1 += wk * (G[s, 1, 0] * r0 + G[s, 1, 1] * r1 + G[s, 1, 2] * r2 + G[s, 1, 3])
            X2 += wk * (G[s, 2, 0] * r0 + G[s, 2, 1] * r1 + G[s, 2, 2] * r2 + G[s, 2, 3])
        out[u, 0] = X0
        out[u, 1] = X1
        out[u, 2] = X2


@numba.njit(cache=True)
def _line_distances_kernel(X, slot, n, m, out):
    """``out[i] = |X[slot[i]] x n[i] - m[i]|``: the distance to the line."""
    for i in range(slot.shape[0]):
        u = slot[i]
        x0, x1, x2 = X[u, 0], X[u, 1], X[u, 2]
        d0 = x1 * n[i, 2] - x2 * n[i, 1] - m[i, 0]
        d1 = x2 * n[i, 0] - x0 * n[i, 2] - m[i, 1]
        d2 = x0 * n[i, 1] - x1 * n[i, 0] - m[i, 2]
        out[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@numba.njit(cache=True)
def _plane_distances_kernel(X, slot, n, m, t, out):
    """``out[i] = |(I - s s^T)(X[slot[i]] x n[i] - m[i])|`` with ``s = t[i] x n[i]``: the
    distance to the plane of the line and its tangent ``t[i]``, or to the line where ``t[i]`` is
    zero (``X x n - m`` is the perpendicular error turned a quarter about ``n``, so the tangent's
    part lies along ``t x n``)."""
    for i in range(slot.shape[0]):
        u = slot[i]
        x0, x1, x2 = X[u, 0], X[u, 1], X[u, 2]
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        d0 = x1 * n2 - x2 * n1 - m[i, 0]
        d1 = x2 * n0 - x0 * n2 - m[i, 1]
        d2 = x0 * n1 - x1 * n0 - m[i, 2]
        t0, t1, t2 = t[i, 0], t[i, 1], t[i, 2]
        s0 = t1 * n2 - t2 * n1
        s1 = t2 * n0 - t0 * n2
        s2 = t0 * n1 - t1 * n0
        sd = s0 * d0 + s1 * d1 + s2 * d2
        d0 -= sd * s0
        d1 -= sd * s1
        d2 -= sd * s2
        out[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


def _distances(X: Array, slot: NDArray[np.int64], lines: LineConstraints, out: Array) -> None:
    """``out`` ``(M,)``: each constraint's distance, to its line or to its plane (the rays-only
    kernel when no constraint has a tangent: the experiments' hot path)."""
    if lines.tangent is None:
        _line_distances_kernel(X, slot, lines.n, lines.m, out)
    else:
        _plane_distances_kernel(X, slot, lines.n, lines.m, lines.tangent, out)


def point_line_distances(kin: Kinematics, lines: LineConstraints) -> Array:
    """``(M,)`` distances of the constrained model points to their lines at the pose of ``kin``."""
    pts = lines.points
    grouped = group_lines(lines)
    X = np.empty((grouped.point_ids.size, 3))
    _positions_kernel(
        np.ascontiguousarray(kin.G_world_segment), pts.points_rest, pts.segments, pts.weights,
        grouped.point_ids, X,
    )  # fmt: skip
    out = np.empty(len(lines))
    _distances(X, grouped.slot, lines, out)
    return out
