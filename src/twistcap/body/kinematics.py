"""Forward kinematics by the product of exponentials (Eq. 15), and the pose update that the
point Jacobian (``jacobian.py``) linearises.

Each joint's local motion is a rotation about its rest centre ``q_j`` in rest world coordinates,
``M_j = [[R_j, q_j - R_j q_j], [0, 1]]`` (the root's is ``g_root``), and the world motion of
segment ``j`` is ``G_j = G_parent(j) M_j``. A rest point ``X`` on segment ``j`` is at ``G_j X``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie
from twistcap.body.pose import Pose, check_pose
from twistcap.body.skeleton import JointKind, Skeleton

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of one pose.

    Attributes:
        G_world_segment: ``(J, 4, 4)`` world motion of each segment from the rest pose.
        centres_world: ``(J, 3)`` joint centres at the pose.
        axes_world: ``(J, 2, 3)`` current world axes of saddle (both) and revolute (first)
            joints, moved by every rotation above them in the chain (zero elsewhere).
    """

    G_world_segment: Array
    centres_world: Array
    axes_world: Array


def local_rotations(skeleton: Skeleton, pose: Pose) -> Array:
    """``(J, 3, 3)`` rotation of each joint in its own frame (identity for the root)."""
    R = pose.rotations.copy()
    kinds = skeleton.kinds
    rev = kinds == JointKind.REVOLUTE
    sad = kinds == JointKind.SADDLE
    ax = skeleton.axes_rest
    if np.any(rev):
        R[rev] = lie.so3_exp(ax[rev, 0] * pose.angles[rev, :1])
    if np.any(sad):
        R1 = lie.so3_exp(ax[sad, 0] * pose.angles[sad, :1])
        R2 = lie.so3_exp(ax[sad, 1] * pose.angles[sad, 1:])
        R[sad] = R1 @ R2
    R[kinds == JointKind.ROOT] = np.eye(3)
    return R


# the joint kinds as plain integers for the compiled kernels
_ROOT, _BALL = int(JointKind.ROOT), int(JointKind.BALL)
_SADDLE, _REVOLUTE = int(JointKind.SADDLE), int(JointKind.REVOLUTE)


@numba.njit(cache=True, nogil=True)
def _fk_kernel(parents, kinds, q, axes_rest, root, rotations, angles, G, centres, axes):
    """:func:`forward_kinematics` for joints in topological order: fills ``G`` ``(J, 4, 4)``,
    ``centres`` ``(J, 3)`` and ``axes`` ``(J, 2, 3)`` (zeroed by the caller)."""
    R = np.empty((3, 3))
    R1 = np.empty((1, 3, 3))
    R2 = np.empty((1, 3, 3))
    phi = np.empty((1, 3))
    t = np.empty(3)
    a2 = np.empty(3)
    for j in range(parents.shape[0]):
        p = parents[j]
        k = kinds[j]
        if p < 0:
            G[j] = root
        else:
            # the joint's local rotation R, and M_j = [[R, q - R q], [0, 1]]
            if k == _BALL:
                R[:, :] = rotations[j]
            elif k == _REVOLUTE or k == _SADDLE:
                phi[0] = axes_rest[j, 0] * angles[j, 0]
                lie._so3_exp_kernel(phi, R1)
                if k == _SADDLE:
                    phi[0] = axes_rest[j, 1] * angles[j, 1]
                    lie._so3_exp_kernel(phi, R2)
                    for a in range(3):
                        for b in range(3):
                            R[a, b] = R1[0, a, 0] * R2[0, 0, b] + R1[0, a, 1] * R2[0, 1, b]
                            R[a, b] += R1[0, a, 2] * R2[0, 2, b]
                else:
                    R[:, :] = R1[0]
            else:
                R[:, :] = 0.0
                R[0, 0] = R[1, 1] = R[2, 2] = 1.0
            for a in range(3):
                t[a] = q[j, a] - (R[a, 0] * q[j, 0] + R[a, 1] * q[j, 1] + R[a, 2] * q[j, 2])
            # G_j = G_parent M_j
            for a in range(3):
                for b in range(3):
                    G[j, a, b] = G[p, a, 0] * R[0, b] + G[p, a, 1] * R[1, b] + G[p, a, 2] * R[2, b]
                G[j, a, 3] = G[p, a, 0] * t[0] + G[p, a, 1] * t[1] + G[p, a, 2] * t[2] + G[p, a, 3]
                G[j, 3, a] = 0.0
            G[j, 3, 3] = 1.0
            # current world axes: the first moved by the parent, the second also by the first
            if k == _REVOLUTE or k == _SADDLE:
                for a in range(3):
                    axes[j, 0, a] = (
                        G[p, a, 0] * axes_rest[j, 0, 0]
                        + G[p, a, 1] * axes_rest[j, 0, 1]
                        + G[p, a, 2] * axes_rest[j, 0, 2]
                    )
            if k == _SADDLE:
                for a in range(3):
                    a2[a] = (
                        R1[0, a, 0] * axes_rest[j, 1, 0]
                        + R1[0, a, 1] * axes_rest[j, 1, 1]
                        + R1[0, a, 2] * axes_rest[j, 1, 2]
                    )
                for a in range(3):
                    axes[j, 1, a] = G[p, a, 0] * a2[0] + G[p, a, 1] * a2[1] + G[p, a, 2] * a2[2]
        for a in range(3):
            centres[j, a] = (
                G[j, a, 0] * q[j, 0] + G[j, a, 1] * q[j, 1] + G[j, a, 2] * q[j, 2] + G[j, a, 3]
            )


def forward_kinematics(skeleton: Skeleton, pose: Pose) -> Kinematics:
    """World motions, joint centres and current joint axes at ``pose`` (compiled; the product
    of exponentials of the module docstring)."""
    check_pose(skeleton, pose)
    J = skeleton.n_joints
    G = np.empty((J, 4, 4))
    centres = np.empty((J, 3))
    axes = np.zeros((J, 2, 3))
    _fk_kernel(
        skeleton.parents, skeleton.kinds, skeleton.centres_rest, skeleton.axes_rest,
        np.ascontiguousarray(pose.root, dtype=np.float64),
        np.ascontiguousarray(pose.rotations, dtype=np.float64),
        np.ascontiguousarray(pose.angles, dtype=np.float64), G, centres, axes,
    )  # fmt: skip
    return Kinematics(G, centres, axes)


def transform_rest_points(kin: Kinematics, points_rest: ArrayLike, segments: ArrayLike) -> Array:
    """Rest points ``(N, 3)`` rigidly attached to ``segments`` ``(N,)`` moved to the pose."""
    X = np.asarray(points_rest, dtype=np.float64)
    s = np.asarray(segments, dtype=np.int64)
    G = kin.G_world_segment[s]
    return np.einsum("nab,nb->na", G[:, :3, :3], X) + G[:, :3, 3]


def apply_update(
    skeleton: Skeleton, pose: Pose, delta: ArrayLike, kin: Kinematics | None = None
) -> Pose:
    """Apply an increment ``delta`` ``(n_dof,)`` in the parametrisation of the point Jacobian.

    * root: ``delta = (v, omega)`` is a world-frame twist, ``g_root <- exp(delta) g_root``;
    * ball joint: ``delta = phi`` is a world-frame rotation vector about the joint's current
      centre; in the joint's own frame it is ``R_parent^T phi`` (Eq. 27), so
      ``R_j <- exp(R_parent^T phi) R_j``;
    * saddle and revolute joints: the angles add (Eq. 24).

    ``kin`` may pass the forward kinematics of ``pose`` when the caller has it already.
    """
    d = np.asarray(delta, dtype=np.float64)
    if d.shape != (skeleton.n_dof,):
        raise ValueError(f"delta must have shape ({skeleton.n_dof},), got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("delta holds NaN or infinite values")
    if kin is None:
        kin = forward_kinematics(skeleton, pose)
    root = pose.root.copy()
    rot = pose.rotations.copy()
    ang = pose.angles.copy()
    _update_kernel(
        skeleton.kinds, skeleton.parents, skeleton.dof_offsets, kin.G_world_segment, d,
        root, rot, ang,
    )  # fmt: skip
    return Pose(root, rot, ang)


@numba.njit(cache=True, nogil=True)
def _update_kernel(kinds, parents, offsets, G, d, root, rot, ang):
    """:func:`apply_update` in place on copies of the pose's ``root``, ``rot`` and ``ang``."""
    phi = np.empty((1, 3))
    E = np.empty((1, 3, 3))
    old = np.empty((4, 4))
    for j in range(kinds.shape[0]):
        k = kinds[j]
        o = offsets[j]
        if k == _ROOT:
            # g_root <- exp(xi) g_root, exp(xi) = [[exp(w), V v], [0, 1]] with
            # V v = v + b (w x v) + c (w x (w x v))
            v0, v1, v2 = d[o], d[o + 1], d[o + 2]
            w0, w1, w2 = d[o + 3], d[o + 4], d[o + 5]
            phi[0, 0], phi[0, 1], phi[0, 2] = w0, w1, w2
            lie._so3_exp_kernel(phi, E)
            theta = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            b = lie._b_s(theta)
            c = lie._c_s(theta)
            x0, x1, x2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0  # w x v
            y0, y1, y2 = w1 * x2 - w2 * x1, w2 * x0 - w0 * x2, w0 * x1 - w1 * x0  # w x (w x v)
            t0 = v0 + b * x0 + c * y0
            t1 = v1 + b * x1 + c * y1
            t2 = v2 + b * x2 + c * y2
            old[:, :] = root
            for a in range(3):
                for col in range(4):
                    root[a, col] = E[0, a, 0] * old[0, col] + E[0, a, 1] * old[1, col]
                    root[a, col] += E[0, a, 2] * old[2, col]
                root[a, 3] += (t0, t1, t2)[a]
        elif k == _BALL:
            # the world-frame rotation vector in the joint's own frame, R_parent^T phi (Eq. 27)
            p = parents[j]
            for a in range(3):
                phi[0, a] = G[p, 0, a] * d[o] + G[p, 1, a] * d[o + 1] + G[p, 2, a] * d[o + 2]
            lie._so3_exp_kernel(phi, E)
            old[:3, :3] = rot[j]
            for a in range(3):
                for col in range(3):
                    rot[j, a, col] = (
                        E[0, a, 0] * old[0, col]
                        + E[0, a, 1] * old[1, col]
                        + E[0, a, 2] * old[2, col]
                    )
        elif k == _SADDLE:
            ang[j, 0] += d[o]
            ang[j, 1] += d[o + 1]
        elif k == _REVOLUTE:
            ang[j, 0] += d[o]
