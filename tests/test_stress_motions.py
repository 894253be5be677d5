"""The stress set's generated motions: what each target means, measured on the posed body
(joint centres, segment motions, mesh), and how the demo names and counts them."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import with_
from twistcap.app.demo import ARMS_ALL_FRAMES, motion_frames, motion_names, short_clips
from twistcap.body.pose import Pose
from twistcap.config import DemoConfig
from twistcap.options import OptionError
from twistcap.synth.stress import (
    STRESS,
    Targets,
    _arm_direction,
    _Builder,
    stress_frames,
    stress_motion,
)

SIDES = ("Left", "Right")
MIRROR = np.array([-1.0, 1.0, 1.0])  # x -> -x: the right side from the left


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    c = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


@pytest.fixture(scope="module")
def builder(human):
    return _Builder(human)


TARGETS = [
    Targets(arm_elevation=(1.3, 0.4), arm_azimuth=(2.0, -1.0), elbow=(1.1, 0.3),
            bend=((-1.0, 0.0, 0.0), (0.0, -1.0, 0.5)), hip_flexion=(0.7, 0.2),
            hip_abduction=(0.1, 0.3), knee=(1.2, 0.4)),
    Targets(arm_elevation=(2.8, 2.8), elbow=(0.1, 0.1), hip_abduction=(0.3, 0.3)),
]  # fmt: skip


@pytest.mark.parametrize("tg", TARGETS)
def test_the_limbs_point_and_bend_as_the_targets_say(human, builder, tg):
    """Upright (no yaw, pitch or trunk flexion): each upper arm lies along its elevation and
    azimuth, mirrored for the right; the elbow and knee bend by their angles from straight;
    the forearm leaves the upper arm towards ``bend``; each thigh is flexed and abducted."""
    J = human.joint_centres(builder.pose(tg))
    at = {n: J[human.skeleton.index(n)] for n in human.skeleton.names}
    for side, name in enumerate(SIDES):
        m = MIRROR if side else np.ones(3)
        upper = at[f"{name}ForeArm"] - at[f"{name}Arm"]
        fore = at[f"{name}Hand"] - at[f"{name}ForeArm"]
        aim = _arm_direction(tg.arm_elevation[side], tg.arm_azimuth[side]) * m
        assert _angle(upper, aim) < 1e-9
        assert _angle(upper, fore) == pytest.approx(tg.elbow[side], abs=1e-9)
        across = fore - (fore @ upper) * upper / (upper @ upper)
        bend = np.asarray(tg.bend[side]) * m
        bend_across = bend - (bend @ upper) * upper / (upper @ upper)
        assert _angle(across, bend_across) < 1e-6
        thigh = at[f"{name}Leg"] - at[f"{name}UpLeg"]
        shank = at[f"{name}Foot"] - at[f"{name}Leg"]
        rest_thigh = human.skeleton.centres_rest[human.skeleton.index(f"{name}Leg")] - \
            human.skeleton.centres_rest[human.skeleton.index(f"{name}UpLeg")]  # fmt: skip
        # flexion about x, then abduction about y, applied to the rest thigh
        c, s = np.cos(tg.hip_flexion[side]), np.sin(tg.hip_flexion[side])
        a = tg.hip_abduction[side] * (1 if side else -1)
        Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        Rx = np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
        assert _angle(thigh, Rx @ Ry @ rest_thigh) < 1e-9
        rest_shank = human.skeleton.centres_rest[human.skeleton.index(f"{name}Foot")] - \
            human.skeleton.centres_rest[human.skeleton.index(f"{name}Leg")]  # fmt: skip
        assert _angle(thigh, shank) == pytest.approx(
            _angle(rest_thigh, rest_shank) + tg.knee[side], abs=0.05
        )  # the knee's axis tilts


@pytest.mark.parametrize("name", ["crouch", "hop", "kick", "turn"])
def test_feet_stay_planted_level_and_on_the_floor(human, builder, name):
    """Frame by frame: the planted foot (or the feet's midpoint) keeps its rest place on the
    floor, moved by the motion's travel; the body's lowest vertex is the floor plus the
    flight; a foot whose ankle is not given stays level."""
    targets, _ = STRESS[name]
    poses = stress_motion(human, name)
    sk = human.skeleton
    feet = [sk.index("LeftFoot"), sk.index("RightFoot")]
    rest = human.joint_centres(Pose.identity(sk))[feet]
    floor = human.vertices(Pose.identity(sk))[:, 2].min()
    for k in range(0, len(poses), 7):
        tg = targets(k / 60.0)
        kin = human.kinematics(poses[k])
        which = {"left": [0], "right": [1], "both": [0, 1]}[tg.planted]
        moved = kin.centres_world[feet][which].mean(axis=0) - rest[which].mean(axis=0)
        np.testing.assert_allclose(moved[:2], tg.travel_m, atol=1e-9)
        assert human.vertices(poses[k])[:, 2].min() - floor == pytest.approx(tg.air_m, abs=1e-9)
        for side, j in enumerate(feet):
            if tg.ankle[side] is None:
                toe = kin.G_world_segment[j, :3, :3] @ np.array([0.0, -1.0, 0.0])
                assert abs(toe[2]) < 1e-9
                ahead = np.array([np.sin(tg.yaw), -np.cos(tg.yaw), 0.0])  # forward, turned
                assert toe @ ahead > 0.95  # and the toes point ahead


def test_every_stress_motion_has_its_length_and_holds_its_last_pose(human):
    for name in STRESS:
        n = stress_frames(name)
        poses = stress_motion(human, name, n + 3)
        assert len(poses) == n + 3 and len(stress_motion(human, name)) == n
        np.testing.assert_array_equal(poses[-1].rotations, poses[n - 1].rotations)
        np.testing.assert_array_equal(poses[-1].root, poses[n - 1].root)


def test_the_demo_names_and_counts_its_motions():
    cfg = DemoConfig()
    assert motion_names(cfg) == ["cmu_131_01", "fast_arm_rotations"]
    stress = with_(cfg, studio={"motions": ("stress",), "frames": "all"})
    assert motion_names(stress) == ["cmu_131_01", "fast_arm_rotations", *STRESS]
    assert motion_frames(stress, "fast_arm_rotations") == ARMS_ALL_FRAMES
    assert motion_frames(stress, "hop") == stress_frames("hop")
    assert short_clips(stress) == {}
    some = with_(cfg, studio={"motions": ("kick", "hop"), "frames": 320})
    assert motion_names(some) == ["kick", "hop"]
    assert motion_frames(some, "kick") == stress_frames("kick") < 320
    assert short_clips(some) == {"kick": stress_frames("kick")}
    with pytest.raises(OptionError, match="kiick"):
        with_(cfg, studio={"motions": ("hop", "kiick")})
    with pytest.raises(OptionError, match="once each"):
        with_(cfg, studio={"motions": ("hop", "hop")})
