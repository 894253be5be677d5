"""Anatomical joint angles of a ball-joint pose, in the conventions biomechanists read.

The solver keeps exponential coordinates; this module decomposes them only for output. Every
segment carries an anatomical frame fixed in the rest pose, with the ISB axes: X forward, Y up
(along a limb, from its distal joint to its proximal one), Z to the subject's right. With the rest
body upright and facing -y (the default human), these are, in the world (x left, z up):
X = -y, Y = z, Z = -x for the pelvis and the trunk.

* **Cardan joints** (the pelvis against the lab, and the ball joints): the rotation of the child's
  frame in the parent's, ``R = A_p^T L A_c`` (``L`` the joint's own rotation), decomposed as
  ``Rz(a) Rx(b) Ry(c)`` (Z-X-Y, the ISB/Grood-Suntay sequence and OpenSim's for the pelvis, hips
  and shoulders): flexion about the parent's Z, ab/adduction about the floating axis, axial
  rotation about the child's Y. Left-side joints are mirrored, ``(a, -b, -c)``, so that
  adduction and internal rotation are positive on both sides. The middle angle is within
  [-90, 90] degrees; at +-90 the first and third axes align (gimbal lock): there the third angle
  is set to zero and the first carries the whole rotation about that axis, and every frame whose
  middle angle is within ``GIMBAL_MARGIN_DEG`` of +-90 is flagged.
* **Hinge joints** (knees, elbows): flexion, zero with the two bones in line in the hinge's
  plane, positive as the limb folds (the knee: the shank backward; the elbow: the forearm
  forward). The rest's own bend is counted.
* **Saddle joints** (ankles, wrists): the joint's two angles, zero at the rest, each signed by
  what it does: ankle dorsiflexion (toes up) and inversion (the medial edge up); wrist flexion
  (towards the palm, the side of the hand that faces the body in the rest) and ulnar deviation
  (towards the little finger, backwards in the rest).

Joints are recognised by the default human's (CMU) names; other ball, saddle and revolute joints
get generic columns (``<joint>_z``, ``_x``, ``_y`` for a Z-X-Y decomposition of their rotation
between frames with the lab's ISB axes, not mirrored; ``<joint>_1``, ``_2``; ``<joint>_angle``).
``docs/angles.md`` has the table of every angle.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.skeleton import JointKind, Skeleton

Array = NDArray[np.float64]

GIMBAL_MARGIN_DEG = 10.0  # a Cardan middle angle this close to +-90 degrees is flagged
# the ISB axes (columns X forward, Y up, Z right) in the world of an upright body facing -y
ISB_FROM_WORLD_REST = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_FORWARD = np.array([0.0, -1.0, 0.0])
_UP = np.array([0.0, 0.0, 1.0])
_MIRROR = np.array([1.0, -1.0, -1.0])  # a left-side Cardan triple as its right-side meaning

# joint name (without the side) -> (output prefix, kind of frame, angle names)
_KNOWN = {
    "Hips": ("pelvis", "trunk", ("tilt", "list", "rotation")),
    "LowerBack": ("lumbar", "trunk", ("extension", "bending", "rotation")),
    "Spine": ("thorax", "trunk", ("extension", "bending", "rotation")),
    "Neck": ("neck", "trunk", ("extension", "bending", "rotation")),
    "Arm": ("shoulder", "limb", ("flexion", "adduction", "rotation")),
    "UpLeg": ("hip", "limb", ("flexion", "adduction", "rotation")),
    "ForeArm": ("elbow", "hinge", ("flexion",)),
    "Leg": ("knee", "hinge", ("flexion",)),
    "Hand": ("wrist", "saddle", ("flexion", "deviation")),
    "Foot": ("ankle", "saddle", ("dorsiflexion", "inversion")),
}


def cardan_zxy(R: Array) -> tuple[Array, Array, Array]:
    """``(a, b, c)`` radians, each ``(N,)``, with ``R = Rz(a) Rx(b) Ry(c)`` for ``R``
    ``(N, 3, 3)``; ``b`` in [-pi/2, pi/2]. At ``cos b = 0`` (gimbal lock) ``c = 0`` and ``a``
    takes the whole rotation about the aligned axes: a value, never NaN."""
    b = np.arcsin(np.clip(R[:, 2, 1], -1.0, 1.0))
    a = np.arctan2(-R[:, 0, 1], R[:, 1, 1])
    c = np.arctan2(-R[:, 2, 0], R[:, 2, 2])
    locked = np.hypot(R[:, 2, 0], R[:, 2, 2]) < 1e-9
    if np.any(locked):
        a = np.where(locked, np.arctan2(R[:, 1, 0], R[:, 0, 0]), a)
        c = np.where(locked, 0.0, c)
    return a, b, c


@dataclass(frozen=True)
class _Cardan:
    joint: int  # 0: the root (its world rotation), else a ball joint (its own rotation)
    parent_frame: Array  # (3, 3) columns X, Y, Z of the parent's anatomical frame, rest world
    child_frame: Array  # (3, 3) the child segment's
    signs: Array  # (3,)
    column: int  # the first of its three columns


@dataclass(frozen=True)
class _Hinge:
    joint: int
    sign: float  # +1 or -1: the angle's sign that flexes
    rest_deg: float  # the flexion of the rest pose
    column: int


@dataclass(frozen=True)
class _Saddle:
    joint: int
    signs: Array  # (2,)
    column: int


@dataclass(frozen=True)
class Anatomy:
    """The anatomical angles of one ball-joint skeleton (see the module docstring).

    Attributes:
        names: ``(A,)`` column names (``pelvis_tx`` ... ``ankle_inversion_r``).
        units: ``(A,)`` ``"m"`` for the pelvis translations, ``"deg"`` for every angle.
        cardan_groups: the names of the Cardan joints (``pelvis``, ``hip_l``, ...), whose
            singularity :meth:`angles` flags, in its flag columns' order.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    cardan_groups: tuple[str, ...]
    _skeleton: Skeleton
    _cardans: tuple[_Cardan, ...]
    _hinges: tuple[_Hinge, ...]
    _saddles: tuple[_Saddle, ...]

    @cached_property
    def column(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.names)}

    def angles(self, poses: list[Pose]) -> tuple[Array, NDArray[np.bool_]]:
        """``(N, A)`` values (degrees; metres for the translations) and ``(N, G)`` flags, one per
        Cardan group: True where its middle angle is within ``GIMBAL_MARGIN_DEG`` of +-90."""
        N, sk = len(poses), self._skeleton
        out = np.zeros((N, len(self.names)))
        root = np.array([p.root for p in poses]).reshape(N, 4, 4)
        out[:, :3] = root[:, :3, :3] @ sk.centres_rest[0] + root[:, :3, 3]
        flags = np.zeros((N, len(self._cardans)), dtype=bool)
        for g, c in enumerate(self._cardans):
            if c.joint == 0:
                L = root[:, :3, :3]
            else:
                L = np.array([p.rotations[c.joint] for p in poses]).reshape(N, 3, 3)
            R = c.parent_frame.T @ L @ c.child_frame
            abc = np.degrees(np.stack(cardan_zxy(R), axis=1)) * c.signs
            out[:, c.column : c.column + 3] = abc
            flags[:, g] = np.abs(abc[:, 1]) > 90.0 - GIMBAL_MARGIN_DEG
        for h in self._hinges:
            theta = np.array([p.angles[h.joint, 0] for p in poses])
            out[:, h.column] = _wrap_deg(h.rest_deg + h.sign * np.degrees(theta))
        for s in self._saddles:
            theta = np.array([p.angles[s.joint] for p in poses]).reshape(N, 2)
            out[:, s.column : s.column + 2] = np.degrees(theta) * s.signs
        return out, flags


def _wrap_deg(x: Array) -> Array:
    """Angles in degrees wrapped to (-180, 180]."""
    return 180.0 - np.mod(180.0 - x, 360.0)


def _side(name: str) -> tuple[str, str]:
    """``("Arm", "_l")`` for ``"LeftArm"``; ``(name, "")`` without a side."""
    for prefix, suffix in (("Left", "_l"), ("Right", "_r")):
        if name.startswith(prefix):
            return name[len(prefix) :], suffix
    return name, ""


def _children(sk: Skeleton, j: int) -> list[int]:
    return [int(c) for c in np.flatnonzero(sk.parents == j)]


def _limb_frame(sk: Skeleton, j: int) -> Array:
    """``(3, 3)`` the ISB frame of segment ``j``: Y from its child joint to its centre, X forward
    square to it, Z = X x Y (world-aligned when the segment has no single child)."""
    kids = _children(sk, j)
    if len(kids) != 1:
        return ISB_FROM_WORLD_REST
    y = sk.centres_rest[j] - sk.centres_rest[kids[0]]
    y /= np.linalg.norm(y)
    x = _FORWARD - (_FORWARD @ y) * y
    x /= np.linalg.norm(x)
    return np.column_stack([x, y, np.cross(x, y)])


def _segment_frames(sk: Skeleton) -> list[Array]:
    frames = []
    for j, name in enumerate(sk.names):
        base, _ = _side(name)
        limb = _KNOWN.get(base, ("", "trunk", ()))[1] == "limb"
        frames.append(_limb_frame(sk, j) if limb else ISB_FROM_WORLD_REST)
    return frames


def _lever(model: BodyModel, j: int) -> Array:
    """``(3,)`` from joint ``j`` to what it moves: its single child joint, else the centroid of
    the skin it carries most (a hand, a foot), else along its parent's bone."""
    sk = model.skeleton
    kids = _children(sk, j)
    if len(kids) == 1:
        return sk.centres_rest[kids[0]] - sk.centres_rest[j]
    carried = model.mesh.weights[:, j] > 0.5
    if carried.sum() >= 3:
        return model.mesh.vertices_rest[carried].mean(axis=0) - sk.centres_rest[j]
    return sk.centres_rest[j] - sk.centres_rest[sk.parents[j]]


def _signed(axis: Array, lever: Array, towards: Array) -> float:
    """+1 if turning ``lever`` about ``axis`` moves its end ``towards``, else -1."""
    return 1.0 if float(np.cross(axis, lever) @ towards) >= 0 else -1.0


def _palm(model: BodyModel, j: int) -> Array:
    """``(3,)`` the normal of the hand's flattest direction, pointing to the body's midline."""
    carried = model.mesh.weights[:, j] > 0.5
    pts = model.mesh.vertices_rest[carried]
    if pts.shape[0] < 3:
        return -np.sign(model.skeleton.centres_rest[j, 0] or 1.0) * np.array([1.0, 0.0, 0.0])
    normal = np.linalg.eigh(np.cov((pts - pts.mean(axis=0)).T))[1][:, 0]
    midline = -np.sign(model.skeleton.centres_rest[j, 0] or 1.0)
    return normal if normal[0] * midline >= 0 else -normal


def _hinge(model: BodyModel, j: int, prefix: str, column: int) -> _Hinge:
    sk = model.skeleton
    axis = sk.axes_rest[j, 0]
    lever = _lever(model, j)
    # the knee folds the shank backwards (+y), the elbow the forearm forwards (-y)
    towards = -_FORWARD if prefix == "knee" else _FORWARD
    sign = _signed(axis, lever, towards)
    u = sk.centres_rest[sk.parents[j]] - sk.centres_rest[j]  # the proximal bone, upwards
    a = sign * axis
    pu, pv = -u - (-u @ a) * a, lever - (lever @ a) * a  # both in the hinge's plane
    rest = float(np.degrees(np.arctan2(np.cross(pu, pv) @ a, pu @ pv)))
    return _Hinge(j, sign, rest, column)


def _saddle(model: BodyModel, j: int, prefix: str, column: int) -> _Saddle:
    sk = model.skeleton
    a1, a2 = sk.axes_rest[j, 0], sk.axes_rest[j, 1]
    lever = _lever(model, j)
    if prefix == "ankle":
        medial = np.array([-np.sign(sk.centres_rest[j, 0] or 1.0), 0.0, 0.0])
        signs = (_signed(a1, lever, _UP), _signed(a2, medial, _UP))
    elif prefix == "wrist":
        signs = (_signed(a1, lever, _palm(model, j)), _signed(a2, lever, -_FORWARD))
    else:
        signs = (1.0, 1.0)
    return _Saddle(j, np.array(signs), column)


def anatomy_of(model: BodyModel) -> Anatomy:
    """The anatomical angles of ``model`` (a ball-joint model: the three-revolute form is
    decomposed through its ball-joint pose)."""
    sk = model.skeleton
    if any(n.endswith((".r1", ".r2", ".r3")) for n in sk.names):  # three_revolute_variant's
        raise ValueError(f"model {model.name!r}: angles are defined on its ball-joint form")
    frames = _segment_frames(sk)
    names = ["pelvis_tx", "pelvis_ty", "pelvis_tz"]
    cardans, hinges, saddles, groups = [], [], [], []
    for j, name in enumerate(sk.names):
        base, side = _side(name)
        kind = JointKind(sk.kinds[j])
        prefix, _, labels = _KNOWN.get(base, (name, "", ()))
        side = side if base in _KNOWN else ""  # a joint of another model: named as it is
        column = len(names)
        if kind in (JointKind.ROOT, JointKind.BALL):
            labels = labels if len(labels) == 3 else ("z", "x", "y")
            parent = ISB_FROM_WORLD_REST if j == 0 else frames[sk.parents[j]]
            signs = _MIRROR if side == "_l" else np.ones(3)
            cardans.append(_Cardan(j, parent, frames[j], signs, column))
            groups.append(prefix + side)
        elif kind is JointKind.REVOLUTE:
            labels = labels if len(labels) == 1 else ("angle",)
            hinges.append(_hinge(model, j, prefix, column))
        else:
            labels = labels if len(labels) == 2 else ("1", "2")
            saddles.append(_saddle(model, j, prefix, column))
        names += [f"{prefix}_{label}{side}" for label in labels]
    units = ("m",) * 3 + ("deg",) * (len(names) - 3)
    return Anatomy(tuple(names), units, tuple(groups), sk, tuple(cardans), tuple(hinges),
                   tuple(saddles))  # fmt: skip
