"""Named example poses of a model, built from its joint names and rest geometry, for pictures,
tests and benchmarks. They work on any model with the default human's joint names."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose

Array = NDArray[np.float64]


def rotation_between(a: ArrayLike, b: ArrayLike) -> Array:
    """The shortest rotation ``(3, 3)`` taking direction ``a`` to direction ``b``."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    angle = np.arctan2(s, a @ b)
    if s < 1e-12:
        if a @ b > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return lie.so3_exp(np.pi * perp / np.linalg.norm(perp))
    return lie.so3_exp(axis / s * angle)


def _bone(model: BodyModel, joint: str, child: str) -> Array:
    sk = model.skeleton
    return sk.centres_rest[sk.index(child)] - sk.centres_rest[sk.index(joint)]


def _elbow_bend(model: BodyModel, side: str) -> float:
    u = _bone(model, f"{side}Arm", f"{side}ForeArm")
    d = _bone(model, f"{side}ForeArm", f"{side}Hand")
    return float(np.arccos(np.clip(u @ d / np.linalg.norm(u) / np.linalg.norm(d), -1, 1)))


def rest_pose(model: BodyModel) -> Pose:
    """The model's rest pose (the A-pose for the default human)."""
    return Pose.identity(model.skeleton)


def t_pose(model: BodyModel) -> Pose:
    """Arms straight and horizontal, sideways."""
    sk = model.skeleton
    pose = Pose.identity(sk)
    rot = pose.rotations.copy()
    ang = pose.angles.copy()
    for side, out in (("Left", (1.0, 0.0, 0.0)), ("Right", (-1.0, 0.0, 0.0))):
        ang[sk.index(f"{side}ForeArm"), 0] = -_elbow_bend(model, side)
        rot[sk.index(f"{side}Arm")] = rotation_between(
            _bone(model, f"{side}Arm", f"{side}ForeArm"), out
        )
    return pose.replace(rotations=rot, angles=ang)


def reach_pose(model: BodyModel) -> Pose:
    """Right arm overhead, left arm forward with the elbow bent, left knee raised, torso and
    head turned, the whole body turned and moved."""
    sk = model.skeleton
    pose = Pose.identity(sk)
    rot = pose.rotations.copy()
    ang = pose.angles.copy()
    rot[sk.index("RightArm")] = rotation_between(
        _bone(model, "RightArm", "RightForeArm"), (-0.25, -0.15, 1.0)
    )
    ang[sk.index("RightForeArm"), 0] = 0.3 - _elbow_bend(model, "Right")
    rot[sk.index("LeftArm")] = rotation_between(
        _bone(model, "LeftArm", "LeftForeArm"), (0.15, -1.0, -0.1)
    )
    ang[sk.index("LeftForeArm"), 0] = 0.9
    ang[sk.index("LeftHand")] = (0.4, 0.2)
    rot[sk.index("LeftUpLeg")] = lie.so3_exp([-1.1, 0.0, 0.1])
    ang[sk.index("LeftLeg"), 0] = 1.4
    ang[sk.index("LeftFoot")] = (-0.3, 0.1)
    rot[sk.index("RightUpLeg")] = lie.so3_exp([0.25, 0.0, -0.05])
    ang[sk.index("RightLeg"), 0] = 0.3
    rot[sk.index("Spine")] = lie.so3_exp([0.1, 0.0, 0.35])
    rot[sk.index("LowerBack")] = lie.so3_exp([0.15, 0.05, 0.0])
    rot[sk.index("Neck")] = lie.so3_exp([0.2, 0.0, -0.5])
    root = lie.se3_from_rt(lie.so3_exp([0.0, 0.0, 0.6]), [0.1, -0.05, 0.0])
    return Pose(root, rot, ang)


def walk_pose(model: BodyModel) -> Pose:
    """Mid-stride: left leg forward, right leg back, arms swinging opposite."""
    sk = model.skeleton
    pose = Pose.identity(sk)
    rot = pose.rotations.copy()
    ang = pose.angles.copy()
    rot[sk.index("LeftUpLeg")] = lie.so3_exp([-0.45, 0.0, 0.0])
    ang[sk.index("LeftLeg"), 0] = 0.15
    rot[sk.index("RightUpLeg")] = lie.so3_exp([0.35, 0.0, 0.0])
    ang[sk.index("RightLeg"), 0] = 0.6
    ang[sk.index("RightFoot")] = (-0.3, 0.0)
    rot[sk.index("LeftArm")] = lie.so3_exp([0.4, 0.0, 0.0])
    rot[sk.index("RightArm")] = lie.so3_exp([-0.5, 0.0, 0.0])
    ang[sk.index("RightForeArm"), 0] = 0.5
    rot[sk.index("Spine")] = lie.so3_exp([0.0, 0.0, -0.15])
    return pose.replace(rotations=rot, angles=ang)


EXAMPLE_POSES: dict[str, Callable[[BodyModel], Pose]] = {
    "rest": rest_pose,
    "t": t_pose,
    "walk": walk_pose,
    "reach": reach_pose,
}
