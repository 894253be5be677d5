"""BVH export of a tracked motion, for Blender's default BVH importer and other tools.

Conventions (the ones :mod:`twistcap.synth.bvh` reads back):

* **Hierarchy.** One BVH joint per skeleton joint, same names and parents, written depth first
  (children in index order, which for skeletons from ``build_skeleton`` is the joint order).
  A joint's ``OFFSET`` is its rest centre minus its parent's (``skeleton.centres_rest``); the BVH
  rest frames are world-aligned, so zero rotation channels are the model's rest pose.
* **Root.** ``OFFSET 0 0 0`` and 6 channels ``Xposition Yposition Zposition Zrotation Xrotation
  Yrotation``; the position channels hold the *world* position of the root joint centre
  (``pose.root`` applied to its rest centre). With a zero root offset the readers that add the
  position channels to the offset (ours, the CMU files) and those that take them as the absolute
  position (Blender's importer and exporter) agree. The price: Blender's edit-mode (rest)
  armature stands with the root at the origin; every frame is in place.
* **Other joints.** 3 channels ``Zrotation Xrotation Yrotation``, i.e. ``R = Rz(a) Rx(b) Ry(c)``
  (intrinsic, applied in the order listed; scipy sequence ``"ZXY"``); values are the joint's
  :func:`~twistcap.body.kinematics.local_rotations` (its rotation about its rest centre in rest
  world axes, which is a BVH local rotation because the BVH rest frames are world-aligned).
  Degrees, with 6 decimals; each channel is unwrapped across frames (multiples of 360 added) so
  that consecutive frames never jump by 180 degrees or more.
* **End Sites** (leaf joints): the rest mesh vertex farthest from the joint centre among those
  whose largest skin weight is the leaf's segment (top of the head, fingertips, toe tips); a leaf
  without such vertices gets half its parent bone, continued. See :func:`end_site_points`.
* **Axes.** Ours are z-up, the person facing -y with their left at +x; BVH is y-up. Every point
  and axis goes through ``(x, y, z) -> (x, z, -y)`` (:data:`BVH_FROM_OURS`, the inverse of the
  ``(x, y, z) -> (x, -z, y)`` used to import CMU files), rotations through ``C R C^T``. The person
  then faces +z in the file. Blender's importer defaults (forward ``-Z``, up ``Y``) map the file
  back by ``(x, y, z) -> (x, -z, y)``, so in Blender the motion is in our world frame unchanged.
* **Units.** File lengths are metres times ``scale`` (``scale=100`` writes centimetres; then
  import with Blender's scale 0.01); positions are written with 8 decimals.
* ``Frame Time`` is ``1 / fps``.

Writing: :func:`bvh_text` and :func:`write_bvh` write a whole motion (vectorised: about the cost
of the per-frame ``local_rotations``, so re-writing the file at the end of a run is cheap).
:class:`BvhWriter` writes frame by frame, and the file on disk is a complete BVH after every
call (the ``Frames:`` count is rewritten in place).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from twistcap.body.kinematics import local_rotations
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose

Array = NDArray[np.float64]

# Ours (z-up) to BVH (y-up): (x, y, z) -> (x, z, -y).
BVH_FROM_OURS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
EULER_SEQ = "ZXY"  # scipy's intrinsic sequence for the rotation channels above
_COUNT_WIDTH = 12  # characters reserved for the number after "Frames:" (rewritten in place)

PoseInput = Pose | Sequence[Pose] | ArrayLike


def end_site_points(model: BodyModel) -> dict[int, Array]:
    """Leaf joint index -> ``(3,)`` rest position (our world frame, metres) of its End Site.

    The rest vertex farthest from the joint centre among those dominated by the leaf's segment;
    if there is none, the joint centre plus half of its parent bone.
    """
    sk = model.skeleton
    q = sk.centres_rest
    verts = model.mesh.vertices_rest
    dominant = model.mesh.dominant_segment
    out: dict[int, Array] = {}
    for j in range(sk.n_joints):
        if np.any(sk.parents == j):
            continue
        own = verts[dominant == j]
        if own.shape[0]:
            out[j] = own[np.argmax(np.linalg.norm(own - q[j], axis=1))].copy()
        elif sk.parents[j] >= 0:
            out[j] = q[j] + 0.5 * (q[j] - q[sk.parents[j]])
        else:  # a skeleton that is only a root
            out[j] = q[j] + np.array([0.0, 0.0, 0.1])
    return out


def _depth_first(parents: NDArray[np.int64]) -> list[int]:
    order: list[int] = []
    stack = [int(np.flatnonzero(parents < 0)[0])]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(np.flatnonzero(parents == j).tolist()))
    return order


def bvh_hierarchy(model: BodyModel, scale: float = 1.0) -> str:
    """The ``HIERARCHY`` section (see the module docstring for the conventions)."""
    _check_scale(scale)
    sk = model.skeleton
    for name in sk.names:
        if not name or any(c.isspace() for c in name):
            raise ValueError(f"joint name {name!r} cannot be written to BVH (empty or has spaces)")
    q = sk.centres_rest @ BVH_FROM_OURS.T * scale
    ends = {j: p @ BVH_FROM_OURS.T * scale for j, p in end_site_points(model).items()}
    lines = ["HIERARCHY"]

    def vec(v: Array) -> str:
        return " ".join(f"{x:.8f}" for x in v)

    def write(j: int, depth: int) -> None:
        pad = "  " * depth
        p = sk.parents[j]
        if p < 0:
            head = [f"ROOT {sk.names[j]}", "{", f"  OFFSET {vec(np.zeros(3))}"]
            head.append(f"  CHANNELS 6 {' '.join(ROOT_CHANNELS)}")
        else:
            head = [f"JOINT {sk.names[j]}", "{", f"  OFFSET {vec(q[j] - q[p])}"]
            head.append(f"  CHANNELS 3 {' '.join(JOINT_CHANNELS)}")
        lines.extend(pad + h for h in head)
        children = np.flatnonzero(sk.parents == j)
        for c in children:
            write(int(c), depth + 1)
        if not children.size:
            end = ["  End Site", "  {", f"    OFFSET {vec(ends[j] - q[j])}", "  }"]
            lines.extend(pad + e for e in end)
        lines.append(pad + "}")

    write(_depth_first(sk.parents)[0], 0)
    return "\n".join(lines) + "\n"


def _as_poses(model: BodyModel, poses: PoseInput) -> list[Pose]:
    """Poses from a :class:`Pose`, a sequence of them, or flat vectors ``(N, n_dof)``."""
    sk = model.skeleton
    if isinstance(poses, Pose):
        poses = [poses]
    if isinstance(poses, Sequence) and poses and all(isinstance(p, Pose) for p in poses):
        out = list(poses)
    else:
        arr = np.asarray(poses, dtype=np.float64)
        if arr.size == 0:
            raise ValueError("no poses to export: the pose list is empty")
        if arr.ndim != 2 or arr.shape[1] != sk.n_dof:
            raise ValueError(
                f"poses must be Pose objects or flat parameter vectors of shape (N, {sk.n_dof}), "
                f"got an array of shape {arr.shape}"
            )
        out = [Pose.from_vector(sk, row) for row in arr]
    for k, p in enumerate(out):
        if p.n_joints != sk.n_joints:
            raise ValueError(
                f"pose {k} has {p.n_joints} joints but model {model.name!r} has {sk.n_joints}"
            )
    return out


# poses per block of the rotations' arrays and of the text: a long run's BVH is made in blocks
# of this many frames, so its (N, J, 3, 3) temporaries do not grow with the run
BLOCK_FRAMES = 512


def bvh_frames(
    model: BodyModel, poses: PoseInput, scale: float = 1.0, previous: ArrayLike | None = None
) -> Array:
    """``(N, C)`` channel values, one row per pose, columns in the hierarchy's channel order.

    ``previous`` ``(C,)`` is the row written before these, to unwrap the angles against.
    """
    _check_scale(scale)
    seq = _as_poses(model, poses)
    rows = np.concatenate([_raw_rows(model, seq[i : i + BLOCK_FRAMES], scale)
                           for i in range(0, len(seq), BLOCK_FRAMES)])  # fmt: skip
    if previous is not None:
        rows = np.concatenate([np.asarray(previous, dtype=np.float64)[None], rows])
    rows[:, 3:] = np.unwrap(rows[:, 3:], period=360.0, axis=0)
    return rows if previous is None else rows[1:]


def _raw_rows(model: BodyModel, seq: list[Pose], scale: float) -> Array:
    """``(n, C)`` channel values of the poses ``seq``, the angles not yet unwrapped."""
    sk = model.skeleton
    order = _depth_first(sk.parents)
    C = BVH_FROM_OURS
    R = np.stack([local_rotations(sk, p) for p in seq])  # (n, J, 3, 3)
    roots = np.stack([p.root for p in seq])  # (n, 4, 4)
    r0 = order[0]
    R[:, r0] = roots[:, :3, :3]
    R_bvh = C @ R[:, order] @ C.T
    with warnings.catch_warnings():  # at gimbal lock scipy still returns an exact decomposition
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        eul = Rotation.from_matrix(R_bvh.reshape(-1, 3, 3)).as_euler(EULER_SEQ, degrees=True)
    position = (roots[:, :3, :3] @ sk.centres_rest[r0] + roots[:, :3, 3]) @ C.T * scale
    return np.concatenate([position, eul.reshape(len(seq), -1)], axis=1)


def _frame_lines(rows: Array) -> str:
    rows = np.where(np.abs(rows) < 1e-10, 0.0, rows)  # no "-0.000000"
    fmt = " ".join(["%.8f"] * 3 + ["%.6f"] * (rows.shape[1] - 3))
    return "".join(fmt % tuple(r) + "\n" for r in rows)


def _motion_header(n_frames: int, fps: float) -> str:
    return f"MOTION\nFrames: {n_frames:<{_COUNT_WIDTH}d}\nFrame Time: {1.0 / fps:.12g}\n"


def bvh_text(model: BodyModel, poses: PoseInput, fps: float, scale: float = 1.0) -> str:
    """The whole BVH file for ``poses`` (a list of :class:`Pose` or flat vectors
    ``(N, n_dof)``) at ``fps`` frames per second, lengths in metres times ``scale``."""
    return "".join(_bvh_parts(model, poses, fps, scale))


def _bvh_parts(model: BodyModel, poses: PoseInput, fps: float, scale: float) -> Iterator[str]:
    """The BVH text in pieces: the hierarchy and header, then the frames in blocks of
    :data:`BLOCK_FRAMES`."""
    _check_fps(fps)
    rows = bvh_frames(model, poses, scale)
    yield bvh_hierarchy(model, scale) + _motion_header(len(rows), fps)
    for i in range(0, len(rows), BLOCK_FRAMES):
        yield _frame_lines(rows[i : i + BLOCK_FRAMES])


def write_bvh(
    path: str | Path, model: BodyModel, poses: PoseInput, fps: float, scale: float = 1.0
) -> None:
    """Write :func:`bvh_text` to ``path`` (replacing it). Cheap enough to call again with the
    whole motion at the end of a run; for frame-by-frame writing use :class:`BvhWriter`."""
    parts = _bvh_parts(model, poses, fps, scale)
    head = next(parts)  # bad input is refused here, before the file is opened
    with Path(path).open("w", encoding="ascii") as f:  # the text in blocks: see BLOCK_FRAMES
        f.write(head)
        f.writelines(parts)


class BvhWriter:
    """Write a BVH file frame by frame; after every :meth:`append`/:meth:`extend` the file on
    disk is a complete BVH with the frames so far. Use as a context manager, or call
    :meth:`close`. The file is created (replaced) on construction, with zero frames."""

    def __init__(self, path: str | Path, model: BodyModel, fps: float, scale: float = 1.0):
        _check_fps(fps)
        self.path = Path(path)
        self.model = model
        self.scale = scale
        self.n_frames = 0
        self._last: Array | None = None
        head = bvh_hierarchy(model, scale)
        self._file: BinaryIO = self.path.open("wb")
        self._count_at = len(head) + len("MOTION\nFrames: ")
        self._file.write((head + _motion_header(0, fps)).encode("ascii"))
        self._file.flush()

    def append(self, pose: Pose) -> None:
        """Write one frame."""
        self.extend([pose])

    def extend(self, poses: PoseInput) -> None:
        """Write frames (a list of :class:`Pose` or flat vectors ``(N, n_dof)``)."""
        if self._file.closed:
            raise ValueError(f"{self.path}: the BVH writer is closed")
        rows = bvh_frames(self.model, poses, self.scale, previous=self._last)
        self._file.seek(0, 2)
        self._file.write(_frame_lines(rows).encode("ascii"))
        self.n_frames += len(rows)
        self._last = rows[-1]
        self._file.seek(self._count_at)
        self._file.write(f"{self.n_frames:<{_COUNT_WIDTH}d}".encode("ascii"))
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> BvhWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _check_fps(fps: float) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive finite number, got {fps!r}")


def _check_scale(scale: float) -> None:
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")


__all__ = [
    "BVH_FROM_OURS",
    "EULER_SEQ",
    "JOINT_CHANNELS",
    "ROOT_CHANNELS",
    "BvhWriter",
    "bvh_frames",
    "bvh_hierarchy",
    "bvh_text",
    "end_site_points",
    "write_bvh",
]
