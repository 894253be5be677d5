"""The subject of a recording chosen on purpose (``[input] subject``, input kind 'segment'):
the recording is searched for people (:mod:`twistcap.app.people_search`), the subject picked
by the rule (:func:`twistcap.keypoints.people.choose_subject`), and the others become the
regions painted over before segmenting and not matched (:mod:`twistcap.keypoints.others`).
The listing is written into the run folder as ``twistcap people`` writes it
(``people/people.json`` and the pictures), with the subject chosen.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twistcap.app.inputs import source_end
from twistcap.app.people import write_listing
from twistcap.app.people_search import Search, search, search_frames
from twistcap.calibration.check import common_point
from twistcap.camera import CameraRig
from twistcap.config import ConfigError, TrackConfig
from twistcap.keypoints.others import OtherPeople
from twistcap.keypoints.people import choose_subject
from twistcap.sources.files import VideoFrames

PEOPLE_DIR = "people"  # in the run folder


@dataclass(frozen=True)
class SubjectChoice:
    """The subject's id, the others' regions, what the summary says of them, and the search
    they came from."""

    subject: int
    others: OtherPeople
    described: dict[str, Any]
    search: Search


def choose_in_recording(cfg: TrackConfig, rig: CameraRig, out: Path, where: str,
                        at_least: int = 1, progress: bool = False, resume: bool = False
                        ) -> SubjectChoice | None:  # fmt: skip
    """The subject of ``cfg``'s recording (``None`` when ``[input] subject`` is 'alone' or the
    input kind is not 'segment'); ``at_least`` frames as :func:`~twistcap.app.inputs.open_source`.
    A resumed run keeps the subject its listing in ``out`` names (a longer search could make
    another person the likely or the largest one)."""
    inp = cfg.input
    if inp.kind != "segment" or inp.subject == "alone":
        return None
    paths = {c: inp.cameras[c].video for c in rig.names}
    end = source_end(cfg, at_least)
    try:  # the checks of the videos the run makes, before the search reads them
        video = VideoFrames(rig, paths, inp.first, end, inp.stride, inp.lengths)
    except ValueError as e:
        raise ConfigError(f"{where}: [input]: {e}") from None
    try:
        found, subject, listing = _chosen(cfg, out, rig, video, end, where, progress, resume)
    finally:
        video.close()
    sizes = [(cam.width, cam.height) for cam in rig]
    rule = listing["subject_rule"]
    described = {"subject": subject, "subject_rule": rule,
                 "people_found": len(listing["people"]),
                 "people_listing": f"{PEOPLE_DIR}/people.json"}  # fmt: skip
    others = OtherPeople(found.found, found.owner, subject, sizes)
    return SubjectChoice(subject, others, described, found)


def _chosen(cfg: TrackConfig, out: Path, rig: CameraRig, video: VideoFrames, end: int | None,
            where: str, progress: bool, resume: bool) -> tuple[Search, int, dict[str, Any]]:  # fmt: skip
    """The search of ``video``, the subject chosen and the listing written into ``out``."""
    inp = cfg.input
    n_video = video.n_video
    end = min(end or n_video, n_video)
    frames = search_frames(inp.first, end - 1, n_video)
    found = search(rig, video, frames, inp.fps, Path(inp.cache or out / "detections"), progress)
    rule = list(inp.subject) if isinstance(inp.subject, tuple) else inp.subject
    head: dict[str, Any] = {"config": where, "subject_rule": rule}
    earlier = _earlier_subject(out) if resume else None
    try:
        subject = choose_subject(found.people, earlier or inp.subject, common_point(rig),
                                 found.mask_px())  # fmt: skip
    except ValueError as e:
        write_listing(out / PEOPLE_DIR, rig, video, found, None, head, where)
        searched = f"frames {frames[0]}-{frames[-1]}" if frames else "no frames"
        seen = f"the people found are in {out / PEOPLE_DIR / 'people.png'}" if found.people else (
            "the videos may show no one in two views at once")  # fmt: skip
        raise ConfigError(f"{where}: [input] subject = {rule!r}: {e} (searched {searched}); "
                          f"{seen}; or set subject = 'alone'") from None  # fmt: skip
    head["subject"] = subject
    return found, subject, write_listing(out / PEOPLE_DIR, rig, video, found, subject, head, where)


def _earlier_subject(out: Path) -> int | None:
    """The subject an earlier run in ``out`` tracked, from its listing (``None``: none)."""
    import json

    try:
        subject = json.loads((out / PEOPLE_DIR / "people.json").read_text()).get("subject")
    except (OSError, ValueError):
        return None
    return subject if isinstance(subject, int) and subject > 0 else None
