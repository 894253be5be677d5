"""The subject of the real recording chosen on purpose (examples/pose2sim-demo: the subject and a
person in the background of cam01 and cam02): the person behind chosen instead is the one
segmented, and the subject becomes hidden; an id that is not there is named. Needs the ``video``
extra (MediaPipe)."""

from __future__ import annotations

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
    return CroppedMask(d.mask, d.box[:2], (1080, 1920))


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
        v = views[rig.names.index(cam)]
        him = _detection_mask(choice, 0, rig.names.index(cam), 1)
        assert v.mask is None or overlap(v.mask, him)[0] < 0.05 * him.area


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
