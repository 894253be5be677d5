"""The search of a recording for people, shared by ``twistcap people`` and the tracking of a
recording whose subject is chosen (``[input] subject``): every person in every view at some
frames (:mod:`twistcap.keypoints.people_detect`), grouped across views and linked across
frames (:mod:`twistcap.keypoints.people`).

With a cache folder, each searched frame's detections are kept in ``<cache>/_people/`` as
``<frame:06d>.npz`` with ``meta.json`` (what they were found in: the videos' paths, sizes and
modification times, MediaPipe's version and the detector's settings; when those change, the
frames are searched again). The grouping is cheap and is made again from them.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from twistcap.camera import CameraRig
from twistcap.config import ConfigError
from twistcap.keypoints.people import SEARCH_EVERY, Person, associate, link
from twistcap.keypoints.people_detect import Detection, PeopleDetector
from twistcap.sources.files import VideoFrames

SEARCH_FORMAT = 1  # of the cached detections; bump when what is cached changes
SEARCH_DIR = "_people"


@dataclass
class Search:
    """The people found: ``found[frame][c]`` camera ``c``'s detections at each searched frame,
    ``owner[frame]`` the person each placed detection ``(c, i)`` belongs to, and the seconds
    the detection took per camera frame (0 when every frame came from the cache)."""

    frames: list[int]
    found: dict[int, list[list[Detection]]]
    people: list[Person]
    owner: dict[int, dict[tuple[int, int], int]]
    seconds_per_camera_frame: float

    def mask_px(self) -> dict[int, float]:
        """Each person's mean mask size in pixels over their detections."""
        sizes: dict[int, list[int]] = {}
        for f, owners in self.owner.items():
            for (c, i), pid in owners.items():
                sizes.setdefault(pid, []).append(self.found[f][c][i].pixels)
        return {pid: float(np.mean(v)) for pid, v in sizes.items()}

    def largest(self) -> dict[int, tuple[int, int, int]]:
        """Each person's largest detection: ``(frame, camera index, detection index)``."""
        out: dict[int, tuple[int, int, int]] = {}
        for f in self.frames:
            for (c, i), pid in self.owner.get(f, {}).items():
                best = out.get(pid)
                if best is None or self.found[f][c][i].pixels > self._px(best):
                    out[pid] = (f, c, i)
        return out

    def _px(self, at: tuple[int, int, int]) -> int:
        return self.found[at[0]][at[1]][at[2]].pixels


def search_frames(first: int, last: int, n_video: int, every: int = SEARCH_EVERY) -> list[int]:
    """The frames searched for a run from ``first`` to ``last`` (input frames) of a video of
    ``n_video`` frames: every ``every``-th from ``first``, up to the first at or past ``last``
    (the video's last frame if it ends before): each tracked frame lies between two searched
    ones, which a longer run of the same recording searches too."""
    frames = [f for f in range(first, n_video, every) if f < last + every]
    if frames and frames[-1] < last:
        frames.append(n_video - 1)
    return frames


def open_videos(rig: CameraRig, paths: dict[str, str], where: str) -> dict[str, cv2.VideoCapture]:
    """Each camera's video, or ``ConfigError`` naming one that cannot be read."""
    videos = {c: cv2.VideoCapture(paths[c]) for c in rig.names}
    for c, v in videos.items():
        if not v.isOpened() or int(v.get(cv2.CAP_PROP_FRAME_COUNT)) < 1:
            for w in videos.values():
                w.release()
            raise ConfigError(f"{where}: camera {c}'s video {paths[c]} cannot be read or has "
                              "no frames")  # fmt: skip
    return videos


def search(rig: CameraRig, video: VideoFrames, frames: list[int], fps: float,
           cache: Path | None = None, progress: bool = False) -> Search:  # fmt: skip
    """The people of ``frames`` in the videos of ``video`` (see the module docstring); a
    camera whose frame cannot be read has no detections there."""
    from tqdm import tqdm

    store = _Store(cache / SEARCH_DIR, _key(rig, video.paths)) if cache is not None else None
    detector: PeopleDetector | None = None
    people: list[Person] = []
    found: dict[int, list[list[Detection]]] = {}
    owner: dict[int, dict[tuple[int, int], int]] = {}
    seconds, searched = 0.0, 0
    try:
        for frame in tqdm(frames, desc="people", unit="frame", disable=not progress):
            dets = store.get(frame, len(rig)) if store is not None else None
            if dets is None:
                images = {cam: video.read(cam, frame) for cam in rig.names}
                detector = detector or PeopleDetector()
                t0 = time.perf_counter()
                dets = [[] if (im := images[cam]) is None else detector.detect(im)
                        for cam in rig.names]  # fmt: skip
                seconds, searched = seconds + time.perf_counter() - t0, searched + 1
                if store is not None:
                    store.put(frame, dets)
            found[frame] = dets
            groups = associate(rig, [[d.keypoints for d in per_cam] for per_cam in dets])
            owner[frame] = {}
            for pid, group in zip(link(people, frame, groups, fps), groups, strict=True):
                owner[frame].update({(c, i): pid for c, i in group.members.items()})
    finally:
        if detector is not None:
            detector.close()
    per_frame = seconds / (searched * len(rig)) if searched else 0.0
    return Search(list(frames), found, people, owner, per_frame)


def _key(rig: CameraRig, paths: dict[str, str]) -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version

    from twistcap.keypoints import people_detect
    from twistcap.keypoints.mediapipe_pose import detector_key

    try:
        mp_version = version("mediapipe")
    except PackageNotFoundError:
        mp_version = "not installed"
    videos = []  # in the rig's order: a frame's detections are stored by camera index
    for c in rig.names:
        st = Path(paths[c]).stat()
        videos.append([c, str(Path(paths[c]).resolve()), st.st_size, st.st_mtime_ns])
    tiles = [people_detect.TILE_PX, people_detect.TILE_STEP, people_detect.ERASE_MARGIN_PX,
             people_detect.MIN_PERSON_PX, people_detect.MIN_VISIBILITY,
             people_detect.MAX_PAINTED_SHARE, people_detect.SAME_PERSON_SHARE]  # fmt: skip
    return {"format": SEARCH_FORMAT, "mediapipe": mp_version, "videos": videos,
            "tiles": tiles, **detector_key()}  # fmt: skip


class _Store:
    """One ``.npz`` of detections per searched frame (see the module docstring)."""

    def __init__(self, folder: Path, key: dict[str, Any]) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        meta = folder / "meta.json"
        try:
            old = json.loads(meta.read_text()) if meta.exists() else None
        except (OSError, json.JSONDecodeError):
            old = None
        if old != key:
            for f in folder.glob("[0-9]*.npz"):
                f.unlink()
            meta.write_text(json.dumps(key, indent=1))

    def get(self, frame: int, cameras: int) -> list[list[Detection]] | None:
        path = self.folder / f"{frame:06d}.npz"
        if not path.exists():
            return None
        try:
            with np.load(path) as z:
                counts = z["counts"]
                if counts.shape != (cameras,):
                    return None
                return [[Detection(z[f"kp{c}_{i}"], tuple(int(v) for v in z[f"box{c}_{i}"]),
                                   z[f"mask{c}_{i}"].astype(bool))  # type: ignore[arg-type]
                         for i in range(int(counts[c]))] for c in range(cameras)]  # fmt: skip
        except (OSError, ValueError, KeyError):
            return None  # unreadable: searched again

    def put(self, frame: int, dets: list[list[Detection]]) -> None:
        arrays: dict[str, np.ndarray] = {"counts": np.array([len(d) for d in dets])}
        for c, per_cam in enumerate(dets):
            for i, d in enumerate(per_cam):
                arrays[f"kp{c}_{i}"] = d.keypoints
                arrays[f"box{c}_{i}"] = np.array(d.box)
                arrays[f"mask{c}_{i}"] = d.mask
        tmp = self.folder / f"{frame:06d}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        tmp.replace(self.folder / f"{frame:06d}.npz")
