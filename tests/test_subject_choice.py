"""The subject chosen on purpose: the rules of ``[input] subject``, the frames searched, the other
people's regions at and between searched frames, and those regions as hidden pixels of a view
(no contour pixel next to them, no outline vertex matched inside them)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from tests.test_people import RIG, _body, _seen
from twistcap.app.people_search import search_frames
from twistcap.calibration.check import common_point
from twistcap.config import Input
from twistcap.keypoints.others import GROW_FRACTION, OtherPeople
from twistcap.keypoints.people import Person, associate, choose_subject
from twistcap.keypoints.people_detect import Detection
from twistcap.options import OptionError
from twistcap.silhouette.correspondences import Hidden, match_outline
from twistcap.silhouette.views import HIDDEN_MARGIN_PX, CroppedMask, observe


def test_the_frames_searched_bracket_every_tracked_frame():
    assert search_frames(0, 99, 100) == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 99]
    assert search_frames(0, 90, 100) == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]
    assert search_frames(5, 29, 100) == [5, 15, 25, 35]  # 35: the one at or past 29
    # a longer run of the same recording searches the shorter one's frames too
    assert set(search_frames(5, 29, 100)) <= set(search_frames(5, 80, 100))
    assert search_frames(3, 3, 4) == [3]


def test_each_rule_picks_its_person(rng):
    centre = common_point(RIG)

    def person(pid, xy, views, frames, first=0):
        body = _body(rng, xy)
        dets = [[_seen(body, cam, rng)] if c < views else [] for c, cam in enumerate(RIG)]
        group = associate(RIG, dets)[0]
        return Person(pid, {f: group for f in range(first, first + frames)})

    near = person(1, (0.3, 0.0), 3, 4)
    often = person(2, (1.5, 1.0), 6, 4)
    late = person(3, (-1.0, -1.0), 6, 2, first=2)  # placed from frame 2 on only
    people = [near, often, late]
    sizes = {1: 9000.0, 2: 5000.0, 3: 12000.0}
    assert choose_subject(people, "likely", centre, sizes) == 2  # the most view-frames
    assert choose_subject(people, "largest", centre, sizes) == 3
    assert choose_subject(people, "centre", centre, sizes) == 1
    # a floor point, among those placed at the first frame anyone was: not the late one
    assert choose_subject(people, (-1.0, -1.0), centre, sizes) == 1
    assert choose_subject(people, (1.4, 1.1), centre, sizes) == 2
    assert choose_subject(people, 3, centre, sizes) == 3
    with pytest.raises(ValueError, match=r"person 7 is not among the people found: \[1, 2, 3\]"):
        choose_subject(people, 7, centre, sizes)
    with pytest.raises(ValueError, match="nobody was found in two views"):
        choose_subject([], "likely", centre, sizes)


def test_the_subject_option_says_what_is_wrong():
    from twistcap.config.schema import CameraInput

    cams = {"a": CameraInput(video="a.mp4")}
    assert Input(kind="segment", cameras=cams, subject=(1.0, -2.0)).subject == (1.0, -2.0)
    for bad, says in (((1.0, 2.0, 3.0), r"a floor point is \[x, y\]"), (0, "id is 1 or more"),
                      ("tallest", "must be one of")):  # fmt: skip
        with pytest.raises(OptionError, match=says):
            Input(kind="segment", cameras=cams, subject=bad)
    with pytest.raises(OptionError, match="input kind 'segment', not 'video'"):
        Input(kind="video", cameras=cams, subject="alone")


def _det(x0, y0, w, h):
    """A detection whose mask is an ellipse in its box."""
    yy, xx = np.mgrid[:h, :w]
    m = ((xx - (w - 1) / 2) / (w / 2)) ** 2 + ((yy - (h - 1) / 2) / (h / 2)) ** 2 <= 1
    return Detection(np.zeros((33, 3)), (x0, y0, x0 + w, y0 + h), m)


def _disc(r):
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return xx**2 + yy**2 <= r * r


def test_the_other_peoples_regions_at_and_between_searched_frames():
    size = (400, 300)
    subject_at = {0: _det(20, 50, 40, 120), 10: _det(30, 50, 40, 120)}
    other_at = {0: _det(200, 60, 50, 150), 10: _det(300, 60, 50, 150)}
    stray = _det(100, 10, 20, 20)  # found in one view only: nobody placed
    found = {f: [[subject_at[f], other_at[f], stray]] for f in (0, 10)}
    owner = {f: {(0, 0): 1, (0, 1): 2} for f in (0, 10)}
    others = OtherPeople(found, owner, subject=1, image_sizes=[size])
    grow = round(GROW_FRACTION * 150)
    for f in (0, 10):  # at a searched frame: the other's mask grown, nothing else
        hers = other_at[f].full_mask(300, 400)
        inner = ndimage.binary_dilation(hers, _disc(grow - 1))
        outer = ndimage.binary_dilation(hers, _disc(grow + 1))
        got = others.region(0, f).full()
        assert got[inner].all() and not got[~outer].any()
        assert not got[subject_at[f].full_mask(300, 400)].any()
        assert not got[stray.full_mask(300, 400)].any()
    # between: wherever she is on the way (moved linearly), she is inside the region
    for k in (3, 5, 8):
        t = k / 10
        moving = _det(round(200 + 100 * t), 60, 50, 150).full_mask(300, 400)
        region = others.region(0, k).full()
        assert region[moving].all()
        assert not region[subject_at[0].full_mask(300, 400)].any()
    # past the last searched frame: the last mask; the subject's own choice paints nobody else
    np.testing.assert_array_equal(others.region(0, 14).full(), others.region(0, 10).full())
    assert OtherPeople(found, {f: {(0, 0): 1} for f in (0, 10)}, 1, [size]).region(0, 5) is None
    # a frame's cache digest depends on the searched frames around it, and only on those
    moved = {0: found[0], 10: [[subject_at[10], _det(310, 60, 50, 150), stray]]}
    other_run = OtherPeople(moved, owner, subject=1, image_sizes=[size])
    assert other_run.key(0, 0) == others.key(0, 0) != ""
    assert other_run.key(0, 5) != others.key(0, 5)
    longer = OtherPeople({**found, 20: found[10]}, {**owner, 20: owner[10]}, 1, [size])
    assert [longer.key(0, k) for k in range(11)] == [others.key(0, k) for k in range(11)]


def test_no_contour_pixel_lies_next_to_where_someone_else_hides_the_subject():
    H, W = 200, 200
    subject = np.zeros((H, W), bool)
    subject[40:160, 50:110] = True
    other = np.zeros((H, W), bool)
    other[30:170, 110:150] = True  # in front, on the subject's right side
    plain, hidden = observe(subject), observe(subject, hidden=other)
    d_other = ndimage.distance_transform_edt(~other)
    px = hidden.contour.pixels.astype(int)
    assert d_other[px[:, 1], px[:, 0]].min() > HIDDEN_MARGIN_PX
    near = d_other[plain.contour.pixels[:, 1].astype(int), plain.contour.pixels[:, 0].astype(int)]
    assert (near <= HIDDEN_MARGIN_PX).sum() > 100  # the side she covers was a contour before
    assert len(px) == (near > HIDDEN_MARGIN_PX).sum()  # and only that side is gone
    body = CroppedMask.from_full(subject | other)
    np.testing.assert_array_equal(
        hidden.seen(body).full(), (subject | other) & ~hidden.hidden.full()
    )


def test_outline_vertices_inside_the_hidden_region_are_not_matched(human):
    cam = RIG[0]
    verts = human.vertices(human.rest_pose())
    contour = observe(_rendered(cam, verts, human.mesh.faces)).contour
    free = match_outline(cam, verts, human.mesh.faces, contour)
    px, _ = cam.project(verts)
    u0 = int(np.median(px[:, 0]))
    cover = np.zeros((cam.height, cam.width), bool)
    cover[:, u0:] = True  # someone covering the right half of the image
    with_hidden = type(contour)(
        contour.pixels, contour.grid, contour.tangents, Hidden(cover, (0, 0))
    )
    got = match_outline(cam, verts, human.mesh.faces, with_hidden)
    left = np.rint(px[:, 0]) < u0
    assert (~left[free.vertex]).sum() > 50  # there were matches to drop
    assert got.vertex.size > 50 and left[got.vertex].all()
    # the left side's matches are those it had: a vertex left there is still the nearest
    kept = {(v, r) for v, r in zip(free.vertex, free.contour_row, strict=True) if left[v]}
    assert kept <= set(zip(got.vertex, got.contour_row, strict=True))


def _rendered(cam, verts, faces):
    from twistcap.render.raster import rasterize

    r = rasterize(cam, verts, faces, crop=True)
    return CroppedMask(r.mask, r.origin, (cam.width, cam.height))


def test_the_subjects_own_pixels_in_front_of_someone_are_not_painted():
    size = (400, 300)
    her = _det(200, 60, 50, 150)
    arm = np.zeros((150, 240), bool)  # the subject, an arm held out across her
    arm[0:150, 0:40] = True
    arm[40:55, 40:230] = True
    him = Detection(np.zeros((33, 3)), (20, 60, 260, 210), arm)
    found = {f: [[him, her]] for f in (0, 10)}
    owner = {f: {(0, 0): 1, (0, 1): 2} for f in (0, 10)}
    region = OtherPeople(found, owner, subject=1, image_sizes=[size])
    for k in (0, 5):
        r = region.region(0, k).full()
        assert not r[him.full_mask(300, 400)].any()
        assert r[her.full_mask(300, 400) & ~him.full_mask(300, 400)].all()


def test_a_small_subject_is_segmented_in_a_window_around_it():
    from twistcap.keypoints.others import SMALL_SHARE, WINDOW_MARGIN

    size = (1080, 1920)
    small = {0: _det(700, 300, 60, 200), 10: _det(740, 310, 60, 200)}
    found = {f: [[small[f]]] for f in (0, 10)}
    owner = {f: {(0, 0): 1} for f in (0, 10)}
    m = round(WINDOW_MARGIN * 200)
    x0, y0, x1, y1 = OtherPeople(found, owner, 1, [size]).window(0, 5)
    assert (x0, y0, x1, y1) == (700 - m, 300 - m, 800 + m, 510 + m)  # both boxes, grown
    assert (x1 - x0) * (y1 - y0) < SMALL_SHARE * size[0] * size[1]
    large = {f: [[_det(200, 200, 500, 1400)]] for f in (0, 10)}
    assert OtherPeople(large, owner, 1, [size]).window(0, 5) is None  # the whole image
    assert OtherPeople(found, owner, 2, [size]).window(0, 5) is None  # subject 2 is not in view
    at_0 = OtherPeople(found, owner, 1, [size]).window(0, 0)  # a searched frame: its own box
    assert at_0 == (700 - m, 300 - m, 760 + m, 500 + m)


def test_a_camera_without_anyone_else_shares_the_cache_of_a_run_without_a_search():
    size = (1080, 1920)
    him, her = _det(200, 200, 500, 1400), _det(800, 100, 100, 300)
    found = {f: [[him, her], [him]] for f in (0, 10)}
    owner = {f: {(0, 0): 1, (0, 1): 2, (1, 0): 1} for f in (0, 10)}
    others = OtherPeople(found, owner, 1, [size, size])
    assert others.key(1, 5) == "" and others.key(0, 5) != ""
