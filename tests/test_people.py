"""Every person, then the subject: detections grouped across views against the projections of
known 3D people, identities across frames, the default subject, the tiles; and the first-pass
listing on the example recording (its README: a person in the background of cam01 and cam02)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from twistcap.calibration.check import common_point
from twistcap.calibration.person import NOSE_TO_STATURE
from twistcap.camera import studio_ring
from twistcap.keypoints.people import (
    Group,
    Person,
    associate,
    default_subject,
    link,
)
from twistcap.keypoints.people_detect import TILE_PX, TILE_STEP, Detection, distinct, tile_origins
from twistcap.keypoints.sets import MEDIAPIPE_POSE

NAMES = MEDIAPIPE_POSE.names
RIG = studio_ring(6)


def _body(rng, at_xy, height=1.7):
    """33 landmarks in a box standing at ``at_xy``: nose at ``NOSE_TO_STATURE`` of ``height``,
    soles on the floor."""
    X = np.column_stack([rng.uniform(-0.25, 0.25, 33), rng.uniform(-0.15, 0.15, 33),
                         rng.uniform(0.1, 0.9 * height, 33)])  # fmt: skip
    X[:, :2] += at_xy
    X[NAMES.index("nose"), 2] = NOSE_TO_STATURE * height
    for n in ("left_heel", "right_heel", "left_foot_index", "right_foot_index"):
        X[NAMES.index(n), 2] = 0.0
    return X


def _seen(X, cam, rng, noise_px=1.0):
    px, _ = cam.project(X)
    return np.column_stack([px + rng.normal(0, noise_px, px.shape), np.ones(len(X))])


def test_detections_are_grouped_into_the_people_that_made_them(rng):
    A, B = _body(rng, (0.0, 0.0)), _body(rng, (1.5, -1.0), 1.5)
    cams = list(RIG)
    truth = []  # per camera: which person each detection is (None: a false one)
    detections = []
    for c, cam in enumerate(cams):
        dets = [("A", _seen(A, cam, rng))]
        if c == 1:  # the detector swapped A's legs here
            dets[0] = ("A", dets[0][1][MEDIAPIPE_POSE.mirrored_part("legs")])
        if c not in (2, 3):  # B is hidden from two cameras
            dets.append(("B", _seen(B, cam, rng)))
        if c == 4:  # something that is not a person in 3D: random landmarks
            dets.append((None, np.column_stack([rng.uniform(0, 1000, (33, 2)), np.ones(33)])))
        order = rng.permutation(len(dets))
        truth.append([dets[i][0] for i in order])
        detections.append([dets[i][1] for i in order])
    groups = associate(RIG, detections)
    assert len(groups) == 2
    for g in groups:
        who = {truth[c][i] for c, i in g.members.items()}
        assert len(who) == 1 and None not in who
        person = A if who == {"A"} else B
        want = [c for c in range(len(cams)) if who == {"A"} or c not in (2, 3)]
        assert sorted(g.members) == want
        hips = [NAMES.index("left_hip"), NAMES.index("right_hip")]
        np.testing.assert_allclose(g.centre, person[hips].mean(axis=0), atol=0.01)
    heights = sorted(g.height_m for g in groups)
    assert heights == pytest.approx([1.5, 1.7], abs=0.01)


def test_two_people_in_the_same_two_views_are_paired_with_themselves(rng):
    """Only two cameras, both seeing both people, over many draws: each group is one person's
    two detections (the consistent pairs come first), never one of each."""
    wrong = 0
    for _ in range(100):
        A, B = _body(rng, (0.0, 0.0)), _body(rng, rng.uniform(-1.5, 1.5, 2))
        detections = [[_seen(A, cam, rng), _seen(B, cam, rng)][:: 1 - 2 * (c % 2)]
                      for c, cam in enumerate(RIG[:2])] + [[] for _ in RIG[2:]]  # fmt: skip
        groups = associate(RIG, detections)
        assert len(groups) == 2
        # camera 0 lists A first, camera 1 lists B first: A is (0, 0)-(1, 1), B (0, 1)-(1, 0)
        wrong += sum(g.members not in ({0: 0, 1: 1}, {0: 1, 1: 0}) for g in groups)
    assert wrong == 0


def test_people_keep_their_identity_across_frames_and_a_newcomer_gets_a_new_one(rng):
    fps, people, ids = 30.0, [], []
    for frame in range(0, 50, 10):
        walker = _body(rng, (-1.0 + 1.4 * frame / fps, 0.5))
        stander = _body(rng, (0.5, -1.5))
        bodies = [("walker", walker), ("stander", stander)]
        if frame >= 30:
            bodies.append(("late", _body(rng, (-2.0, -2.0))))
        order = rng.permutation(len(bodies))
        detections = [[_seen(bodies[i][1], cam, rng) for i in order] for cam in RIG]
        groups = associate(RIG, detections)
        got = link(people, frame, groups, fps)
        # which body each group is: the nearest true centre
        names = [bodies[i][0] for i in order]
        centres = [bodies[i][1][23:25].mean(axis=0) for i in order]
        for g, pid in zip(groups, got, strict=True):
            k = int(np.argmin([np.linalg.norm(g.centre - c) for c in centres]))
            ids.append((names[k], pid))
    by_name = {}
    for name, pid in ids:
        by_name.setdefault(name, set()).add(pid)
    assert all(len(v) == 1 for v in by_name.values()), by_name
    assert len({next(iter(v)) for v in by_name.values()}) == 3
    assert by_name["late"] == {3}


def test_a_frame_without_the_hips_links_on_the_other_landmarks(rng):
    fps, people = 30.0, []
    hips = [NAMES.index("left_hip"), NAMES.index("right_hip")]
    for frame in (0, 10, 20):
        body = _body(rng, (0.1 * frame / 10, 0.0))
        detections = [[_seen(body, cam, rng)] for cam in RIG]
        if frame == 10:  # no view sees the hips confidently
            for dets in detections:
                dets[0][hips, 2] = 0.1
        assert link(people, frame, associate(RIG, detections), fps) == [1]
    assert len(people) == 1 and len(people[0].groups) == 3


def test_the_default_subject_is_seen_most_then_nearest_the_centre(rng):
    centre = common_point(RIG)
    np.testing.assert_allclose(centre, (0.0, 0.0, 0.9), atol=1e-6)  # studio_ring's target

    def person(pid, xy, views, frames):
        body = _body(rng, xy)
        detections = [[_seen(body, cam, rng)] if c < views else [] for c, cam in enumerate(RIG)]
        group = associate(RIG, detections)[0]
        assert group.members == {c: 0 for c in range(views)}
        return Person(pid, {f: group for f in range(frames)})

    near, far = person(1, (0.2, 0.0), 4, 3), person(2, (2.0, 1.0), 4, 3)
    assert default_subject([far, near], centre) == 1
    often_far = person(3, (2.0, 1.0), 4, 4)
    assert default_subject([near, often_far], centre) == 3  # frames before distance
    nowhere = Person(4, {0: Group({0: 0, 1: 0}, np.full((33, 3), np.nan))})
    nowhere_twice = Person(5, {f: nowhere.groups[0] for f in range(6)})  # 12 view-frames
    assert nowhere_twice.view_frames == near.view_frames
    assert default_subject([nowhere_twice, near], centre) == 1  # placed before never placed


def test_tiles_cover_the_image_and_overlap():
    for H, W in ((1920, 1080), (1000, 1000), (480, 640), (2000, 300)):
        origins = tile_origins(H, W)
        covered = np.zeros((H, W), bool)
        for x0, y0 in origins:
            covered[y0 : y0 + TILE_PX, x0 : x0 + TILE_PX] = True
        assert covered.all()
        for axis, n in ((0, W), (1, H)):
            starts = sorted({o[axis] for o in origins})
            gaps = np.diff(starts)
            if n > TILE_PX:
                assert starts[-1] + TILE_PX == n
                assert np.all(gaps <= TILE_STEP * TILE_PX + 1)


def test_a_person_found_in_two_tiles_is_kept_once():
    def det(x0, y0, w, h):
        return Detection(np.zeros((33, 3)), (x0, y0, x0 + w, y0 + h), np.ones((h, w), bool))

    whole, part, other = det(100, 100, 50, 200), det(100, 150, 50, 100), det(300, 100, 50, 200)
    kept = distinct([part, other, whole])
    assert sorted(d.box for d in kept) == sorted([whole.box, other.box])


EXAMPLE = Path(__file__).parents[1] / "examples" / "pose2sim-demo"


def test_the_listing_of_the_example_recording_finds_the_subject_and_the_person_behind(
    tmp_path, capsys
):
    pytest.importorskip("mediapipe")
    from twistcap.app.calibrate import recording_keypoints
    from twistcap.app.people import PICTURE_HEIGHT_PX
    from twistcap.cli import main
    from twistcap.keypoints.triangulate import triangulate

    out = tmp_path / "people"
    assert main(["people", str(EXAMPLE / "track.toml"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    listing = json.loads((out / "people.json").read_text())
    assert listing["frames_searched"] == [*range(0, 100, 10), 99]  # a run's, of 100 frames
    people = {p["id"]: p for p in listing["people"]}
    assert len(people) == 2, listing
    subject = people[listing["likely_subject"]]
    other = next(p for p in people.values() if p["id"] != listing["likely_subject"])
    searched = len(listing["frames_searched"])
    assert all(n == searched for n in subject["frames_per_camera"].values()), subject
    seen = {c for c, n in other["frames_per_camera"].items() if n}
    assert seen == {"cam01", "cam02"}, other  # the README's person in the background
    # the subject is where the run's own landmarks (MediaPipe in video mode) triangulate
    rig, kps, names, _ = recording_keypoints(EXAMPLE / "track.toml", frames=1)
    hips = [names.index("left_hip"), names.index("right_hip")]
    tracked = triangulate(rig, kps[0]).points[hips].mean(axis=0)
    assert np.linalg.norm(np.array(subject["floor_xy_m_first_placed"]) - tracked[:2]) < 0.1
    assert np.linalg.norm(np.subtract(other["floor_xy_m_first_placed"], tracked[:2])) > 2.0
    widths = 0
    for p in people.values():
        picture = cv2.imread(str(out / p["picture"]))
        assert picture is not None and picture.shape[0] == PICTURE_HEIGHT_PX
        assert f"person {p['id']}:" in printed
        widths += picture.shape[1]
    sheet = cv2.imread(str(out / "people.png"))  # the pictures side by side, labelled above
    assert sheet.shape[0] > PICTURE_HEIGHT_PX and sheet.shape[1] > widths
    assert "<- the likely subject" in printed


def test_a_recording_of_silhouettes_has_no_people_to_list(tmp_path, capsys):
    from twistcap.cli import main

    config = Path(__file__).parents[1] / "examples" / "studio" / "track.toml"
    assert main(["people", str(config), "--out", str(tmp_path / "people")]) == 2
    err = capsys.readouterr().err
    assert "track.toml" in err and "'masks'" in err
    assert not (tmp_path / "people").exists()


def test_a_video_that_cannot_be_read_is_named(tmp_path, capsys):
    from twistcap.cli import main

    broken = tmp_path / "cam03.mp4"
    broken.write_bytes(b"not a video")
    text = (EXAMPLE / "track.toml").read_text()
    text = text.replace('file = "Calib.qca.txt"', f'file = "{EXAMPLE / "Calib.qca.txt"}"')
    for cam in ("cam01", "cam02", "cam04"):
        text = text.replace(f'video = "{cam}.mp4"', f'video = "{EXAMPLE / cam}.mp4"')
    config = tmp_path / "track.toml"
    config.write_text(text)
    assert main(["people", str(config), "--out", str(tmp_path / "people"), "--quiet"]) == 2
    assert f"camera cam03's video {broken} cannot be read" in capsys.readouterr().err
