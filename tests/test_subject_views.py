"""A view whose silhouette is someone else's: it sits the frames out, the run says so."""

from __future__ import annotations

import numpy as np
import pytest

from twistcap.body.pose import Pose
from twistcap.body.poses import walk_pose
from twistcap.camera import studio_ring
from twistcap.render.raster import rasterize
from twistcap.sources.studio import StudioSource
from twistcap.track import subject_views
from twistcap.track.icp import IcpOptions
from twistcap.track.limb_check import check_limbs
from twistcap.track.limbs import limbs_of
from twistcap.track.subject_views import confirmed, someone_else, subject_ious, without_cameras

RIG = studio_ring(4)
OTHER_CAMERA, OTHER_FRAMES = 2, (3, 4, 5)


def _moved(pose: Pose, dx_m: float, dy_m: float = 0.0) -> Pose:
    root = pose.root.copy()
    root[:2, 3] += (dx_m, dy_m)
    return Pose(root, pose.rotations, pose.angles)


class _SomeoneElseInOneView:
    """The studio's frames, but in ``OTHER_FRAMES`` camera ``OTHER_CAMERA``'s silhouette is
    another person's: the same body 0.3 m to the side, as a one-person segmentation that
    picked the wrong one."""

    def __init__(self, subject: StudioSource, other: StudioSource) -> None:
        self.subject, self.other = subject, other

    def __len__(self) -> int:
        return len(self.subject)

    def views(self, k: int):
        views = list(self.subject.views(k))
        if k in OTHER_FRAMES:
            views[OTHER_CAMERA] = self.other.views(k)[OTHER_CAMERA]
        return views

    def image(self, k: int, c: int) -> None:
        return None


def test_the_rule_is_relative_to_the_other_cameras():
    nan = np.nan
    assert someone_else(np.array([0.85, 0.9, 0.1, 0.88])).tolist() == [False, False, True, False]
    # a fast motion lowers every camera's overlap alike: nobody is someone else
    assert not someone_else(np.array([0.40, 0.45, 0.42, 0.38])).any()
    # two of four on someone else
    assert someone_else(np.array([0.9, 0.1, 0.85, 0.12])).tolist() == [False, True, False, True]
    # most views on someone else: the best other camera is still the subject's
    assert someone_else(np.array([0.9, 0.1, 0.05, 0.0])).tolist() == [False, True, True, True]
    # cameras not judged are left out, and one other camera does not tell which is wrong
    assert someone_else(np.array([0.9, 0.1, 0.8, nan])).tolist() == [False, True, False, False]
    assert not someone_else(np.array([0.9, 0.1, nan, nan])).any()
    # a suspect that overlaps the body fitted without it is the subject after all
    flags = np.array([False, True, True, False])
    assert confirmed(flags, np.array([0.9, 0.8, 0.1, 0.9])).tolist() == [False, False, True, False]


def test_subject_ious_are_the_full_image_ious_and_the_camera_sits_out(human):
    truth = walk_pose(human)
    views = StudioSource(human, RIG, [truth]).views(0)
    other = StudioSource(human, RIG, [_moved(truth, 0.9)]).views(0)
    views = list(views)
    views[OTHER_CAMERA] = other[OTHER_CAMERA]
    predicted = check_limbs(human, RIG, truth, views, limbs_of(human)).model_px
    ious = subject_ious(predicted, views)
    verts = human.vertices(truth)
    for c, (cam, view) in enumerate(zip(RIG, views, strict=True)):
        body = rasterize(cam, verts, human.mesh.faces).mask
        seen = view.mask.full()
        assert ious[c] == pytest.approx((body & seen).sum() / (body | seen).sum(), abs=1e-12)
    assert ious[OTHER_CAMERA] < 0.5 * np.max(np.delete(ious, OTHER_CAMERA))
    kp = np.ones((len(RIG), 5, 3))
    kept, kept_kp = without_cameras(views, kp, someone_else(ious), ious)
    assert [v.contour is None for v in kept] == [c == OTHER_CAMERA for c in range(len(RIG))]
    assert "not the subject" in kept[OTHER_CAMERA].note
    assert kept_kp[OTHER_CAMERA, :, 2].tolist() == [0.0] * 5
    np.testing.assert_array_equal(np.delete(kept_kp, OTHER_CAMERA, 0), 1.0)
    assert kp[OTHER_CAMERA, 0, 2] == 1.0  # the caller's detections are left as they were


def _track(human, source, truth_source, folder):
    return _track_from(human, source, truth_source.poses[0], folder, truth_source)


def _track_from(human, source, start, folder, truth_source=None):
    from twistcap.run.tracking import Display, RunOptions, run_tracking

    return run_tracking(
        human, RIG, source, start, folder, 60.0, IcpOptions(threads=1),
        RunOptions(overlay_video=False), truth=(truth_source or source).truth(),
        display=Display(progress=False),
    )  # fmt: skip


def test_a_view_on_someone_else_sits_those_frames_out_and_the_run_says_so(
    human, tmp_path, monkeypatch, capsys
):
    from twistcap.cli.run import _warn_other_views

    poses = [_moved(walk_pose(human), 0.01 * k) for k in range(8)]  # walking slowly along x
    subject = StudioSource(human, RIG, poses)
    other = StudioSource(human, RIG, [_moved(p, 0.3) for p in poses])
    alone = _track(human, subject, subject, tmp_path / "alone")
    mixed = _track(human, _SomeoneElseInOneView(subject, other), subject, tmp_path / "mixed")
    name = RIG.names[OTHER_CAMERA]
    assert alone["views_not_the_subject"] == {} and mixed["views_not_the_subject"] == {
        name: list(OTHER_FRAMES)
    }
    for k in OTHER_FRAMES:
        assert "not the subject" in mixed["cameras_sat_out"][str(k)][name]
    # the other cameras alone keep the subject: about as close to the truth as all four
    assert mixed["max_joint_error_mm"] < alone["max_joint_error_mm"] + 5.0
    # and without the rule the wrong view pulls the body away
    monkeypatch.setattr(subject_views, "SOMEONE_ELSE_RATIO", 0.0)
    pulled = _track(human, _SomeoneElseInOneView(subject, other), subject, tmp_path / "pulled")
    assert pulled["max_joint_error_mm"] > mixed["max_joint_error_mm"] + 20.0
    _warn_other_views(mixed)
    err = capsys.readouterr().err
    assert f"camera '{name}' saw someone other than the subject in 3 frames (3-5)" in err


def test_a_camera_far_from_the_others_over_the_run_is_named():
    from twistcap.run.summary import _view_figures
    from twistcap.run.table import FrameTable

    names = ["a", "b", "c", "d"]
    figures = {
        "iou": {"per_camera_mean": {"a": 0.82, "b": 0.85, "c": 0.17, "d": 0.85}},
        "triangulation_px": {"per_camera_median": {"a": 8.3, "b": 9.9, "c": 157.0, "d": 5.0}},
    }
    far = _view_figures(FrameTable(), names, figures)["cameras_far_from_the_others"]
    assert list(far) == ["c"] and "IoU 0.17" in far["c"] and "triangulation 157.0 px" in far["c"]
    figures["iou"]["per_camera_mean"]["c"] = 0.79
    figures["triangulation_px"]["per_camera_median"]["c"] = 9.2
    assert _view_figures(FrameTable(), names, figures)["cameras_far_from_the_others"] == {}


def test_a_subject_moving_sideways_keeps_every_view(human, tmp_path):
    """8 cm a frame along x: the cameras across the motion lose overlap with the last frame's
    body, those along it keep it, so the first test names suspects; fitted without them, the
    body overlaps their silhouettes again and no camera sits out. The first frame, from a
    start pose 10 cm off, is not judged."""
    poses = [_moved(walk_pose(human), 0.08 * k) for k in range(6)]
    subject = StudioSource(human, RIG, poses)
    s = _track_from(human, subject, _moved(poses[0], 0.1), tmp_path / "walk")
    assert s["views_not_the_subject"] == {} and s["cameras_sat_out"] == {}
    with np.load(tmp_path / "walk" / "poses.npz") as z:
        ious = z["subject_iou"]
    assert np.isnan(ious[0]).all()  # not judged
    assert any(someone_else(row).any() for row in ious[1:])  # suspects, cleared by the refit
    assert s["max_joint_error_mm"] < 10.0
