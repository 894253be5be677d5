"""The starts from which a lost limb is fitted again (:mod:`twistcap.track.recovery`).

Each start changes only the lost limb's chain of the frame's fit; the kinds answer the ways a
limb is lost in the studio's stress set:

* ``last_good``: the chain as it was in the last frame where the limb was not declared lost (a
  limb that left the silhouettes in one fast frame);
* ``twist``: the root (shoulder or hip) turned about the bone's own axis by ``TWISTS_RAD`` (an
  upper arm twisted so that the elbow bends the other way: the silhouette of the upper arm is
  the same, the forearm's is not);
* ``mirrored``: the other side's chain, mirrored through the body's sagittal plane (for
  symmetric motions; only when the other limb is not lost itself);
* ``straightened``: the middle joint (elbow or knee) at zero flexion, from which ICP can bend it
  either way;
* ``turn``: the root turned by ``TURNS_RAD`` about each of its three parameter directions, both
  ways (for a ball joint the world axes through its centre; for three revolute joints each
  angle).

The mirror is the reflection ``x -> -x`` of the model's rest frame, whose x axis points to the
body's left (the default human's).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np
from numpy.typing import NDArray

from twistcap import lie
from twistcap.body.baseline import euler_sequence
from twistcap.body.kinematics import Kinematics, apply_update, local_rotations
from twistcap.body.pose import Pose
from twistcap.body.skeleton import JointKind, Skeleton
from twistcap.track.limbs import Limb

Array = NDArray[np.float64]

# Chosen before measuring, not tuned: a quarter and a half turn about the bone, and turns of
# 0.4 and 0.8 rad that cover a fast limb's motion between frames at 60 fps several times over.
TWISTS_RAD = (np.pi / 2, -np.pi / 2, np.pi)
TURNS_RAD = (0.4, 0.8)
_MIRROR = np.diag([-1.0, 1.0, 1.0])


def limb_starts(
    sk: Skeleton,
    kin: Kinematics,
    pose: Pose,
    limb: Limb,
    limbs: Sequence[Limb],
    last_good: Pose | None,
    lost: Collection[str],
) -> list[tuple[str, Pose]]:
    """``(kind, start)`` for every restart of ``limb`` from ``pose`` (whose kinematics are
    ``kin``), in the order of the module docstring; ``lost`` names the limbs declared lost."""
    starts: list[tuple[str, Pose]] = []
    if last_good is not None:
        starts.append(("last_good", with_chain(pose, last_good, limb)))
    for angle in TWISTS_RAD:
        starts.append(("twist", twisted(sk, kin, pose, limb, angle)))
    other = next((o for o in limbs if o.name == _other_side(limb.name)), None)
    if other is not None and other.name not in lost:
        starts.append(("mirrored", mirrored(sk, pose, limb, other)))
    if limb.middle >= 0:
        ang = pose.angles.copy()
        lo, hi = sk.limits[sk.dof_offsets[limb.middle]]
        ang[limb.middle, 0] = np.clip(0.0, lo, hi)
        starts.append(("straightened", pose.replace(angles=ang)))
    for angle in TURNS_RAD:
        for d in limb.dofs:
            for sign in (1.0, -1.0):
                delta = np.zeros(sk.n_dof)
                delta[d] = sign * angle
                starts.append(("turn", apply_update(sk, pose, delta, kin)))
    return starts


def with_chain(pose: Pose, source: Pose, limb: Limb) -> Pose:
    """``pose`` with ``limb``'s chain (every joint it carries) taken from ``source``."""
    rot, ang = pose.rotations.copy(), pose.angles.copy()
    rot[limb.segments], ang[limb.segments] = (
        source.rotations[limb.segments],
        source.angles[limb.segments],
    )
    return pose.replace(rotations=rot, angles=ang)


def twisted(sk: Skeleton, kin: Kinematics, pose: Pose, limb: Limb, angle: float) -> Pose:
    """``pose`` with ``limb``'s root turned by ``angle`` about the bone from the root's centre to
    the middle joint's (the whole root for a limb without a middle joint: unchanged)."""
    if limb.middle < 0:
        return pose
    first = limb.joints[0]
    axis = kin.centres_world[limb.middle] - kin.centres_world[first]
    axis = axis / np.linalg.norm(axis)
    R_parent = kin.G_world_segment[sk.parents[first], :3, :3]
    turn = R_parent.T @ lie.so3_exp(angle * axis) @ R_parent  # in the parent's frame
    return with_root_rotation(sk, pose, limb, turn @ _root_rotation(sk, pose, limb))


def mirrored(sk: Skeleton, pose: Pose, limb: Limb, other: Limb) -> Pose:
    """``pose`` with ``limb``'s chain the mirror image of ``other``'s (joints paired by their
    names with Left and Right swapped)."""
    rot, ang = pose.rotations.copy(), pose.angles.copy()
    for j in np.flatnonzero(limb.segments):
        o = sk.index(_other_side(sk.names[j]))
        kind = JointKind(sk.kinds[j])
        if kind is JointKind.BALL:
            rot[j] = _MIRROR @ pose.rotations[o] @ _MIRROR
        elif kind in (JointKind.SADDLE, JointKind.REVOLUTE):
            # S R(a, t) S = R(S a, -t): the angle about this joint's axis b = +-S a is -+t
            for i in range(2 if kind is JointKind.SADDLE else 1):
                same = float(sk.axes_rest[j, i] @ (_MIRROR @ sk.axes_rest[o, i]))
                ang[j, i] = -np.sign(same) * pose.angles[o, i]
    return pose.replace(rotations=rot, angles=ang)


def _root_rotation(sk: Skeleton, pose: Pose, limb: Limb) -> Array:
    """The limb root's rotation in its parent's frame (a ball joint's, or the product of three
    revolute joints')."""
    R_local = local_rotations(sk, pose)
    R = np.eye(3)
    for j in limb.joints:
        R = R @ R_local[j]
    return R


def with_root_rotation(sk: Skeleton, pose: Pose, limb: Limb, R: Array) -> Pose:
    """``pose`` with ``limb``'s root rotation (in its parent's frame) set to ``R``: a ball
    joint's rotation, or three revolute joints' angles by the Euler decomposition of their axes
    (which must be signed world axes)."""
    if len(limb.joints) == 1:
        rot = pose.rotations.copy()
        rot[limb.joints[0]] = R
        return pose.replace(rotations=rot)
    from scipy.spatial.transform import Rotation  # deferred: scipy.spatial is slow to import

    seq, signs = euler_sequence(sk.axes_rest[limb.joints, 0], sk.names[limb.joints[0]])
    ang = pose.angles.copy()
    ang[limb.joints, 0] = Rotation.from_matrix(R).as_euler(seq) * signs
    return pose.replace(angles=ang)


def _other_side(name: str) -> str:
    if name.startswith("Left"):
        return "Right" + name[4:]
    if name.startswith("Right"):
        return "Left" + name[5:]
    return name
