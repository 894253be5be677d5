"""Lost-limb recovery: suspect limbs found from the silhouettes, restarts that bring them back."""

from __future__ import annotations

import numpy as np
import pytest

from twistcap.body import three_revolute_variant
from twistcap.body.kinematics import apply_update
from twistcap.body.poses import walk_pose
from twistcap.camera import studio_ring
from twistcap.render.raster import rasterize
from twistcap.sources.studio import StudioSource
from twistcap.track import limbs, recovery
from twistcap.track.icp import FrameFit, IcpOptions, SilhouetteFitter
from twistcap.track.limb_check import check_limbs
from twistcap.track.limbs import limbs_of
from twistcap.track.recovery import recover_limbs

RIG = studio_ring()


def _turned(model, pose, joint: str, axis: int, angle: float):
    """``pose`` with the ball joint ``joint`` turned by ``angle`` about world axis ``axis``."""
    sk = model.skeleton
    delta = np.zeros(sk.n_dof)
    delta[sk.dof_offsets[sk.index(joint)] + axis] = angle
    return apply_update(sk, pose, delta)


def test_limbs_of_both_models_name_the_same_segments(human):
    sk = human.skeleton
    limbs = {limb.name: limb for limb in limbs_of(human)}
    assert set(limbs) == {"LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg"}
    left_arm = limbs["LeftArm"]
    assert left_arm.dofs.tolist() == list(sk.dof_offsets[sk.index("LeftArm")] + np.arange(3))
    carried = {sk.names[s] for s in np.flatnonzero(left_arm.segments)}
    assert carried == {"LeftArm", "LeftForeArm", "LeftHand"}
    variant = three_revolute_variant(human).model
    rl = {limb.name: limb for limb in limbs_of(variant)}["LeftArm"]
    vs = variant.skeleton
    assert rl.dofs.tolist() == [vs.dof_offsets[vs.index(f"LeftArm.r{i}")] for i in (1, 2, 3)]
    carried = {vs.names[s] for s in np.flatnonzero(rl.segments)}
    assert carried == {"LeftArm.r1", "LeftArm.r2", "LeftArm.r3", "LeftForeArm", "LeftHand"}


def _scores(human, pose, views, limbs):
    check = check_limbs(human, RIG, pose, views, limbs)
    return float(np.nanmean(check.iou)), check.outside_share


def test_the_limb_check_scores_find_the_limb_that_is_off(human):
    truth = walk_pose(human)
    views = StudioSource(human, RIG, [truth]).views(0)
    limbs = limbs_of(human)
    iou, share = _scores(human, truth, views, limbs)
    assert iou == pytest.approx(1.0, abs=1e-12)  # the studio renders with the same rasteriser
    np.testing.assert_allclose(share, 0.0, atol=1e-12)
    off = _turned(human, truth, "LeftArm", 0, 0.8)
    iou_off, share_off = _scores(human, off, views, limbs)
    names = [limb.name for limb in limbs]
    assert iou_off < 0.97
    # the mean IoU is the views' own IoU of the full-image masks
    verts = human.vertices(off)
    reference = []
    for cam, view in zip(RIG, views, strict=True):
        model_mask = rasterize(cam, verts, human.mesh.faces).mask
        seen = view.mask.full()
        reference.append((model_mask & seen).sum() / (model_mask | seen).sum())
    assert iou_off == pytest.approx(float(np.mean(reference)), abs=1e-12)
    assert share_off[names.index("LeftArm")] > 0.25
    for name in ("RightArm", "LeftUpLeg", "RightUpLeg"):
        assert share_off[names.index(name)] < 0.02, name


def test_a_lost_arm_is_brought_back_and_a_good_fit_is_left_alone(human):
    truth = walk_pose(human)
    views = StudioSource(human, RIG, [truth]).views(0)
    fitter = SilhouetteFitter(human, RIG, IcpOptions(threads=1))
    # a fit whose left arm is lost: turned 0.8 rad away from the silhouettes
    lost = _turned(human, truth, "LeftArm", 0, 0.8)
    zeros = np.zeros(len(RIG), np.int64)
    fit = FrameFit(lost, 1, 1, 1.0, zeros, 1.0)
    kept, rec = recover_limbs(fitter, views, fit)
    assert rec.suspects == ("LeftArm",)
    assert rec.replaced_by == "LeftArm"
    assert rec.restarts == 17  # 3 twists, the mirror, the straightened elbow, 12 turns
    assert rec.iou_after > rec.iou_before + recovery.MIN_GAIN
    err = np.linalg.norm(
        human.kinematics(kept.pose).centres_world - human.kinematics(truth).centres_world, axis=1
    )
    assert err.max() < 0.01  # metres: every joint back, the hand included
    _assert_same_check(rec.check, check_limbs(human, RIG, kept.pose, views, limbs_of(human)))
    # the truth itself has nothing suspect: the fit is returned as it is
    good = FrameFit(truth, 1, 1, 0.0, zeros, 1.0)
    same, rec = recover_limbs(fitter, views, good)
    assert same is good and rec.suspects == () and rec.restarts == 0
    _assert_same_check(rec.check, check_limbs(human, RIG, truth, views, limbs_of(human)))
    fitter.close()


def _assert_same_check(carried, fresh):
    """The check a recovery carries is the kept fit's, bit for bit."""
    for name in ("iou", "outside_share", "unexplained_share"):
        np.testing.assert_array_equal(getattr(carried, name), getattr(fresh, name))
    assert carried.lost == fresh.lost
    for a, b in zip(carried.model_px, fresh.model_px, strict=True):
        np.testing.assert_array_equal(a.bits, b.bits)
        assert a.origin == b.origin and a.image_size == b.image_size


def test_the_three_revolute_variant_recovers_too(human):
    variant = three_revolute_variant(human)
    model = variant.model
    truth_b = walk_pose(human)
    truth = variant.from_ball_pose(truth_b)
    views = StudioSource(human, RIG, [truth_b]).views(0)
    sk = model.skeleton
    delta = np.zeros(sk.n_dof)
    delta[sk.dof_offsets[sk.index("LeftArm.r1")]] = 0.8
    lost = apply_update(sk, truth, delta)
    fitter = SilhouetteFitter(model, RIG, IcpOptions(threads=1))
    zeros = np.zeros(len(RIG), np.int64)
    kept, rec = recover_limbs(fitter, views, FrameFit(lost, 1, 1, 1.0, zeros, 1.0))
    fitter.close()
    assert rec.suspects == ("LeftArm",) and rec.replaced_by == "LeftArm"
    err = np.linalg.norm(
        model.kinematics(kept.pose).centres_world - model.kinematics(truth).centres_world, axis=1
    )
    assert err.max() < 0.01


def test_a_model_without_the_limbs_is_refused(human, monkeypatch):
    monkeypatch.setattr(limbs, "LIMB_ROOTS", ("Tail",))  # limbs the model does not have
    fitter = SilhouetteFitter(human, RIG, IcpOptions(threads=1))
    views = StudioSource(human, RIG, [walk_pose(human)]).views(0)
    fit = FrameFit(walk_pose(human), 1, 1, 0.0, np.zeros(len(RIG), np.int64), 1.0)
    with pytest.raises(ValueError, match="none of the limbs"):
        recover_limbs(fitter, views, fit)
    fitter.close()


def test_run_tracking_restarts_a_lost_arm_and_says_so(human, tmp_path):
    """A run that starts with the left arm turned 1.2 rad away about its second direction:
    plain ICP keeps it lost and the limb check declares it so in both frames; the restarts bring
    it back in the first frame, the check then declares nothing, and the run's summary records
    it. (About the first direction, the tangent-plane matches bring a 1.2 rad
    turn back without restarts; the ray matches did not.)"""
    from twistcap.run.tracking import Display, RunOptions, run_tracking

    rig = studio_ring(4)
    truth = walk_pose(human)
    source = StudioSource(human, rig, [truth, truth])
    start = _turned(human, truth, "LeftArm", 1, -1.2)
    worst = {}
    for enabled in (False, True):
        s = run_tracking(
            human, rig, source, start, tmp_path / str(enabled), 60.0,
            IcpOptions(threads=1, recover_limbs=enabled), RunOptions(overlay_video=False),
            truth=source.truth(), display=Display(progress=False),
        )  # fmt: skip
        worst[enabled] = s["max_joint_error_mm"]
        if enabled:
            rec = s["limb_recoveries_this_session"]["0"]
            assert rec["suspects"] == ["LeftArm"] and rec["replaced_by"] == "LeftArm"
            assert rec["iou_after"] > rec["iou_before"] + 0.01
            assert s["limbs_replaced_this_session"] == 1
            assert s["frames_with_a_limb_lost"] == []  # the check passes the recovered fit
        else:
            assert "limb_recoveries_this_session" not in s
            # the check, from the images alone, declares the arm lost in both frames
            assert s["limbs_lost"] == {"LeftArm": {"frames": 2, "longest_run": 2}}
            assert s["frames_with_a_limb_lost"] == [0, 1]
    assert worst[False] > 150.0  # millimetres: plain ICP leaves the arm lost
    assert worst[True] < 50.0
