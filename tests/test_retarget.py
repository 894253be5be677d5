"""Retargeting CMU BVH motion onto the default human."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twistcap import lie
from twistcap.synth.bvh import load_bvh
from twistcap.synth.retarget import (
    CMU_TO_DEFAULT_HUMAN,
    Y_UP_TO_Z_UP,
    retarget_bvh,
    revolute_angle,
    saddle_angles,
    smallest_rotation,
)

CLIP = Path(__file__).parent / "data" / "cmu_131_01_first40.bvh"
BALL_BONES = [  # (model joint, its bone's end) for segments that a ball joint drives
    ("LeftArm", "LeftForeArm"),
    ("RightArm", "RightForeArm"),
    ("LeftUpLeg", "LeftLeg"),
    ("RightUpLeg", "RightLeg"),
]  # (the spine is not in the list: its BVH bone end also moves with the BVH's neck joints)


@pytest.fixture(scope="module")
def clip():
    return load_bvh(CLIP)


def _angle(a, b):
    # atan2 of |a x b| and a . b: accurate at small angles, where arccos is not
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def test_axis_map_is_a_rotation_that_puts_y_up_on_z_up():
    C = Y_UP_TO_Z_UP
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(C) == pytest.approx(1.0)
    np.testing.assert_array_equal(C @ [0, 1, 0], [0, 0, 1])  # up stays up
    np.testing.assert_array_equal(C @ [0, 0, 1], [0, -1, 0])  # facing +z -> facing -y
    np.testing.assert_array_equal(C @ [1, 0, 0], [1, 0, 0])  # left stays +x


def test_smallest_rotation_turns_a_onto_b_about_their_normal(rng):
    for _ in range(20):
        a, b = rng.normal(size=(2, 3))
        R = smallest_rotation(a, b)
        np.testing.assert_allclose(R @ a / np.linalg.norm(a), b / np.linalg.norm(b), atol=1e-12)
        w = lie.so3_log(R)
        assert abs(np.dot(w, a)) < 1e-10 and abs(np.dot(w, b)) < 1e-10
    R = smallest_rotation([1, 0, 0], [-1, 0, 0])
    np.testing.assert_allclose(R @ [1, 0, 0], [-1, 0, 0], atol=1e-12)


def test_one_axis_fit_recovers_the_angle_and_is_the_nearest(rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    for t in (-3.0, -0.4, 0.0, 1.2, 3.1):
        assert revolute_angle(lie.so3_exp(axis * t), axis) == pytest.approx(t, abs=1e-12)
    # a rotation off the axis: the fitted angle beats a fine grid of angles
    R = Rotation.random(random_state=3).as_matrix()
    t = revolute_angle(R, axis)
    grid = np.linspace(-np.pi, np.pi, 2001)
    dist = [np.linalg.norm(lie.so3_exp(axis * g) - R) for g in grid]
    assert np.linalg.norm(lie.so3_exp(axis * t) - R) <= min(dist) + 1e-12


def test_two_axis_fit_recovers_saddle_angles():
    a1, a2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.6, 0.8])
    for t1, t2 in ((0.3, -0.7), (-1.0, 0.5), (0.0, 0.0)):
        R = lie.so3_exp(a1 * t1) @ lie.so3_exp(a2 * t2)
        np.testing.assert_allclose(saddle_angles(R, a1, a2, 60), (t1, t2), atol=1e-8)


def test_ball_joint_segments_follow_the_bvh_bones_exactly(clip, human):
    """A ball joint can take any rotation, so its bone points along the BVH's bone (converted to
    z-up) at every frame; revolute segments come close."""
    rt = retarget_bvh(clip, human)
    C = Y_UP_TO_Z_UP
    P_bvh = clip.world_positions(rt.frames) @ C.T
    sk = human.skeleton
    for k, pose in enumerate(rt.poses):
        X = human.joint_centres(pose)
        for a, b in BALL_BONES:
            ba = clip.index(CMU_TO_DEFAULT_HUMAN[a])
            bb = clip.index(CMU_TO_DEFAULT_HUMAN[b])
            err = _angle(X[sk.index(b)] - X[sk.index(a)], P_bvh[k, bb] - P_bvh[k, ba])
            assert err < 1e-9, (k, a, err)
    # the forearms and shanks hang on one-axis joints: near, not exact
    errs = []
    for pose_k, pose in enumerate(rt.poses):
        X = human.joint_centres(pose)
        for a, b in (("LeftForeArm", "LeftHand"), ("RightLeg", "RightFoot")):
            ba = clip.index(CMU_TO_DEFAULT_HUMAN[a])
            bb = clip.index(CMU_TO_DEFAULT_HUMAN[b])
            errs.append(
                _angle(X[sk.index(b)] - X[sk.index(a)], P_bvh[pose_k, bb] - P_bvh[pose_k, ba])
            )
    assert np.degrees(np.median(errs)) < 10.0


def test_root_is_scaled_centred_and_on_the_floor(clip, human):
    rt = retarget_bvh(clip, human)
    # the default scale makes the legs the model's length; the CMU FAQ gives about 0.056 m/unit
    assert rt.scale == pytest.approx(0.056, rel=0.05)
    hips = np.array([human.joint_centres(p)[0] for p in rt.poses])
    np.testing.assert_allclose(hips[:, :2].mean(axis=0), 0.0, atol=1e-12)
    P = clip.world_positions(rt.frames) @ Y_UP_TO_Z_UP.T * rt.scale
    # the root's path is the BVH's, scaled, up to one shift
    np.testing.assert_allclose(np.ptp(hips - P[:, 0], axis=0), 0.0, atol=1e-9)
    feet = [human.skeleton.index(n) for n in ("LeftFoot", "RightFoot")]
    low = min(human.joint_centres(p)[feet, 2].min() for p in rt.poses)
    assert low == pytest.approx(human.skeleton.centres_rest[feet, 2].mean(), abs=1e-12)


def test_frames_and_stride_select_bvh_frames(clip, human):
    rt = retarget_bvh(clip, human, frames=slice(4, 30), stride=3)
    np.testing.assert_array_equal(rt.frames, np.arange(4, 30, 3))
    assert rt.fps == pytest.approx(clip.fps / 3)
    assert len(rt.poses) == rt.frames.size


def test_joint_limits_hold_after_retargeting(clip, human):
    sk = human.skeleton
    lim = sk.limited_angles
    for pose in retarget_bvh(clip, human).poses:
        v = pose.angles[lim.joint, lim.column]
        assert np.all(v >= lim.lo - 1e-12) and np.all(v <= lim.hi + 1e-12)


def test_bad_maps_and_selections_name_the_problem(clip, human):
    bad = dict(CMU_TO_DEFAULT_HUMAN, LeftArm="NoSuchJoint")
    with pytest.raises(ValueError, match=r"no joint 'NoSuchJoint'.*'LeftArm'"):
        retarget_bvh(clip, human, bad)
    partial = {k: v for k, v in CMU_TO_DEFAULT_HUMAN.items() if k != "Neck"}
    with pytest.raises(ValueError, match=r"does not map the model joints \['Neck'\]"):
        retarget_bvh(clip, human, partial)
    with pytest.raises(ValueError, match="no BVH frames"):
        retarget_bvh(clip, human, frames=slice(100, 200))
    with pytest.raises(ValueError, match="stride"):
        retarget_bvh(clip, human, stride=0)
