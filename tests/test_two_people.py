"""The studio's two-person scene: a second person walks between some cameras and the subject,
and a one-person segmentation gives those cameras her silhouette."""

from __future__ import annotations

import numpy as np
import pytest

from twistcap.camera import studio_ring
from twistcap.render.raster import rasterize
from twistcap.sources.studio import StudioSource
from twistcap.sources.two_people import TwoPeopleStudio, passer_by_scene, view_counts
from twistcap.track import subject_views
from twistcap.track.icp import IcpOptions

RIG = studio_ring()  # 8 cameras; cam00 looks at the subject from the second person's side
FRAMES = 40


@pytest.fixture(scope="module")
def scene(human):
    poses, other, walk = passer_by_scene(human, FRAMES)
    return poses, other, walk, TwoPeopleStudio(human, RIG, poses, other, walk)


def test_each_view_holds_the_more_prominent_person(human, scene):
    _, other, walk, two = scene
    shown = two.shows_other()
    far_side = RIG.names.index("cam04")  # behind the subject, as seen from her
    assert not shown[:, far_side].any()
    k, near_side = FRAMES // 2, RIG.names.index("cam00")
    assert shown[k, near_side]
    # in front of the subject she is not hidden: the view is her own silhouette, whole
    cam = RIG[near_side]
    hers = rasterize(cam, other.vertices(walk[k]), other.mesh.faces).mask
    np.testing.assert_array_equal(two.views(k)[near_side].mask.full(), hers)


def _track(human, source, truth_source, folder):
    from twistcap.run.tracking import Display, RunOptions, run_tracking

    return run_tracking(
        human, RIG, source, truth_source.poses[0], folder, 60.0, IcpOptions(threads=1),
        RunOptions(overlay_video=False), truth=truth_source.truth(),
        display=Display(progress=False),
    )  # fmt: skip


def test_the_views_of_the_second_person_sit_out(human, scene, tmp_path, monkeypatch):
    poses, _, _, two = scene
    alone = StudioSource(human, RIG, poses)
    shown = two.shows_other()
    mixed = _track(human, two, alone, tmp_path / "two")
    used, wrong = view_counts(shown, mixed["cameras_sat_out"], RIG.names)
    assert wrong == 0  # no view of the subject sat out
    # and none of hers was fitted to, but in the first frame, which is not judged
    assert shown[1:].sum() > 0 and used == shown[0].sum()
    # without the test of each view, her silhouettes pull the subject's fit
    monkeypatch.setattr(subject_views, "SOMEONE_ELSE_RATIO", 0.0)
    pulled = _track(human, two, alone, tmp_path / "pulled")
    assert pulled["mpjpe_mm"] > mixed["mpjpe_mm"]


def test_with_the_subject_chosen_every_view_keeps_the_subject(human, scene, tmp_path):
    poses, other, walk, _ = scene
    alone = StudioSource(human, RIG, poses)
    chosen = TwoPeopleStudio(human, RIG, poses, other, walk, chosen=True)
    hid = [sum(h is not None and h.area > 0 for h in chosen.hidden(k)) for k in range(FRAMES)]
    assert sum(hid) > 0  # she hides part of the subject in some views
    run = _track(human, chosen, alone, tmp_path / "chosen")
    assert run["cameras_sat_out"] == {}
    by_herself = _track(human, alone, alone, tmp_path / "alone")
    # within a millimetre of the subject alone: what she hides is not matched, not lost
    assert run["mpjpe_mm"] < by_herself["mpjpe_mm"] + 1.0

    # without the hidden regions, the view test takes the cut silhouettes for someone else's
    class Unhidden(TwoPeopleStudio):
        def hidden(self, k):
            return [None] * len(self.rig)

    cut = _track(human, Unhidden(human, RIG, poses, other, walk, chosen=True), alone,
                 tmp_path / "cut")  # fmt: skip
    assert len(cut["cameras_sat_out"]) > 0
