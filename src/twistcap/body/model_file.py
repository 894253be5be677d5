"""Model files: a JSON skeleton description plus NPZ meshes with skin weights (format version 1).

``NAME.json``::

    {
      "format": "twistcap-model",
      "version": 1,
      "name": "default_human",
      "units": "m", "up": "z", "forward": "-y",          # informative
      "joints": [                                         # any order; one root
        {"name": "Hips", "kind": "root", "parent": null, "centre": [x, y, z]},
        {"name": "LeftArm", "kind": "ball", "parent": "Spine", "centre": [...]},
        {"name": "LeftForeArm", "kind": "revolute", "parent": "LeftArm", "centre": [...],
         "axes": [[ax, ay, az]], "limits": [[lo, hi]]},   # limits optional, radians, per DoF
        {"name": "LeftHand", "kind": "saddle", ..., "axes": [[...], [...]]}
      ],
      "meshes": {"full": "NAME.full.npz", "decimated": "NAME.decimated.npz"},
      "default_mesh": "decimated",
      "meta": {...}                                        # free-form: source, licence, ...
    }

Centres and axes are in the rest pose, world frame. Mesh paths are relative to the JSON file.

``*.npz`` (one mesh): ``vertices`` ``(V, 3)`` float, ``faces`` ``(F, 3)`` int (counter-clockwise
from outside), and the skin weights as triplets ``skin_vertex`` ``(E,)`` int, ``skin_joint``
``(E,)`` int indexing ``skin_joint_names`` ``(S,)`` str, ``skin_weight`` ``(E,)`` float. Every
vertex's weights must sum to one (within ``WEIGHT_SUM_TOLERANCE``); they are then renormalised.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from twistcap.body.model import BodyModel
from twistcap.body.skeleton import JointKind, JointSpec, Skeleton, SkeletonError, build_skeleton
from twistcap.body.skinning import SkinnedMesh
from twistcap.textfiles import read_json

FORMAT_NAME = "twistcap-model"
FORMAT_VERSION = 1
WEIGHT_SUM_TOLERANCE = 1e-4


class ModelFileError(ValueError):
    """A model file is malformed; the message names the file and the joint or field."""


def _joint_specs(doc: Mapping[str, Any], where: str) -> list[JointSpec]:
    joints = doc.get("joints")
    if not isinstance(joints, list) or not joints:
        raise ModelFileError(f"{where}: field 'joints' must be a non-empty list")
    specs = []
    for i, j in enumerate(joints):
        if not isinstance(j, Mapping):
            raise ModelFileError(f"{where}: joints[{i}] must be an object")
        name = j.get("name")
        if not isinstance(name, str) or not name:
            raise ModelFileError(f"{where}: joints[{i}]: field 'name' is missing or empty")
        label = f"{where}: joint {name!r}"
        for key in ("kind", "centre"):
            if key not in j:
                raise ModelFileError(f"{label}: field {key!r} is missing")
        try:
            kind = JointKind.parse(str(j["kind"]))
        except ValueError as e:
            raise ModelFileError(f"{label}: field 'kind': {e}") from None
        parent = j.get("parent")
        if parent is not None and not isinstance(parent, str):
            raise ModelFileError(f"{label}: field 'parent' must be a joint name or null")
        try:
            centre = tuple(float(c) for c in j["centre"])
            axes = tuple(tuple(float(c) for c in a) for a in j.get("axes", []))
            limits = j.get("limits")
            if limits is not None:
                limits = tuple((float(lo), float(hi)) for lo, hi in limits)
        except (TypeError, ValueError):
            raise ModelFileError(
                f"{label}: 'centre', 'axes' and 'limits' must hold numbers"
            ) from None
        if len(centre) != 3:
            raise ModelFileError(f"{label}: field 'centre' must have 3 numbers, got {len(centre)}")
        specs.append(JointSpec(name, kind, parent, centre, axes, limits))  # type: ignore[arg-type]
    return specs


def skeleton_from_dict(doc: Mapping[str, Any], where: str = "model") -> Skeleton:
    """Validate the header and joints of a parsed model document and build its skeleton."""
    if doc.get("format") != FORMAT_NAME:
        raise ModelFileError(
            f"{where}: field 'format' must be {FORMAT_NAME!r}, got {doc.get('format')!r}"
        )
    version = doc.get("version")
    if version != FORMAT_VERSION:
        raise ModelFileError(
            f"{where}: unsupported model format version {version!r} (this twistcap reads {FORMAT_VERSION})"
        )
    try:
        return build_skeleton(_joint_specs(doc, where))
    except SkeletonError as e:
        raise ModelFileError(f"{where}: {e}") from None


def load_mesh(path: str | Path, skeleton: Skeleton) -> SkinnedMesh:
    """Read and validate one mesh NPZ against ``skeleton``."""
    path = Path(path)
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ModelFileError(f"{where}: mesh file not found") from None
    except (OSError, ValueError) as e:
        raise ModelFileError(f"{where}: not a readable NPZ file ({e})") from None
    for key in (
        "vertices",
        "faces",
        "skin_vertex",
        "skin_joint",
        "skin_joint_names",
        "skin_weight",
    ):
        if key not in data:
            raise ModelFileError(f"{where}: field {key!r} is missing")
    return mesh_from_arrays(data, skeleton, where)


def mesh_from_arrays(data: Mapping[str, np.ndarray], skeleton: Skeleton, where: str) -> SkinnedMesh:
    V = np.asarray(data["vertices"], dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise ModelFileError(f"{where}: field 'vertices' must be (V, 3), got {V.shape}")
    if not np.all(np.isfinite(V)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(V), axis=1))[0])
        raise ModelFileError(f"{where}: field 'vertices': vertex {bad} is not finite")
    n = V.shape[0]
    F = np.asarray(data["faces"])
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise ModelFileError(
            f"{where}: field 'faces' must be (F, 3) integers, got {F.shape} {F.dtype}"
        )
    if F.size and (F.min() < 0 or F.max() >= n):
        bad = int(np.flatnonzero((F < 0).any(1) | (F >= n).any(1))[0])
        raise ModelFileError(
            f"{where}: field 'faces': face {bad} has vertex index {F[bad].tolist()} out of range "
            f"[0, {n})"
        )
    sv = np.asarray(data["skin_vertex"])
    sj = np.asarray(data["skin_joint"])
    sw = np.asarray(data["skin_weight"], dtype=np.float64)
    names = [str(s) for s in np.asarray(data["skin_joint_names"]).tolist()]
    if not (sv.shape == sj.shape == sw.shape) or sv.ndim != 1:
        raise ModelFileError(
            f"{where}: 'skin_vertex', 'skin_joint' and 'skin_weight' must be 1-D of equal length, "
            f"got {sv.shape}, {sj.shape}, {sw.shape}"
        )
    if sv.size and (sv.min() < 0 or sv.max() >= n):
        bad = int(np.flatnonzero((sv < 0) | (sv >= n))[0])
        raise ModelFileError(
            f"{where}: field 'skin_vertex': entry {bad} names vertex {int(sv[bad])}, out of range [0, {n})"
        )
    if sj.size and (sj.min() < 0 or sj.max() >= len(names)):
        bad = int(np.flatnonzero((sj < 0) | (sj >= len(names)))[0])
        raise ModelFileError(
            f"{where}: field 'skin_joint': entry {bad} is {int(sj[bad])}, out of range [0, {len(names)})"
        )
    unknown = [nm for nm in names if nm not in skeleton.names]
    if unknown:
        raise ModelFileError(f"{where}: field 'skin_joint_names': unknown joint(s) {unknown}")
    if not np.all(np.isfinite(sw)) or np.any(sw < 0):
        bad = int(np.flatnonzero(~np.isfinite(sw) | (sw < 0))[0])
        raise ModelFileError(
            f"{where}: field 'skin_weight': entry {bad} is {sw[bad]} (must be >= 0)"
        )
    col = np.array([skeleton.index(nm) for nm in names], dtype=np.int64)
    W = np.zeros((n, skeleton.n_joints))
    np.add.at(W, (sv.astype(np.int64), col[sj.astype(np.int64)]), sw)
    sums = W.sum(axis=1)
    off = np.abs(sums - 1.0) > WEIGHT_SUM_TOLERANCE
    if np.any(off):
        bad = int(np.flatnonzero(off)[0])
        raise ModelFileError(
            f"{where}: skin weights of vertex {bad} sum to {sums[bad]:.6g}, not 1 "
            f"({int(off.sum())} vertices are off)"
        )
    W /= sums[:, None]
    return SkinnedMesh(V, F.astype(np.int64), W)


def load_model(path: str | Path, mesh: str | None = None) -> BodyModel:
    """Load a model file. ``mesh`` picks one of its ``meshes`` (default: ``default_mesh``)."""
    path = Path(path)
    where = str(path)
    doc = read_json(path, "model file", ModelFileError)
    if not isinstance(doc, dict):
        raise ModelFileError(f"{where}: the top level must be a JSON object")
    skeleton = skeleton_from_dict(doc, where)
    meshes = doc.get("meshes")
    if not isinstance(meshes, dict) or not meshes:
        raise ModelFileError(f"{where}: field 'meshes' must map mesh names to NPZ files")
    which = mesh or doc.get("default_mesh") or next(iter(meshes))
    if which not in meshes:
        raise ModelFileError(f"{where}: no mesh named {which!r}; the file has {sorted(meshes)}")
    mesh_path = path.parent / str(meshes[which])
    if not mesh_path.is_file():
        raise ModelFileError(
            f"{where}: field 'meshes': {which!r} -> {mesh_path}: mesh file not found"
        )
    skinned = load_mesh(mesh_path, skeleton)
    meta = dict(doc.get("meta", {}))
    meta.update(mesh=which, path=str(path))
    return BodyModel(str(doc.get("name", path.stem)), skeleton, skinned, meta)


def skeleton_to_dict(skeleton: Skeleton) -> list[dict[str, Any]]:
    out = []
    for s in skeleton.specs():
        entry: dict[str, Any] = {
            "name": s.name,
            "kind": s.kind.name.lower(),
            "parent": s.parent,
            "centre": [round(c, 9) for c in s.centre],
        }
        if s.axes:
            entry["axes"] = [[round(c, 9) for c in a] for a in s.axes]
        if s.limits is not None:
            entry["limits"] = [list(lh) for lh in s.limits]
        out.append(entry)
    return out


def mesh_to_arrays(mesh: SkinnedMesh, skeleton: Skeleton) -> dict[str, np.ndarray]:
    sv, sj = np.nonzero(mesh.weights)
    return {
        "vertices": mesh.vertices_rest,
        "faces": mesh.faces.astype(np.int32),
        "skin_vertex": sv.astype(np.int32),
        "skin_joint": sj.astype(np.int32),
        "skin_joint_names": np.array(skeleton.names),
        "skin_weight": mesh.weights[sv, sj],
    }


def save_model(
    path: str | Path,
    name: str,
    skeleton: Skeleton,
    meshes: Mapping[str, SkinnedMesh],
    default_mesh: str | None = None,
    meta: Mapping[str, Any] | None = None,
) -> None:
    """Write ``path`` (JSON) and one ``<stem>.<mesh>.npz`` per mesh beside it."""
    path = Path(path)
    files = {}
    for key, m in meshes.items():
        fname = f"{path.stem}.{key}.npz"
        np.savez_compressed(path.parent / fname, **mesh_to_arrays(m, skeleton))
        files[key] = fname
    doc = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": name,
        "units": "m",
        "up": "z",
        "forward": "-y",
        "joints": skeleton_to_dict(skeleton),
        "meshes": files,
        "default_mesh": default_mesh or next(iter(files)),
        "meta": dict(meta or {}),
    }
    path.write_text(json.dumps(doc, indent=2) + "\n")
