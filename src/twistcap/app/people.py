"""``twistcap people``: a first pass over a recording that lists the people it finds, with a
picture of each, and the likely subject: the person in the most views through the most frames,
the nearest to the capture volume's centre among equals. The tracking does not read the
listing: it follows the person MediaPipe's segmentation holds in each view, and a view that
holds someone else sits out (:mod:`twistcap.track.subject_views`).

Every ``every``-th frame of each camera's video is searched for every person
(:mod:`twistcap.keypoints.people_detect`); the detections are grouped across views and linked
across frames (:mod:`twistcap.keypoints.people`). Written into ``out``: ``people.json`` (format
:data:`PEOPLE_FORMAT`), ``person_<id>.png``, the person in the view and frame where their mask
is largest, outlined, and ``people.png``, those pictures side by side with their ids.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from twistcap.app.inputs import open_calibration
from twistcap.calibration.check import common_point
from twistcap.camera import CameraRig
from twistcap.config import ConfigError, load_config
from twistcap.keypoints.people import Person, associate, default_subject, link
from twistcap.keypoints.people_detect import Detection, PeopleDetector

PEOPLE_FORMAT = 1
PICTURE_HEIGHT_PX = 360


@dataclass
class _Best:
    """A person's largest detection so far, and its picture."""

    pixels: int
    camera: str
    frame: int
    picture: np.ndarray


def _picture(image: np.ndarray, d: Detection) -> np.ndarray:
    """The detection's box (a tenth wider each side) with its mask outlined."""
    H, W = image.shape[:2]
    x0, y0, x1, y1 = d.box
    pad_x, pad_y = (x1 - x0) // 10 + 1, (y1 - y0) // 10 + 1
    x0, y0, x1, y1 = max(0, x0 - pad_x), max(0, y0 - pad_y), min(W, x1 + pad_x), min(H, y1 + pad_y)
    crop = image[y0:y1, x0:x1].copy()
    outline = d.full_mask(H, W)[y0:y1, x0:x1].astype(np.uint8)
    contours, _ = cv2.findContours(outline, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(crop, contours, -1, (0, 200, 255), 2)
    scale = PICTURE_HEIGHT_PX / crop.shape[0]
    return cv2.resize(crop, (max(1, round(crop.shape[1] * scale)), PICTURE_HEIGHT_PX))


def _sheet(best: dict[int, _Best], subject: int | None) -> np.ndarray:
    """The people's pictures side by side, each under its id (and the likely subject's so
    marked), each widened to its label."""
    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.6, 2
    tiles = []
    for pid in sorted(best):
        lines = [f"person {pid}"] + (["likely subject"] if pid == subject else [])
        width = max(cv2.getTextSize(t, font, scale, thick)[0][0] for t in lines) + 8
        picture = best[pid].picture
        right = max(8, width - picture.shape[1])
        tile = cv2.copyMakeBorder(picture, 52, 0, 0, right, cv2.BORDER_CONSTANT,
                                  value=(255, 255, 255))  # fmt: skip
        for k, text in enumerate(lines):
            cv2.putText(tile, text, (4, 22 + 24 * k), font, scale, (0, 0, 0), thick)
        tiles.append(tile)
    return np.hstack(tiles)


def _frames(cfg: Any, videos: dict[str, cv2.VideoCapture], every: int) -> list[int]:
    """The input frames looked at: every ``every``-th from ``[input] first`` to its end."""
    count = min(int(v.get(cv2.CAP_PROP_FRAME_COUNT)) for v in videos.values())
    end = min(cfg.input.end, count) if cfg.input.end else count
    return list(range(cfg.input.first, end, every))


def _read(videos: dict[str, cv2.VideoCapture], at: int, where: str) -> dict[str, np.ndarray]:
    """Every camera's frame ``at`` (the videos read on from where they are)."""
    out = {}
    for cam, video in videos.items():
        ok = True
        while ok and int(video.get(cv2.CAP_PROP_POS_FRAMES)) < at:
            ok = video.grab()
        if ok:
            ok, image = video.read()
        if not ok:
            raise ConfigError(f"{where}: camera {cam}'s video has no frame {at}")
        out[cam] = image
    return out


def _search(rig: CameraRig, videos: dict[str, cv2.VideoCapture], frames: list[int], fps: float,
            where: str, progress: bool) -> tuple[list[Person], dict[int, _Best], float]:  # fmt: skip
    """People, their best pictures, and the seconds per camera frame of the detection."""
    from tqdm import tqdm

    detector = PeopleDetector()
    people: list[Person] = []
    best: dict[int, _Best] = {}
    seconds = 0.0
    try:
        for frame in tqdm(frames, desc="people", unit="frame", disable=not progress):
            images = _read(videos, frame, where)
            t0 = time.perf_counter()
            found = [detector.detect(images[cam]) for cam in rig.names]
            seconds += time.perf_counter() - t0
            groups = associate(rig, [[d.keypoints for d in dets] for dets in found])
            for pid, group in zip(link(people, frame, groups, fps), groups, strict=True):
                for c, i in group.members.items():
                    d = found[c][i]
                    if pid not in best or d.pixels > best[pid].pixels:
                        image = images[rig.names[c]]
                        best[pid] = _Best(d.pixels, rig.names[c], frame, _picture(image, d))
    finally:
        detector.close()
    return people, best, seconds / max(1, len(frames) * len(rig))


def _metres(values: np.ndarray) -> list[float] | None:
    """Rounded to the millimetre; None where not every value is known (JSON has no NaN)."""
    return [round(float(v), 3) for v in values] if np.isfinite(values).all() else None


def _metre(value: float) -> float | None:
    return round(float(value), 3) if np.isfinite(value) else None


def _entry(rig: CameraRig, person: Person, best: _Best, centre: np.ndarray) -> dict[str, Any]:
    frames = sorted(person.groups)
    groups = [person.groups[f] for f in frames]
    views = {cam: sum(c in g.members for g in groups) for c, cam in enumerate(rig.names)}
    first = next((g.centre for g in groups if np.isfinite(g.centre).all()), None)
    heights = np.array([g.height_m for g in groups])
    return {
        "id": person.id,
        "picture": f"person_{person.id}.png",
        "picture_camera": best.camera,
        "picture_frame": best.frame,
        "frames_found": len(frames),
        "first_frame": frames[0],
        "last_frame": frames[-1],
        "frames_per_camera": views,
        "floor_xy_m_first_placed": None if first is None else _metres(first[:2]),
        "height_m": _metre(np.nanmedian(heights)) if np.isfinite(heights).any() else None,
        "distance_to_capture_centre_m": _metre(person.floor_distance_m(centre)),
    }  # fmt: skip


def list_people(config: Path, out: Path, every: int = 10, progress: bool = False
                ) -> dict[str, Any]:  # fmt: skip
    """The listing of ``config``'s recording (also written to ``out/people.json``)."""
    if every < 1:
        raise ConfigError(f"--every must be at least 1, got {every}")
    cfg = load_config(config)
    where = str(config)
    if cfg.input.kind == "masks":
        raise ConfigError(f"{where}: [input] kind 'masks' has no images to find people in")
    rig, findings = open_calibration(cfg, where)
    videos = {c: cv2.VideoCapture(cfg.input.cameras[c].video) for c in rig.names}
    try:
        for c, v in videos.items():
            if not v.isOpened() or int(v.get(cv2.CAP_PROP_FRAME_COUNT)) < 1:
                raise ConfigError(f"{where}: camera {c}'s video {cfg.input.cameras[c].video} "
                                  "cannot be read or has no frames")  # fmt: skip
        frames = _frames(cfg, videos, every)
        people, best, seconds = _search(rig, videos, frames, cfg.input.fps, where, progress)
    finally:
        for v in videos.values():
            v.release()
    out.mkdir(parents=True, exist_ok=True)
    centre = common_point(rig)  # the capture volume's centre
    subject = default_subject(people, centre) if people else None
    for pid, b in best.items():
        cv2.imwrite(str(out / f"person_{pid}.png"), b.picture)
    if best:
        cv2.imwrite(str(out / "people.png"), _sheet(best, subject))
    listing = {
        "people_format": PEOPLE_FORMAT,
        "config": str(config),
        "frames_searched": frames,
        "likely_subject": subject,
        "capture_centre_m": _metres(centre),
        "calibration_findings": findings,
        "detection_s_per_camera_frame": round(seconds, 4),
        "people": [_entry(rig, p, best[p.id], centre) for p in people],
    }
    (out / "people.json").write_text(json.dumps(listing, indent=2, allow_nan=False) + "\n")
    return listing
