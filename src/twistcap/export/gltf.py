"""Animated glTF 2.0 (``.glb``) of a tracked motion: the skinned body, its skeleton as a glTF
skin, one animation at the run's frame rate, and the calibrated cameras. Written with pygltflib
(the document and its binary chunk); the arrays are laid out here.

Conventions:

* **Axes.** glTF is y-up with the front of an asset facing +z. Ours are z-up with the person
  facing -y, so every point goes through ``(x, y, z) -> (x, z, -y)`` (:data:`GLTF_FROM_OURS`,
  the same map as the BVH's) and every rotation through ``C R C^T``. A viewer that converts
  glTF to z-up (Blender's importer does) shows the motion in our world frame. Metres.
* **Skeleton.** One node per joint, named as the joint, parented as in the skeleton. A joint
  node's rest translation is its rest centre minus its parent's, its rest rotation the
  identity, and its inverse bind matrix the translation by minus its rest centre; so the glTF
  joint matrix of segment ``j`` is exactly our ``G_j`` (:mod:`twistcap.body.kinematics`). The
  root node's translation is animated (``g_root`` applied to its rest centre), every joint's
  rotation is animated (its :func:`~twistcap.body.kinematics.local_rotations`).
* **Skin.** The mesh's four largest weights per vertex, renormalised (glTF viewers read one set
  of four; the default human has a fifth weight on 5 of its 4,001 vertices).
* **Time.** Sample ``k`` is at ``times[k]`` seconds (the caller's clock: the run's frames from
  zero), interpolation ``LINEAR`` (slerp for rotations); quaternions are kept on one
  hemisphere from frame to frame so that the interpolation takes the short way.
* **Cameras.** One perspective camera node per calibrated camera, named as it, at its centre,
  looking along its optical axis (glTF's -z is OpenCV's +z, glTF's +y OpenCV's -y); the field
  of view from ``fy``, the aspect ratio from both focal lengths. A glTF camera has no principal
  point or distortion, so it sees the image's centre region approximately.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib as gl
from numpy.typing import NDArray

from twistcap import lie
from twistcap.body.kinematics import local_rotations
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import Camera
from twistcap.export.bvh import BVH_FROM_OURS

Array = NDArray[np.float64]

# Ours (z-up, facing -y) to glTF (y-up, facing +z): (x, y, z) -> (x, z, -y), the BVH's map.
GLTF_FROM_OURS = BVH_FROM_OURS
# OpenCV camera axes (x right, y down, z forward) to glTF's (x right, y up, looking along -z)
_GLTF_CAMERA_FROM_OPENCV = np.diag([1.0, -1.0, -1.0])
INFLUENCES = 4  # skin weights per vertex in the file
SKIN_RGBA = (0.80, 0.64, 0.55, 1.0)
CAMERA_NEAR_M, CAMERA_FAR_M = 0.05, 100.0


@dataclass
class _Blob:
    """The binary chunk, built one 4-byte-aligned buffer view at a time."""

    doc: gl.GLTF2
    data: bytearray

    def add(self, array: np.ndarray, kind: str, target: int | None = None,
            bounds: bool = False) -> int:  # fmt: skip
        """Append ``array`` (float32, uint8, uint16 or uint32) as one accessor of ``kind``
        (``"SCALAR"``, ``"VEC3"``, ``"MAT4"`` …); returns the accessor's index."""
        component = {np.float32: gl.FLOAT, np.uint8: gl.UNSIGNED_BYTE,
                     np.uint16: gl.UNSIGNED_SHORT, np.uint32: gl.UNSIGNED_INT}[array.dtype.type]  # fmt: skip
        raw = np.ascontiguousarray(array).tobytes()
        self.data.extend(b"\0" * (-len(self.data) % 4))
        self.doc.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw), target=target)
        )
        self.data.extend(raw)
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[kind]
        flat = array.reshape(-1, width)
        accessor = gl.Accessor(
            bufferView=len(self.doc.bufferViews) - 1, componentType=component,
            count=flat.shape[0], type=kind,
        )  # fmt: skip
        if bounds:
            accessor.min = flat.min(axis=0).astype(float).tolist()
            accessor.max = flat.max(axis=0).astype(float).tolist()
        self.doc.accessors.append(accessor)
        return len(self.doc.accessors) - 1


def _vertex_normals(vertices: Array, faces: NDArray[np.int64]) -> Array:
    """``(V, 3)`` unit normals: the area-weighted mean of the adjacent faces' normals."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    n_face = np.cross(b - a, c - a)
    n = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(n, faces[:, i], n_face)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 0, n / np.where(length > 0, length, 1.0), [0.0, 1.0, 0.0])


def top_influences(weights: Array, n: int = INFLUENCES) -> tuple[NDArray[np.int64], Array]:
    """Per vertex, the ``n`` largest weights' segments ``(V, n)`` and the weights, renormalised
    to sum to one ``(V, n)``; unused slots have segment 0 and weight 0."""
    order = np.argsort(-weights, axis=1, kind="stable")[:, :n]
    w = np.take_along_axis(weights, order, axis=1)
    w = w / w.sum(axis=1, keepdims=True)
    return np.where(w > 0, order, 0), w


def _quaternions_xyzw(R: Array) -> Array:
    """``(N, J, 4)`` glTF quaternions of the rotations ``(N, J, 3, 3)``, each joint's kept on
    the hemisphere of its previous frame."""
    q = lie.rotmat_to_quat(R)[..., [1, 2, 3, 0]]
    for k in range(1, q.shape[0]):
        flip = np.sum(q[k] * q[k - 1], axis=1) < 0
        q[k, flip] *= -1
    return q


def _add_mesh(blob: _Blob, model: BodyModel) -> int:
    """The body's mesh (rest positions, normals, skin, indices); returns the mesh index."""
    C = GLTF_FROM_OURS
    mesh = model.mesh
    joints, weights = top_influences(mesh.weights)
    vertices = mesh.vertices_rest @ C.T
    index_type = np.uint16 if mesh.n_vertices < 2**16 - 1 else np.uint32
    normals = _vertex_normals(vertices, mesh.faces)
    joint_type = np.uint8 if model.skeleton.n_joints < 256 else np.uint16
    attributes = gl.Attributes(
        POSITION=blob.add(vertices.astype(np.float32), "VEC3", gl.ARRAY_BUFFER, bounds=True),
        NORMAL=blob.add(normals.astype(np.float32), "VEC3", gl.ARRAY_BUFFER),
        JOINTS_0=blob.add(joints.astype(joint_type), "VEC4", gl.ARRAY_BUFFER),
        WEIGHTS_0=blob.add(weights.astype(np.float32), "VEC4", gl.ARRAY_BUFFER),
    )
    indices = blob.add(mesh.faces.astype(index_type).ravel(), "SCALAR", gl.ELEMENT_ARRAY_BUFFER)
    blob.doc.materials.append(
        gl.Material(name="skin", pbrMetallicRoughness=gl.PbrMetallicRoughness(
            baseColorFactor=list(SKIN_RGBA), metallicFactor=0.0, roughnessFactor=0.8))
    )  # fmt: skip
    blob.doc.meshes.append(
        gl.Mesh(name=model.name, primitives=[
            gl.Primitive(attributes=attributes, indices=indices, material=0)])
    )  # fmt: skip
    return len(blob.doc.meshes) - 1


def _add_camera(doc: gl.GLTF2, cam: Camera) -> int:
    """A perspective camera node for ``cam``; returns the node index."""
    C = GLTF_FROM_OURS
    fx, fy = cam.K[0, 0], cam.K[1, 1]
    doc.cameras.append(gl.Camera(name=cam.name, type="perspective", perspective=gl.Perspective(
        yfov=float(2 * np.arctan(0.5 * cam.height / fy)),
        aspectRatio=float(cam.width * fy / (cam.height * fx)),
        znear=CAMERA_NEAR_M, zfar=CAMERA_FAR_M)))  # fmt: skip
    R_world_cam = C @ cam.R_cam_world.T @ _GLTF_CAMERA_FROM_OPENCV
    q = lie.rotmat_to_quat(R_world_cam)[[1, 2, 3, 0]]
    doc.nodes.append(gl.Node(name=cam.name, camera=len(doc.cameras) - 1,
                             translation=(C @ cam.centre_world).tolist(), rotation=q.tolist()))  # fmt: skip
    return len(doc.nodes) - 1


def _add_animation(blob: _Blob, model: BodyModel, poses: Sequence[Pose], times_s: Array,
                   first_joint_node: int) -> None:  # fmt: skip
    """One animation: the root's translation and every joint's rotation per sample."""
    C = GLTF_FROM_OURS
    sk = model.skeleton
    R_local = np.array([local_rotations(sk, p) for p in poses])  # (N, J, 3, 3)
    roots = np.array([p.root for p in poses])  # (N, 4, 4)
    R_local[:, sk.parents < 0] = roots[:, None, :3, :3]
    R_local = C @ R_local @ C.T
    r = int(np.flatnonzero(sk.parents < 0)[0])
    q_root = sk.centres_rest[r]
    t_root = (roots[:, :3, :3] @ q_root + roots[:, :3, 3]) @ C.T  # (N, 3)
    time = blob.add(times_s.astype(np.float32), "SCALAR", bounds=True)
    quats = _quaternions_xyzw(R_local).astype(np.float32)
    samplers = [gl.AnimationSampler(input=time, output=blob.add(t_root.astype(np.float32),
                                                                "VEC3"))]  # fmt: skip
    channels = [gl.AnimationChannel(sampler=0, target=gl.AnimationChannelTarget(
        node=first_joint_node + r, path="translation"))]  # fmt: skip
    for j in range(sk.n_joints):
        samplers.append(gl.AnimationSampler(input=time, output=blob.add(quats[:, j], "VEC4")))
        channels.append(gl.AnimationChannel(sampler=len(samplers) - 1,
            target=gl.AnimationChannelTarget(node=first_joint_node + j, path="rotation")))  # fmt: skip
    blob.doc.animations.append(gl.Animation(name="tracked", samplers=samplers, channels=channels))


def glb_bytes(model: BodyModel, poses: Sequence[Pose], times_s: Array,
              cameras: Sequence[Camera] = ()) -> bytes:  # fmt: skip
    """The ``.glb`` of ``model`` moving through ``poses`` (sample ``k`` at ``times_s[k]``
    seconds, increasing), with ``cameras`` as camera nodes."""
    times_s = np.asarray(times_s, dtype=np.float64)
    if len(poses) == 0 or times_s.shape != (len(poses),):
        raise ValueError(f"{len(poses)} poses need as many times, got shape {times_s.shape}")
    if np.any(np.diff(times_s) <= 0):
        raise ValueError("the animation's times must increase")
    C = GLTF_FROM_OURS
    sk = model.skeleton
    doc = gl.GLTF2(asset=gl.Asset(version="2.0", generator="twistcap"), scene=0)
    blob = _Blob(doc, bytearray())
    mesh = _add_mesh(blob, model)
    doc.nodes.append(gl.Node(name=model.name, mesh=mesh, skin=0))
    first = len(doc.nodes)
    q = sk.centres_rest
    for j in range(sk.n_joints):
        p = sk.parents[j]
        offset = q[j] - (q[p] if p >= 0 else 0.0)
        children = [first + int(c) for c in np.flatnonzero(sk.parents == j)]
        doc.nodes.append(gl.Node(name=sk.names[j], translation=(C @ offset).tolist(),
                                 children=children))  # fmt: skip
    ibm = np.tile(np.eye(4), (sk.n_joints, 1, 1))
    ibm[:, :3, 3] = -(q @ C.T)
    # glTF matrices are column-major: the transpose's rows are the columns
    ibm_acc = blob.add(ibm.transpose(0, 2, 1).astype(np.float32), "MAT4")
    roots = [first + int(j) for j in np.flatnonzero(sk.parents < 0)]
    doc.skins.append(gl.Skin(name="skeleton", inverseBindMatrices=ibm_acc, skeleton=roots[0],
                             joints=list(range(first, first + sk.n_joints))))  # fmt: skip
    _add_animation(blob, model, poses, times_s, first)
    camera_nodes = [_add_camera(doc, cam) for cam in cameras]
    doc.scenes.append(gl.Scene(name="tracked", nodes=[0, *roots, *camera_nodes]))
    doc.buffers.append(gl.Buffer(byteLength=len(blob.data)))
    doc.set_binary_blob(bytes(blob.data))
    return b"".join(doc.save_to_bytes())


def write_glb(path: str | Path, model: BodyModel, poses: Sequence[Pose], times_s: Array,
              cameras: Sequence[Camera] = ()) -> None:  # fmt: skip
    """Write :func:`glb_bytes` to ``path``."""
    Path(path).write_bytes(glb_bytes(model, poses, times_s, cameras))
