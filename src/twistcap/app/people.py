"""``twistcap people``: a first pass over a recording that lists the people it finds, with a
picture of each, and the likely subject: the person in the most views through the most frames,
the nearest to the capture volume's centre among equals. It searches the frames a run of the
configuration's whole range searches (:mod:`twistcap.app.people_search`), so its ids are the
ones ``[input] subject`` takes; a run writes the same listing into its folder.

Written into ``out``: ``people.json`` (format :data:`PEOPLE_FORMAT`), ``person_<id>.png``, the
person in the view and frame where their mask is largest, outlined, and ``people.png``, those
pictures side by side with their ids.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from twistcap.app.inputs import open_calibration
from twistcap.app.people_search import Search, open_videos, search, search_frames
from twistcap.calibration.check import common_point
from twistcap.camera import CameraRig
from twistcap.config import ConfigError, load_config
from twistcap.keypoints.people import Person, default_subject
from twistcap.keypoints.people_detect import Detection
from twistcap.sources.files import VideoFrames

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


def _sheet(best: dict[int, _Best], subject: int | None, mark: str) -> np.ndarray:
    """The people's pictures side by side, each under its id (the subject's marked with
    ``mark``), each widened to its label."""
    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.6, 2
    tiles = []
    for pid in sorted(best):
        lines = [f"person {pid}"] + ([mark] if pid == subject else [])
        width = max(cv2.getTextSize(t, font, scale, thick)[0][0] for t in lines) + 8
        picture = best[pid].picture
        right = max(8, width - picture.shape[1])
        tile = cv2.copyMakeBorder(picture, 52, 0, 0, right, cv2.BORDER_CONSTANT,
                                  value=(255, 255, 255))  # fmt: skip
        for k, text in enumerate(lines):
            cv2.putText(tile, text, (4, 22 + 24 * k), font, scale, (0, 0, 0), thick)
        tiles.append(tile)
    return np.hstack(tiles)


def pictures(rig: CameraRig, video: VideoFrames, found: Search, where: str
             ) -> dict[int, _Best]:  # fmt: skip
    """Each person's picture: their largest detection, outlined in its view."""
    best = {}
    for pid, (frame, c, i) in sorted(found.largest().items(), key=lambda e: e[1]):
        image = video.read(rig.names[c], frame)
        if image is None:  # read when it was searched: it is there
            raise ConfigError(f"{where}: camera {rig.names[c]}'s video has no frame {frame}")
        d = found.found[frame][c][i]
        best[pid] = _Best(d.pixels, rig.names[c], frame, _picture(image, d))
    return best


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


def write_listing(out: Path, rig: CameraRig, video: VideoFrames, found: Search,
                  subject: int | None, head: dict[str, Any], where: str) -> dict[str, Any]:  # fmt: skip
    """``people.json``, ``person_<id>.png`` and ``people.png`` in ``out``; returns the
    listing (``head``'s entries first)."""
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("person_*.png"), out / "people.png"]:  # an earlier listing's
        old.unlink(missing_ok=True)
    centre = common_point(rig)  # the capture volume's centre
    best = pictures(rig, video, found, where)
    for pid, b in best.items():
        cv2.imwrite(str(out / f"person_{pid}.png"), b.picture)
    if best:
        mark = "likely subject" if "likely_subject" in head else "the subject tracked"
        cv2.imwrite(str(out / "people.png"), _sheet(best, subject, mark))
    listing = {
        "people_format": PEOPLE_FORMAT,
        **head,
        "frames_searched": found.frames,
        "capture_centre_m": _metres(centre),
        "detection_s_per_camera_frame": round(found.seconds_per_camera_frame, 4),
        "people": [_entry(rig, p, best[p.id], centre) for p in found.people],
    }
    (out / "people.json").write_text(json.dumps(listing, indent=2, allow_nan=False) + "\n")
    return listing


def list_people(config: Path, out: Path, progress: bool = False) -> dict[str, Any]:
    """The listing of ``config``'s recording (also written to ``out/people.json``): the frames a
    run of its whole range searches."""
    cfg = load_config(config)
    where = str(config)
    if cfg.input.kind == "masks":
        raise ConfigError(f"{where}: [input] kind 'masks' has no images to find people in")
    rig, findings = open_calibration(cfg, where)
    paths = {c: cfg.input.cameras[c].video for c in rig.names}
    for v in open_videos(rig, paths, where).values():  # names a video that cannot be read
        v.release()
    try:
        video = VideoFrames(rig, paths, lengths="shortest")
    except ValueError as e:
        raise ConfigError(f"{where}: [input]: {e}") from None
    try:
        return _listing(cfg, config, out, rig, findings, video, progress)
    finally:
        video.close()


def _listing(cfg: Any, config: Path, out: Path, rig: CameraRig, findings: list[str],
             video: VideoFrames, progress: bool) -> dict[str, Any]:  # fmt: skip
    """:func:`list_people`'s search and listing, from the opened ``video``."""
    where = str(config)
    n_video = video.n_video
    end = min(cfg.input.end, n_video) if cfg.input.end else n_video
    if cfg.input.first >= end:
        raise ConfigError(f"{where}: [input] first = {cfg.input.first} is past the videos' "
                          f"last frame ({n_video - 1}) or the range's end")  # fmt: skip
    frames = search_frames(cfg.input.first, end - 1, n_video)
    cache = Path(cfg.input.cache) if cfg.input.cache else None
    found = search(rig, video, frames, cfg.input.fps, cache, progress)
    subject = default_subject(found.people, common_point(rig)) if found.people else None
    head = {"config": str(config), "likely_subject": subject, "calibration_findings": findings}
    return write_listing(out, rig, video, found, subject, head, where)
