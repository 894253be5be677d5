"""Generated motions for the synthetic studio."""

from __future__ import annotations

import numpy as np

from twistcap import lie
from twistcap.body.baseline import mirrored_angles, revolute_rotation
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose


def fast_arm_rotations(model: BodyModel, n_frames: int = 240, fps: float = 60.0) -> list[Pose]:
    """Fast arm rotations like the paper's real sequence: both shoulders sweep through large
    rotations, their middle revolute angle (about y, the three-revolute model's theta2) swinging
    through +-pi/2, the revolute model's singular configurations; elbows flex and extend; the
    torso sways a little. Sinusoids of incommensurate frequencies (0.23-0.5 Hz), so the arms visit
    many combinations; peak shoulder speed about 6.4 rad/s (0.11 rad per frame at 60 fps).

    Uses the default human's joint names.
    """
    sk = model.skeleton
    t = np.arange(n_frames) / fps
    rest = Pose.identity(sk)
    iR, iL = sk.index("RightArm"), sk.index("LeftArm")
    eR, eL = sk.index("RightForeArm"), sk.index("LeftForeArm")
    spine = sk.index("Spine")
    poses = []
    for ti in t:
        rot = rest.rotations.copy()
        ang = rest.angles.copy()
        w = 2 * np.pi * ti
        rot[iR] = revolute_rotation(
            [1.1 * np.sin(0.50 * w), 1.75 * np.sin(0.37 * w), 1.3 * np.sin(0.29 * w + 1.0)]
        )
        # the left arm mirrors a phase-shifted right arm
        left = [
            1.1 * np.sin(0.50 * w + 2.0),
            1.75 * np.sin(0.37 * w + 1.3),
            1.3 * np.sin(0.29 * w + 2.5),
        ]
        rot[iL] = revolute_rotation(mirrored_angles(left))
        ang[eR, 0] = 0.5 + 0.5 * np.sin(0.43 * w)
        ang[eL, 0] = 0.5 + 0.5 * np.sin(0.43 * w + 1.7)
        rot[spine] = lie.so3_exp([0.05 * np.sin(0.23 * w), 0.0, 0.25 * np.sin(0.31 * w)])
        root = lie.se3_from_rt(
            lie.so3_exp([0.0, 0.0, 0.2 * np.sin(0.13 * w)]), [0.03 * np.sin(0.2 * w), 0.0, 0.0]
        )
        poses.append(Pose(root, rot, ang))
    return poses
