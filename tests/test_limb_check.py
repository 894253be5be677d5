"""The limb check against the studio's exact silhouettes: nothing declared at the true pose or
with a dilated segmentation; an arm the images do not hold, and an arm the model does not
cover, each declared by its own rule."""

from __future__ import annotations

import numpy as np

from tests.test_recovery import _turned
from twistcap.body.poses import walk_pose
from twistcap.camera import studio_ring
from twistcap.sources.studio import StudioSource
from twistcap.synth.noise import NoiseSpec
from twistcap.track import limb_check
from twistcap.track.limb_check import check_limbs
from twistcap.track.limbs import limbs_of

RIG = studio_ring()


def test_the_true_pose_and_a_dilated_segmentation_declare_nothing(human):
    truth = walk_pose(human)
    limbs = limbs_of(human)
    exact = check_limbs(human, RIG, truth, StudioSource(human, RIG, [truth]).views(0), limbs)
    np.testing.assert_allclose(exact.iou, 1.0, atol=1e-12)
    np.testing.assert_allclose(exact.outside_share, 0.0, atol=1e-12)
    np.testing.assert_allclose(exact.unexplained_share, 0.0, atol=1e-12)
    assert exact.lost == ()
    wide = StudioSource(human, RIG, [truth], NoiseSpec.parse("dilation")).views(0)
    dilated = check_limbs(human, RIG, truth, wide, limbs)
    assert dilated.lost == () and dilated.unexplained_share.max() < 0.01  # the band is opened


def test_an_arm_outside_the_silhouettes_is_declared(human):
    """The fit's left arm turned 0.8 rad away from the images' arm: most of it outside."""
    truth = walk_pose(human)
    views = StudioSource(human, RIG, [truth]).views(0)
    limbs = limbs_of(human)
    off = check_limbs(human, RIG, _turned(human, truth, "LeftArm", 0, 0.8), views, limbs)
    names = [limb.name for limb in limbs]
    assert off.outside_share[names.index("LeftArm")] > limb_check.OUTSIDE_SHARE
    assert "LeftArm" in off.lost


def test_an_arm_the_model_does_not_cover_is_declared(human, monkeypatch):
    """The images' left arm raised 1.2 rad, the fit's down at the body's side: the raised arm
    is silhouette no part of the model covers, given to the left shoulder by the cameras that
    see it. With the first rule off, the second still declares it; with both off, nothing."""
    truth = walk_pose(human)
    raised = _turned(human, truth, "LeftArm", 1, -1.2)
    views = StudioSource(human, RIG, [raised]).views(0)
    limbs = limbs_of(human)
    monkeypatch.setattr(limb_check, "OUTSIDE_SHARE", 1.0)
    check = check_limbs(human, RIG, truth, views, limbs)
    assert (check.unexplained_share > limb_check.UNEXPLAINED_SHARE).sum() >= limb_check.MIN_CAMERAS
    assert check.lost == ("LeftArm",)
    monkeypatch.setattr(limb_check, "UNEXPLAINED_SHARE", 1.0)
    assert check_limbs(human, RIG, truth, views, limbs).lost == ()
