"""The subject of the real recording chosen on purpose (examples/pose2sim-demo: the subject and a
person in the background of cam01 and cam02): the person behind chosen instead is the one
segmented, and the subject becomes hidden; an id that is not there is named. Needs the ``video``
extra (MediaPipe)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "mediapipe", reason="the video extra is not installed: pip install 'twistcap[video]'"
)

from tests.test_recording import EXAMPLE, FRAMES, detections, example_config  # noqa: F401
from twistcap.app.people_search import SEARCH_DIR
from twistcap.app.subject import choose_in_recording
from twistcap.config import ConfigError
from twistcap.silhouette.views import CroppedMask, overlap
from twistcap.sources.segmented import SegmentedVideoSource


def _detection_mask(choice, frame, camera, person):
    """The search's mask of ``person`` in camera index ``camera`` at ``frame``."""
    owner = choice.search.owner[frame]
    (i,) = [i for (c, i), p in owner.items() if c == camera and p == person]
    d = choice.search.found[frame][camera][i]
    return CroppedMask(d.mask, d.box[:2], choice.others.image_sizes[camera])


def test_the_person_behind_chosen_is_the_one_segmented(detections, tmp_path):  # noqa: F811
    rig, cache, _, _ = detections
    cfg = example_config(cache, input={"subject": 2})
    choice = choose_in_recording(cfg, rig, tmp_path / "run", "example", FRAMES)
    assert choice.subject == 2 and choice.described["people_found"] == 2
    assert (cache / SEARCH_DIR / "000000.npz").exists()  # kept for the next run
    assert (tmp_path / "run" / "people" / "person_2.png").exists()
    videos = {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names}
    src = SegmentedVideoSource(rig, videos, tmp_path / "cache", end=1, others=choice.others)
    views = src.views(0)
    src.close()
    cam01 = rig.names.index("cam01")
    hers, his = (_detection_mask(choice, 0, cam01, p) for p in (2, 1))
    mask = views[cam01].mask
    inter, _ = overlap(mask, hers)
    assert inter > 0.8 * mask.area  # the mask is hers
    assert overlap(mask, his)[0] < 0.01 * his.area  # not his
    hidden = views[cam01].hidden
    assert overlap(hidden, his)[0] > 0.95 * his.area  # he is painted over and hidden
    for cam in ("cam03", "cam04"):  # she is not in these views, and he is painted over there
        c = rig.names.index(cam)
        him = _detection_mask(choice, 0, c, 1)
        assert overlap(choice.others.region(c, 0), him)[0] > 0.95 * him.area
        v = views[c]
        assert v.mask is None or overlap(v.mask, him)[0] < 0.05 * him.area


def test_a_small_subject_is_segmented_in_its_window(detections, tmp_path, monkeypatch):  # noqa: F811
    """The detector sees the window only, and its mask and landmarks land back in place."""
    from twistcap.keypoints import mediapipe_pose

    rig, cache, _, _ = detections
    choice = choose_in_recording(example_config(cache, input={"subject": 2}), rig,
                                 tmp_path / "run", "example", FRAMES)  # fmt: skip
    cam01 = rig.names.index("cam01")
    x0, y0, x1, y1 = choice.others.window(cam01, 0)
    seen = []

    def detect(self, image):  # a person in the window's middle, a landmark at its centre
        seen.append(image.shape[:2])
        h, w = image.shape[:2]
        mask = np.zeros((h, w), bool)
        mask[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = True
        kp = np.full((33, 3), [w / 2, h / 2, 0.9])
        return mask, kp

    monkeypatch.setattr(mediapipe_pose.MediaPipePose, "process", detect)
    src = SegmentedVideoSource(rig, {"cam01": str(EXAMPLE / "cam01.mp4"), **{
        c: str(EXAMPLE / f"{c}.mp4") for c in rig.names if c != "cam01"}},
        tmp_path / "cache", end=1, others=choice.others)  # fmt: skip
    view, kp = src.views(0)[cam01], src.keypoints(0)[cam01]
    src.close()
    assert (y1 - y0, x1 - x0) in seen
    h, w = y1 - y0, x1 - x0
    np.testing.assert_allclose(kp[0, :2], (x0 + w / 2, y0 + h / 2))
    expected = np.zeros((1920, 1080), bool)
    expected[y0 + h // 4 : y0 + 3 * h // 4, x0 + w // 4 : x0 + 3 * w // 4] = True
    expected &= ~choice.others.region(cam01, 0).full()  # he is painted over and cut out
    np.testing.assert_array_equal(view.mask.full(), expected)


def test_a_longer_run_keeps_the_frames_a_shorter_one_segmented(detections, tmp_path):  # noqa: F811
    rig, cache, _, _ = detections
    videos = {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names}
    short = choose_in_recording(example_config(cache, input={"end": 3}), rig, tmp_path / "a",
                                "example", 3)  # fmt: skip
    longer = choose_in_recording(example_config(cache, input={"end": 15}), rig, tmp_path / "b",
                                 "example", 15)  # fmt: skip
    assert short.search.frames == [0, 10] and longer.search.frames == [0, 10, 20]
    first = SegmentedVideoSource(rig, videos, tmp_path / "cache", end=3, others=short.others)
    for k in range(3):
        first.views(k)
    first.close()
    written = {f: f.stat().st_mtime_ns for f in (tmp_path / "cache" / "cam01").glob("0*")}
    assert any(f.suffix == ".paint" for f in written)  # the person behind was painted over
    second = SegmentedVideoSource(rig, videos, tmp_path / "cache", end=6, others=longer.others)
    for k in range(6):
        second.views(k)
    second.close()
    for f, t in written.items():  # read back, not segmented again
        assert f.stat().st_mtime_ns == t, f


def test_a_subject_that_is_not_there_is_named(detections, tmp_path):  # noqa: F811
    rig, cache, _, _ = detections
    cfg = example_config(cache, input={"subject": 7})
    with pytest.raises(ConfigError) as e:
        choose_in_recording(cfg, rig, tmp_path, "track.toml", FRAMES)
    said = str(e.value)
    assert "track.toml: [input] subject = 7: person 7 is not among the people found: [1, 2]" in said
    assert str(tmp_path / "people" / "people.png") in said
    assert (tmp_path / "people" / "people.png").exists()
    assert choose_in_recording(example_config(cache, input={"subject": "alone"}), rig,
                               tmp_path, "track.toml") is None  # fmt: skip


def test_a_resumed_run_keeps_its_subject(detections, tmp_path):  # noqa: F811
    import json

    rig, cache, _, _ = detections
    cfg = example_config(cache)  # 'likely': person 1
    assert choose_in_recording(cfg, rig, tmp_path, "example", FRAMES).subject == 1
    listing = tmp_path / "people" / "people.json"
    earlier = json.loads(listing.read_text())
    assert earlier["subject"] == 1
    listing.write_text(json.dumps({**earlier, "subject": 2}))  # as if the run had chosen her
    assert choose_in_recording(cfg, rig, tmp_path, "example", FRAMES, resume=True).subject == 2
    assert choose_in_recording(cfg, rig, tmp_path, "example", FRAMES).subject == 1  # a new run


def test_a_detection_that_follows_someone_else_is_made_again_with_them_painted_over(
    detections,  # noqa: F811
    tmp_path,
    monkeypatch,
):
    from twistcap.keypoints import mediapipe_pose

    rig, cache, _, _ = detections
    choice = choose_in_recording(example_config(cache), rig, tmp_path / "run", "example", FRAMES)
    cam01 = rig.names.index("cam01")
    hers = choice.others.region(cam01, 0).full()
    his = _detection_mask(choice, 0, cam01, 1).full()
    calls, resets = [], []

    def detect(self, image):  # follows her while she is in the picture
        painted = np.ptp(image[hers], axis=0).max() == 0  # one flat colour over her
        calls.append(painted)
        mask = (his if painted else hers) if image.shape[:2] == hers.shape else None
        kp = np.full((33, 3), [1.0, 2.0, 0.9])
        return (np.zeros(image.shape[:2], bool) if mask is None else mask.copy()), kp

    real_reset = mediapipe_pose.MediaPipePose.reset
    monkeypatch.setattr(mediapipe_pose.MediaPipePose, "process", detect)
    monkeypatch.setattr(mediapipe_pose.MediaPipePose, "reset",
                        lambda self: (resets.append(1), real_reset(self)))  # fmt: skip
    from twistcap.camera import CameraRig

    assert cam01 == 0  # so that the rig of cam01 alone indexes the regions as the whole one
    alone = CameraRig((rig[cam01],))
    src = SegmentedVideoSource(alone, {"cam01": str(EXAMPLE / "cam01.mp4")}, tmp_path / "cache",
                               end=1, others=choice.others)  # fmt: skip
    view = src.views(0)[0]
    assert src.frames_repainted == 1
    src.close()
    assert calls == [False, True] and len(resets) == 2  # the first frame's, and the new start
    np.testing.assert_array_equal(view.mask.full(), his & ~hers)  # his, what she hides cut
