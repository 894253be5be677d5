"""The skinned surface mesh and linear blend skinning.

A vertex follows the weighted blend of its segments' world motions,
``X = sum_k w_k G_k X_rest``; rigid attachment is the case of one weight equal to 1. The blend is
computed on the *displacements* ``G_k - I`` so that the rest pose returns the rest mesh exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.body.kinematics import Kinematics

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SkinnedMesh:
    """A triangle mesh with skin weights.

    Attributes:
        vertices_rest: ``(V, 3)`` rest positions, world frame, metres.
        faces: ``(F, 3)`` vertex indices per triangle, counter-clockwise seen from outside.
        weights: ``(V, J)`` skin weights per segment; each row sums to one.
    """

    vertices_rest: Array
    faces: NDArray[np.int64]
    weights: Array

    @property
    def n_vertices(self) -> int:
        return self.vertices_rest.shape[0]

    @property
    def dominant_segment(self) -> NDArray[np.int64]:
        """``(V,)`` the segment with the largest weight for each vertex."""
        return np.argmax(self.weights, axis=1).astype(np.int64)


def skin_vertices(kin: Kinematics, mesh: SkinnedMesh) -> Array:
    """``(V, 3)`` world positions of the mesh vertices at the pose of ``kin``."""
    G = kin.G_world_segment
    J = G.shape[0]
    if mesh.weights.shape[1] != J:
        raise ValueError(f"the mesh has weights for {mesh.weights.shape[1]} segments, the pose {J}")
    D = (G[:, :3, :] - np.eye(4)[:3]).reshape(J, 12)
    A = (mesh.weights @ D).reshape(-1, 3, 4)
    X = mesh.vertices_rest
    return X + np.einsum("vab,vb->va", A[:, :, :3], X) + A[:, :, 3]
