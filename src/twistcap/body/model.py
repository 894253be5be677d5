"""The articulated, skinned body model: a skeleton and a surface mesh that rides on it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.kinematics import Kinematics, forward_kinematics
from twistcap.body.pose import Pose
from twistcap.body.skeleton import Skeleton
from twistcap.body.skinning import SkinnedMesh, skin_vertices

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BodyModel:
    """A skeleton with its skinned mesh. ``meta`` carries free-form facts from the model file
    (name, source, licence, units)."""

    name: str
    skeleton: Skeleton
    mesh: SkinnedMesh
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.mesh.weights.shape[1] != self.skeleton.n_joints:
            raise ValueError(
                f"model {self.name!r}: the skin weights have {self.mesh.weights.shape[1]} columns "
                f"but the skeleton has {self.skeleton.n_joints} joints"
            )

    def rest_pose(self) -> Pose:
        """The pose in which the mesh is the rest mesh (every joint at zero)."""
        return Pose.identity(self.skeleton)

    def kinematics(self, pose: Pose) -> Kinematics:
        """Forward kinematics of ``pose``: segment motions, joint centres and axes in the
        world."""
        return forward_kinematics(self.skeleton, pose)

    def vertices(self, pose: Pose) -> Array:
        """``(V, 3)`` posed mesh vertices."""
        return skin_vertices(self.kinematics(pose), self.mesh)

    def joint_centres(self, pose: Pose) -> Array:
        """``(J, 3)`` posed joint centres."""
        return self.kinematics(pose).centres_world

    @property
    def height(self) -> float:
        """Extent of the rest mesh along world z, metres."""
        z = self.mesh.vertices_rest[:, 2]
        return float(z.max() - z.min())
