"""Forward kinematics by the product of exponentials (Eq. 15), and the pose update that the
point Jacobian (``jacobian.py``) linearises.

Each joint's local motion is a rotation about its rest centre ``q_j`` in rest world coordinates,
``M_j = [[R_j, q_j - R_j q_j], [0, 1]]`` (the root's is ``g_root``), and the world motion of
segment ``j`` is ``G_j = G_parent(j) M_j``. A rest point ``X`` on segment ``j`` is at ``G_j X``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie
from twistcap.body.pose import Pose, _check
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


def forward_kinematics(skeleton: Skeleton, pose: Pose) -> Kinematics:
    """World motions, joint centres and current joint axes at ``pose``."""
    _check(skeleton, pose)
    J = skeleton.n_joints
    q = skeleton.centres_rest
    R_local = local_rotations(skeleton, pose)
    M = np.zeros((J, 4, 4))
    M[:, :3, :3] = R_local
    M[:, :3, 3] = q - np.einsum("jab,jb->ja", R_local, q)
    M[:, 3, 3] = 1.0
    G = np.empty((J, 4, 4))
    parents = skeleton.parents
    for j in range(J):
        if parents[j] < 0:
            G[j] = pose.root
        else:
            G[j] = G[parents[j]] @ M[j]
    centres = np.einsum("jab,jb->ja", G[:, :3, :3], q) + G[:, :3, 3]

    axes = np.zeros((J, 2, 3))
    kinds = skeleton.kinds
    hinge = np.flatnonzero((kinds == JointKind.REVOLUTE) | (kinds == JointKind.SADDLE))
    if hinge.size:
        R_parent = G[parents[hinge], :3, :3]
        axes[hinge, 0] = np.einsum("jab,jb->ja", R_parent, skeleton.axes_rest[hinge, 0])
    sad = np.flatnonzero(kinds == JointKind.SADDLE)
    if sad.size:
        # the second axis is carried by the first rotation
        R1 = lie.so3_exp(skeleton.axes_rest[sad, 0] * pose.angles[sad, :1])
        a2 = np.einsum("jab,jb->ja", R1, skeleton.axes_rest[sad, 1])
        axes[sad, 1] = np.einsum("jab,jb->ja", G[parents[sad], :3, :3], a2)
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
    offsets = skeleton.dof_offsets
    kinds = skeleton.kinds
    rot = pose.rotations.copy()
    ang = pose.angles.copy()
    root = pose.root
    for j in np.flatnonzero(kinds == JointKind.ROOT):
        root = lie.se3_exp(d[offsets[j] : offsets[j] + 6]) @ pose.root
    ball = np.flatnonzero(kinds == JointKind.BALL)
    if ball.size:
        phi = d[offsets[ball][:, None] + np.arange(3)]  # (n_ball, 3) world-frame
        R_parent = kin.G_world_segment[skeleton.parents[ball], :3, :3]
        phi_body = np.einsum("jba,jb->ja", R_parent, phi)  # R_parent^T phi (Eq. 27)
        rot[ball] = lie.so3_exp(phi_body) @ rot[ball]
    sad = np.flatnonzero(kinds == JointKind.SADDLE)
    ang[sad] += d[offsets[sad][:, None] + np.arange(2)]
    rev = np.flatnonzero(kinds == JointKind.REVOLUTE)
    ang[rev, 0] += d[offsets[rev]]
    return Pose(root, rot, ang)
