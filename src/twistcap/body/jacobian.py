"""The point Jacobian J_X of Section 3.4: how a point on a segment moves, to first order, under
an increment of every parameter (in the parametrisation of :func:`kinematics.apply_update`).

For a point ``X`` (world, current pose) on segment ``s``, every joint ``j`` that moves ``s``
contributes (``q_j``, ``a_j`` its current centre and world axes):

* root (v, omega):       ``Xdot = v + omega x X``             -> block ``[I, -hat(X)]``
* ball phi:              ``Xdot = phi x (X - q_j)``          -> block ``hat(q_j) - hat(X)`` (Eq. 20)
* saddle / revolute:     ``Xdot = theta a_j x (X - q_j)``    -> column ``a_j x (X - q_j)``

so ``Xdot = J_X delta`` with ``J_X`` of shape ``(3, n_dof)``, zero for joints that do not move
``s``. A skinned vertex moves with the weighted sum of its segments' Jacobians
(:func:`skinned_point_jacobian`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap.body.kinematics import Kinematics
from twistcap.body.skeleton import JointKind, Skeleton
from twistcap.lie import hat_so3

Array = NDArray[np.float64]


def point_jacobian(
    skeleton: Skeleton, kin: Kinematics, points_world: ArrayLike, segments: ArrayLike
) -> Array:
    """``(N, 3, n_dof)`` Jacobians of world points ``(N, 3)`` rigidly on ``segments`` ``(N,)``.

    ``kin`` is the forward kinematics of the current pose; ``points_world`` are the points at that
    pose.
    """
    X = np.asarray(points_world, dtype=np.float64)
    s = np.asarray(segments, dtype=np.int64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"points_world must be (N, 3), got {X.shape}")
    if s.shape != (X.shape[0],):
        raise ValueError(f"segments must be ({X.shape[0]},), got {s.shape}")
    if s.size and (s.min() < 0 or s.max() >= skeleton.n_joints):
        raise ValueError(
            f"segment indices must lie in [0, {skeleton.n_joints}), got {s.min()}..{s.max()}"
        )
    N = X.shape[0]
    out = np.zeros((N, 3, skeleton.n_dof))
    mask = skeleton.chain_mask[s]  # (N, J)
    Xhat = hat_so3(X)
    offsets = skeleton.dof_offsets
    for j, kind in enumerate(skeleton.kinds):
        rows = np.flatnonzero(mask[:, j])
        if rows.size == 0:
            continue
        o = offsets[j]
        k = JointKind(kind)
        if k is JointKind.ROOT:
            out[rows, :, o : o + 3] = np.eye(3)
            out[rows, :, o + 3 : o + 6] = -Xhat[rows]
        elif k is JointKind.BALL:
            qhat = hat_so3(kin.centres_world[j])
            out[rows, :, o : o + 3] = qhat - Xhat[rows]
        else:
            n_ax = 2 if k is JointKind.SADDLE else 1
            r = X[rows] - kin.centres_world[j]
            for a in range(n_ax):
                out[rows, :, o + a] = np.cross(kin.axes_world[j, a], r)
    return out


def skinned_point_jacobian(
    skeleton: Skeleton,
    kin: Kinematics,
    points_rest: ArrayLike,
    weights: ArrayLike,
) -> Array:
    """``(N, 3, n_dof)`` Jacobians of linear-blend-skinned points.

    ``points_rest`` ``(N, 3)`` are rest positions, ``weights`` ``(N, J)`` their skin weights
    (rows sum to one). ``X = sum_k w_k G_k X_rest``, so ``J_X = sum_k w_k J(G_k X_rest, k)``.
    """
    Xr = np.asarray(points_rest, dtype=np.float64)
    W = np.asarray(weights, dtype=np.float64)
    N = Xr.shape[0]
    out = np.zeros((N, 3, skeleton.n_dof))
    G = kin.G_world_segment
    for k in range(skeleton.n_joints):
        rows = np.flatnonzero(W[:, k] != 0.0)
        if rows.size == 0:
            continue
        Xk = Xr[rows] @ G[k, :3, :3].T + G[k, :3, 3]
        Jk = point_jacobian(skeleton, kin, Xk, np.full(rows.size, k))
        out[rows] += W[rows, k, None, None] * Jk
    return out
