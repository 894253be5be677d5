"""The starts of a lost limb's restarts, against closed forms: a twist turns the forearm about
the bone and leaves the elbow, a mirror is the reflection of the other arm, and the
three-revolute variant's starts have the ball model's geometry."""

from __future__ import annotations

import numpy as np
import pytest

from twistcap import lie
from twistcap.body import three_revolute_variant
from twistcap.body.poses import walk_pose
from twistcap.camera import studio_ring
from twistcap.sources.studio import StudioSource
from twistcap.track.icp import FrameFit, IcpOptions, SilhouetteFitter
from twistcap.track.limbs import limbs_of
from twistcap.track.recovery import recover_limbs, restart_due
from twistcap.track.restarts import (
    TURNS_RAD,
    TWISTS_RAD,
    limb_starts,
    mirrored,
    twisted,
    with_chain,
)

MIRROR = np.diag([-1.0, 1.0, 1.0])


def _bent_arm_pose(model):
    """The walk pose with the left elbow bent and the shoulder turned off every axis, so that a
    twist moves the forearm."""
    sk = model.skeleton
    pose = walk_pose(model)
    rot, ang = pose.rotations.copy(), pose.angles.copy()
    rot[sk.index("LeftArm")] = lie.so3_exp([0.4, -0.3, 0.5])
    ang[sk.index("LeftForeArm"), 0] = 1.2
    return pose.replace(rotations=rot, angles=ang)


def _limb(model, name):
    return {limb.name: limb for limb in limbs_of(model)}[name]


@pytest.mark.parametrize("angle", TWISTS_RAD)
def test_a_twist_turns_the_forearm_about_the_bone_and_keeps_the_elbow(human, angle):
    sk = human.skeleton
    pose = _bent_arm_pose(human)
    kin = human.kinematics(pose)
    limb = _limb(human, "LeftArm")
    out = human.kinematics(twisted(sk, kin, pose, limb, angle)).centres_world
    shoulder, elbow = kin.centres_world[sk.index("LeftArm")], kin.centres_world[limb.middle]
    axis = (elbow - shoulder) / np.linalg.norm(elbow - shoulder)
    R = lie.so3_exp(angle * axis)  # Rodrigues about the bone through the shoulder
    wrist = kin.centres_world[sk.index("LeftHand")]
    np.testing.assert_allclose(out[limb.middle], elbow, atol=1e-12)
    np.testing.assert_allclose(out[sk.index("LeftHand")], shoulder + R @ (wrist - shoulder),
                               atol=1e-12)  # fmt: skip
    assert np.linalg.norm(out[sk.index("LeftHand")] - wrist) > 0.1  # metres: it did move
    others = ~limb.segments
    np.testing.assert_allclose(out[others], kin.centres_world[others], atol=1e-15)


def test_the_three_revolute_starts_have_the_ball_models_geometry(human):
    variant = three_revolute_variant(human)
    ball_pose = _bent_arm_pose(human)
    pose = variant.from_ball_pose(ball_pose)
    vs, sk = variant.model.skeleton, human.skeleton
    kin_b, kin_r = human.kinematics(ball_pose), variant.model.kinematics(pose)
    limb_b, limb_r = _limb(human, "LeftArm"), _limb(variant.model, "LeftArm")
    for angle in TWISTS_RAD:
        want = human.kinematics(twisted(sk, kin_b, ball_pose, limb_b, angle)).centres_world
        got = variant.to_ball_pose(twisted(vs, kin_r, pose, limb_r, angle))
        np.testing.assert_allclose(human.kinematics(got).centres_world, want, atol=1e-9)
    want = human.kinematics(mirrored(sk, ball_pose, _limb(human, "RightArm"), limb_b))
    got = variant.to_ball_pose(mirrored(vs, pose, _limb(variant.model, "RightArm"), limb_r))
    np.testing.assert_allclose(human.kinematics(got).centres_world, want.centres_world, atol=1e-9)


@pytest.mark.parametrize("kind", ["ball", "revolute3"])
def test_a_mirrored_arm_is_the_reflection_of_the_other(human, kind):
    """With the torso upright and unturned, the right arm made from the left one has the left
    arm's joint centres reflected through the sagittal plane (the rest body is symmetric)."""
    variant = three_revolute_variant(human) if kind == "revolute3" else None
    model = variant.model if variant else human
    sk = human.skeleton
    ball_pose = _bent_arm_pose(human)
    rot = ball_pose.rotations.copy()
    rot[sk.index("Spine")] = np.eye(3)
    ang = ball_pose.angles.copy()
    ang[sk.index("LeftHand")] = (0.4, -0.3)  # the wrist's saddle too
    ball_pose = ball_pose.replace(rotations=rot, angles=ang)
    pose = variant.from_ball_pose(ball_pose) if variant else ball_pose
    out = mirrored(model.skeleton, pose, _limb(model, "RightArm"), _limb(model, "LeftArm"))
    centres = human.kinematics(variant.to_ball_pose(out) if variant else out).centres_world
    for left, right in (("LeftForeArm", "RightForeArm"), ("LeftHand", "RightHand")):
        np.testing.assert_allclose(centres[sk.index(right)], MIRROR @ centres[sk.index(left)],
                                   atol=1e-9)  # fmt: skip
    # the hand's orientation is mirrored too: compare a point off the wrist's axis
    G = human.kinematics(variant.to_ball_pose(out) if variant else out).G_world_segment
    p = np.array([0.05, -0.03, -0.08])
    tip_l = G[sk.index("LeftHand"), :3, :3] @ p + G[sk.index("LeftHand"), :3, 3]
    tip_r = G[sk.index("RightHand"), :3, :3] @ (MIRROR @ p) + G[sk.index("RightHand"), :3, 3]
    np.testing.assert_allclose(tip_r, MIRROR @ tip_l, atol=1e-9)


def test_the_starts_change_only_the_limb_and_come_in_the_documented_number(human):
    sk = human.skeleton
    pose = _bent_arm_pose(human)
    kin = human.kinematics(pose)
    limbs = limbs_of(human)
    limb = _limb(human, "LeftArm")
    earlier = walk_pose(human)
    starts = limb_starts(sk, kin, pose, limb, limbs, earlier, lost=("LeftArm",))
    kinds = [k for k, _ in starts]
    n_turns = len(TURNS_RAD) * 3 * 2
    assert (
        kinds == ["last_good"] + ["twist"] * 3 + ["mirrored", "straightened"] + ["turn"] * n_turns
    )
    for _, start in starts:
        np.testing.assert_array_equal(
            start.rotations[~limb.segments], pose.rotations[~limb.segments]
        )
        np.testing.assert_array_equal(start.angles[~limb.segments], pose.angles[~limb.segments])
        np.testing.assert_array_equal(start.root, pose.root)
    last = with_chain(pose, earlier, limb)
    np.testing.assert_array_equal(last.rotations[limb.segments], earlier.rotations[limb.segments])
    straight = dict(starts)["straightened"]
    assert straight.angles[sk.index("LeftForeArm"), 0] == 0.0
    # no mirror from a limb that is lost itself, no last good pose without one
    both = limb_starts(sk, kin, pose, limb, limbs, None, lost=("LeftArm", "RightArm"))
    assert [k for k, _ in both].count("mirrored") == 0 and "last_good" not in dict(both)


def test_an_arm_twisted_the_wrong_way_is_found_by_the_twist(human):
    """A frame's fit whose upper arm is twisted half a turn about itself, the forearm bent the
    other way and out of the silhouettes: the limb check declares it lost, the turns of the
    shoulder alone (all the recovery had before the twists) do not bring it back, the twist
    does. (Once ICP has fitted this start, its forearm's share outside the silhouettes falls
    under the check's threshold: that loss is not declared.)"""
    rig = studio_ring()
    sk = human.skeleton
    truth = _bent_arm_pose(human)
    views = StudioSource(human, rig, [truth]).views(0)
    limb = _limb(human, "LeftArm")
    wrong = twisted(sk, human.kinematics(truth), truth, limb, np.pi)
    fitter = SilhouetteFitter(human, rig, IcpOptions(threads=1))
    contours = [v.contour for v in views]
    centres = human.kinematics(truth).centres_world

    def error_m(pose):
        return np.linalg.norm(human.kinematics(pose).centres_world - centres, axis=1).max()

    assert error_m(fitter.fit(contours, wrong).pose) > 0.15  # ICP alone keeps the twist
    starts = limb_starts(sk, human.kinematics(wrong), wrong, limb, limbs_of(human), None, ())
    turned = [error_m(fitter.fit(contours, s).pose) for k, s in starts if k == "turn"]
    assert min(turned) > 0.1
    fit = FrameFit(wrong, 1, 1, 1.0, np.zeros(len(rig), np.int64), 1.0)
    kept, rec = recover_limbs(fitter, views, fit)
    fitter.close()
    assert rec.suspects == ("LeftArm",) and rec.replaced_by == "LeftArm"
    assert rec.start == "twist"
    assert error_m(kept.pose) < 0.01


def test_a_limb_that_stays_lost_is_restarted_ever_more_rarely(human):
    """In the 1st, 2nd, 4th, 8th and 16th frame of a run of frames declared lost, then every
    16th; a limb not due is still named a suspect but not refitted."""
    due = [n for n in range(80) if restart_due(n)]
    assert due == [0, 1, 3, 7, 15, 31, 47, 63, 79]
    rig = studio_ring(4)
    truth = _bent_arm_pose(human)
    views = StudioSource(human, rig, [truth]).views(0)
    wrong = twisted(human.skeleton, human.kinematics(truth), truth, _limb(human, "LeftArm"), np.pi)
    fit = FrameFit(wrong, 1, 1, 1.0, np.zeros(len(rig), np.int64), 1.0)
    fitter = SilhouetteFitter(human, rig, IcpOptions(threads=1))
    for before, restarted in ((2, False), (3, True)):
        kept, rec = recover_limbs(fitter, views, fit, declared_before={"LeftArm": before})
        assert rec.suspects == ("LeftArm",)
        assert (rec.restarts > 0) is restarted and (kept is not fit) is restarted
    fitter.close()
