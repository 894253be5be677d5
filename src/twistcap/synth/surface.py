"""A surface the tracker's model cannot reproduce, for the studio to render: the default human's
full mesh (13,380 vertices where the tracker fits about 4,000), with soft tissue that lags
behind the bones and wobbles, and clothing whose thickness varies along each limb and over time.

Soft tissue: each segment's flesh is a damped spring (:data:`TISSUE_HZ`, :data:`TISSUE_DAMPING`)
driven by the acceleration of the segment's centre, so that it lags when the segment speeds up
and rings after a landing; a vertex moves by its segment's spring times its softness (the
segment's gain, :data:`TISSUE_GAIN`, times its distance from the bone over the segment's
largest), blended over its skin weights, at most :data:`TISSUE_MAX_M`.

Clothing: each vertex moves out along its normal by a thickness: the segment's
(:data:`CLOTHING_M`) times ``1 + 0.5 sin`` along the bone (1.5 waves, a phase per segment)
times ``1 + 0.2 sin`` in time (0.4 Hz): folds and a sleeve that rides up and down.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose

Array = NDArray[np.float64]

TISSUE_HZ = 6.0  # the flesh's natural frequency
TISSUE_DAMPING = 0.25  # its damping ratio
TISSUE_MAX_M = 0.03
TISSUE_GAIN = {"Hips": 0.8, "LowerBack": 0.8, "Spine": 0.5, "LeftArm": 1.0, "RightArm": 1.0,
               "LeftForeArm": 0.4, "RightForeArm": 0.4, "LeftUpLeg": 1.0, "RightUpLeg": 1.0,
               "LeftLeg": 0.6, "RightLeg": 0.6}  # fmt: skip
CLOTHING_M = {"Hips": 0.012, "LowerBack": 0.014, "Spine": 0.016, "LeftArm": 0.010,
              "RightArm": 0.010, "LeftForeArm": 0.006, "RightForeArm": 0.006, "LeftUpLeg": 0.010,
              "RightUpLeg": 0.010, "LeftLeg": 0.012, "RightLeg": 0.012, "LeftFoot": 0.005,
              "RightFoot": 0.005}  # fmt: skip  # a shirt, trousers and shoes
FOLD_WAVES = 1.5
FOLD_SHARE, BREATH_SHARE, BREATH_HZ = 0.5, 0.2, 0.4


class ClothedSurface:
    """The full mesh of ``model`` at ``poses`` (a motion at ``fps``) with soft tissue and
    clothing; :meth:`vertices` gives frame ``k``'s ``(V, 3)`` vertices, :attr:`faces` the
    triangles. The springs are integrated once over the whole motion (a few floats per segment
    and frame)."""

    def __init__(self, model: BodyModel, poses: Sequence[Pose], fps: float) -> None:
        self.model, self.poses, self.fps = model, list(poses), fps
        self.faces = model.mesh.faces
        self.incidence = face_incidence(self.faces, model.mesh.n_vertices)
        sk, mesh = model.skeleton, model.mesh
        rest = mesh.vertices_rest
        dominant = mesh.dominant_segment
        along, radial = _bone_coordinates(model, rest, dominant)
        gain = np.array([TISSUE_GAIN.get(n, 0.0) for n in sk.names])
        self.softness = gain[dominant] * radial  # (V,)
        phase = np.arange(sk.n_joints) * 2.399  # the golden angle: no two segments alike
        base = np.array([CLOTHING_M.get(n, 0.0) for n in sk.names])
        self.folds = mesh.weights @ base * (1 + FOLD_SHARE * np.sin(
            2 * np.pi * FOLD_WAVES * along + phase[dominant]))  # fmt: skip
        self.breath_phase = phase[dominant] * 1.7
        self.springs = _springs(model, self.poses, fps, rest, dominant)  # (K, J, 3)

    def vertices(self, k: int) -> Array:
        skin = self.model.vertices(self.poses[k])
        sway = self.model.mesh.weights @ self.springs[k]  # (V, 3)
        moved = skin + self.softness[:, None] * sway
        breath = 1 + BREATH_SHARE * np.sin(2 * np.pi * BREATH_HZ * k / self.fps
                                           + self.breath_phase)  # fmt: skip
        normals = vertex_normals(moved, self.faces, self.incidence)
        return moved + (self.folds * breath)[:, None] * normals


def _bone_coordinates(
    model: BodyModel, rest: Array, dominant: NDArray[np.int64]
) -> tuple[Array, Array]:
    """Per rest vertex: where it lies along its dominant segment's bone (0 at the segment's
    joint, 1 at its first child's; 0.5 for a segment without children), and its distance from
    the bone over the largest of its segment's (0 for a segment without children)."""
    sk = model.skeleton
    centres = sk.centres_rest
    along, radial = np.full(len(rest), 0.5), np.zeros(len(rest))
    for s in range(sk.n_joints):
        children = np.flatnonzero(sk.parents == s)
        mine = dominant == s
        if children.size == 0 or not mine.any():
            continue
        a, b = centres[s], centres[children[0]]
        axis = b - a
        t = (rest[mine] - a) @ axis / (axis @ axis)
        r = np.linalg.norm(rest[mine] - a - np.outer(t, axis), axis=1)
        along[mine], radial[mine] = np.clip(t, 0.0, 1.0), r / r.max()
    return along, radial


def _springs(model: BodyModel, poses: list[Pose], fps: float, rest: Array,
             dominant: NDArray[np.int64]) -> Array:  # fmt: skip
    """``(K, J, 3)`` each segment's flesh offset (world, metres) at each frame: ``x'' + 2 z w
    x' + w^2 x = -a`` for the acceleration ``a`` of the segment's centre, integrated exactly
    over each frame with ``a`` held (the spring starts at rest). ``a`` is the central second
    difference, so frame ``k`` depends on the poses up to ``k + 1``, and a motion's last frame
    is pushed by none: the same frame of a shorter list of poses can differ."""
    J = model.skeleton.n_joints
    centre = np.array([rest[dominant == s].mean(axis=0) if np.any(dominant == s) else
                       model.skeleton.centres_rest[s] for s in range(J)])  # fmt: skip
    G = np.array([model.kinematics(p).G_world_segment for p in poses])  # (K, J, 4, 4)
    p = np.einsum("kjab,jb->kja", G[:, :, :3, :3], centre) + G[:, :, :3, 3]
    acc = np.zeros_like(p)
    if len(poses) > 2:
        acc[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) * fps**2
    step = _spring_step(1.0 / fps)
    x, out = np.zeros((J, 2, 3)), np.zeros((len(poses), J, 3))  # offset and its velocity
    for k in range(len(poses)):
        x = np.einsum("ab,jbc->jac", step[0], x) + step[1][None, :, None] * -acc[k][:, None, :]
        out[k] = x[:, 0]
    norm = np.linalg.norm(out, axis=2, keepdims=True)
    return out * np.minimum(1.0, TISSUE_MAX_M / np.maximum(norm, 1e-12))


def _spring_step(dt: float) -> tuple[Array, Array]:
    """The exact one-step map of ``(x, v)`` for the damped spring under a constant force per
    unit mass ``f``: ``(x, v) <- Phi (x, v) + Gamma f`` (the matrix exponential of the
    augmented system)."""
    from scipy.linalg import expm

    w = 2 * np.pi * TISSUE_HZ
    M = np.zeros((3, 3))
    M[0, 1], M[1, 0], M[1, 1], M[1, 2] = 1.0, -(w**2), -2 * TISSUE_DAMPING * w, 1.0
    E = expm(M * dt)
    return E[:2, :2], E[:2, 2]


def vertex_normals(vertices: Array, faces: NDArray[np.int64],
                   incidence: sparse.csr_matrix | None = None) -> Array:  # fmt: skip
    """``(V, 3)`` unit normals: the area-weighted sum of the normals of the faces around each
    vertex (outward for the mesh's counter-clockwise faces). ``incidence``: the mesh's
    :func:`face_incidence`, to reuse."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    e1, e2 = b - a, c - a
    n = np.empty_like(e1)  # e1 x e2, twice the face's area along its normal
    n[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    n[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    n[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    acc = (face_incidence(faces, len(vertices)) if incidence is None else incidence) @ n
    return acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)


def face_incidence(faces: NDArray[np.int64], n_vertices: int) -> sparse.csr_matrix:
    """The ``(V, F)`` matrix with a one where a vertex is a corner of a face."""
    cols = np.tile(np.arange(len(faces)), 3)
    return sparse.csr_matrix((np.ones(cols.size), (faces.T.ravel(), cols)),
                             shape=(n_vertices, len(faces)))  # fmt: skip
