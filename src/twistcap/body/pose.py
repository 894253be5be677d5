"""The pose of a skeleton: the root's rigid motion, each ball joint's rotation, and the saddle and
revolute angles; with conversion to and from one flat parameter vector.

Parameters are *absolute* with respect to the rest pose:

* ``root``: ``(4, 4)`` rigid motion ``g_root`` applied to the whole rest body (world frame).
* ``rotations``: ``(J, 3, 3)``; for a ball joint ``j``, ``R_j`` is its rotation about its rest
  centre in its own (body) frame, i.e. the rest world axes carried by its parents. Identity for
  joints of other kinds.
* ``angles``: ``(J, 2)``; ``(theta1, theta2)`` of a saddle joint, ``theta`` (first column) of a
  revolute joint; zero elsewhere. Radians, unbounded (values beyond 2 pi are kept, as in the
  paper's Fig. 6).

The flat vector (length ``skeleton.n_dof``) follows the joint order; per joint: root twist
``log(g_root)`` in (v, omega) order (6), ball rotation vector ``log(R_j)`` (3), saddle angles (2),
revolute angle (1). :meth:`Skeleton.dof_labels` names each entry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie
from twistcap.body.skeleton import JointKind, Skeleton

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Pose:
    """Absolute pose of a skeleton with ``J`` joints (see the module docstring)."""

    root: Array
    rotations: Array
    angles: Array

    def __post_init__(self) -> None:
        root = np.asarray(self.root, dtype=np.float64)
        rot = np.asarray(self.rotations, dtype=np.float64)
        ang = np.asarray(self.angles, dtype=np.float64)
        if root.shape != (4, 4):
            raise ValueError(f"Pose.root must be (4, 4), got {root.shape}")
        if rot.ndim != 3 or rot.shape[1:] != (3, 3):
            raise ValueError(f"Pose.rotations must be (J, 3, 3), got {rot.shape}")
        if ang.shape != (rot.shape[0], 2):
            raise ValueError(
                f"Pose.angles must be (J, 2) for the J = {rot.shape[0]} joints of "
                f"Pose.rotations, got {ang.shape}"
            )
        for name, arr in (("root", root), ("rotations", rot), ("angles", ang)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Pose.{name} holds NaN or infinite values")
        # rotations (orthonormal, det +1, to well above rounding) and a rigid root
        if lie.first_non_rotation(root[None, :3, :3]) >= 0:
            raise ValueError("Pose.root is not a rotation (orthonormal, det +1)")
        bad = lie.first_non_rotation(rot)
        if bad >= 0:
            raise ValueError(f"Pose.rotations[{bad}] is not a rotation (orthonormal, det +1)")
        if np.any(root[3] != (0.0, 0.0, 0.0, 1.0)):
            raise ValueError(f"Pose.root's last row must be 0 0 0 1, got {root[3]}")
        object.__setattr__(self, "root", root)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "angles", ang)

    @property
    def n_joints(self) -> int:
        return self.rotations.shape[0]

    @classmethod
    def identity(cls, skeleton: Skeleton) -> Pose:
        """The rest pose."""
        J = skeleton.n_joints
        return cls(np.eye(4), np.tile(np.eye(3), (J, 1, 1)), np.zeros((J, 2)))

    def replace(
        self,
        root: ArrayLike | None = None,
        rotations: ArrayLike | None = None,
        angles: ArrayLike | None = None,
    ) -> Pose:
        """A copy with the parts given replaced (checked as a new pose is)."""
        return Pose(
            self.root if root is None else np.asarray(root, dtype=np.float64),
            self.rotations if rotations is None else np.asarray(rotations, dtype=np.float64),
            self.angles if angles is None else np.asarray(angles, dtype=np.float64),
        )

    def to_vector(self, skeleton: Skeleton) -> Array:
        """Flat parameter vector ``(n_dof,)`` (see the module docstring)."""
        check_pose(skeleton, self)
        out = np.zeros(skeleton.n_dof)
        offsets = skeleton.dof_offsets
        rotvecs = lie.so3_log(self.rotations)
        for j, kind in enumerate(skeleton.kinds):
            o = offsets[j]
            k = JointKind(kind)
            if k is JointKind.ROOT:
                out[o : o + 6] = lie.se3_log(self.root)
            elif k is JointKind.BALL:
                out[o : o + 3] = rotvecs[j]
            elif k is JointKind.SADDLE:
                out[o : o + 2] = self.angles[j]
            else:
                out[o] = self.angles[j, 0]
        return out

    @classmethod
    def from_vector(cls, skeleton: Skeleton, params: ArrayLike) -> Pose:
        """Inverse of :meth:`to_vector`. Rotation vectors of any length are accepted."""
        p = np.asarray(params, dtype=np.float64)
        if p.shape != (skeleton.n_dof,):
            raise ValueError(
                f"the parameter vector must have shape ({skeleton.n_dof},), got {p.shape}"
            )
        if not np.all(np.isfinite(p)):
            bad = np.flatnonzero(~np.isfinite(p))[0]
            raise ValueError(f"parameter {skeleton.dof_labels()[bad]!r} is NaN or infinite")
        pose = cls.identity(skeleton)
        root = pose.root
        rot = pose.rotations.copy()
        ang = pose.angles.copy()
        offsets = skeleton.dof_offsets
        for j, kind in enumerate(skeleton.kinds):
            o = offsets[j]
            k = JointKind(kind)
            if k is JointKind.ROOT:
                root = lie.se3_exp(p[o : o + 6])
            elif k is JointKind.BALL:
                rot[j] = lie.so3_exp(p[o : o + 3])
            elif k is JointKind.SADDLE:
                ang[j] = p[o : o + 2]
            else:
                ang[j, 0] = p[o]
        return cls(root, rot, ang)


def check_pose(skeleton: Skeleton, pose: Pose) -> None:
    """``ValueError`` unless ``pose`` is a pose of ``skeleton`` (as many joints)."""
    if pose.n_joints != skeleton.n_joints:
        raise ValueError(
            f"the pose has {pose.n_joints} joints but the skeleton has {skeleton.n_joints}"
        )
