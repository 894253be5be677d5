"""Videos without a background plate: the person segmented in every frame by a detector that
also gives 2D body landmarks (MediaPipe Pose, the ``video`` extra), with an on-disk cache.

The cache holds, per camera, ``CACHE/<camera>/<frame:06d>.png`` (the mask, 0/255) and
``<frame:06d>.kp.npy`` (the landmarks ``(33, 3)``: x, y, confidence), written atomically frame by
frame, and ``meta.json`` with what they were computed from: the video (path, size, modification
time, frame count), the run's first frame and stride, the detector's settings, MediaPipe's
version and the cache's format version. A rerun reads the cached frames and runs the detector
only on the others; when any of those facts changes, that camera's cached frames are discarded
(only files named as above are deleted).

The detector tracks the person from frame to frame (video mode), so its output for a frame
depends on the frames before it. When it has to start at a frame whose predecessors are cached
(a resumed or extended run), it is first run again over those predecessors, without writing them:
a resumed run then sees exactly the masks and landmarks of an uninterrupted one, at the cost of
the detector's time for the frames already done, once.

A frame in which the detector finds nobody makes that camera sit the frame out ("no person
detected") and gives no keypoints.

With the other people's regions (:class:`twistcap.keypoints.others.OtherPeople`, from a search
of the recording), a frame whose mask lies more on them than off it (the detector followed
someone else) is detected again from a reset, with them painted over, so that it finds the
subject. Painting is kept to those frames: the detector's result depends on every pixel
around the person it follows, and a painted patch next to the subject changes it. The regions
are cut from the mask and are the view's hidden region, where nothing is matched. A subject
small in a view is segmented in a window around it
(:meth:`~twistcap.keypoints.others.OtherPeople.window`). Each cached frame records a digest of
the regions and the window (``<frame:06d>.paint``, none without them): a frame segmented with
others is computed again, and a longer run keeps the frames it shares with a shorter one.
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.camera import CameraRig
from twistcap.keypoints.mediapipe_pose import MediaPipePose, detector_key
from twistcap.keypoints.others import OtherPeople
from twistcap.keypoints.people_detect import painted_over
from twistcap.keypoints.sets import MEDIAPIPE_POSE, KeypointSet, no_detection
from twistcap.silhouette.views import CameraView, CroppedMask, observe
from twistcap.sources.files import VideoFrames

Image = NDArray[np.uint8]
Mask = NDArray[np.bool_]
Array = NDArray[np.float64]


class DetectionCache:
    """Masks and landmarks of one camera's video, one pair of files per frame."""

    def __init__(
        self, folder: str | Path, key: dict[str, object], image_size: tuple[int, int]
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.image_size = image_size
        meta = self.folder / "meta.json"
        old = None
        if meta.exists():
            try:
                old = json.loads(meta.read_text())
            except (OSError, json.JSONDecodeError):
                old = None
        for f in self.folder.iterdir():  # leftovers of an interrupted write
            if _TMP.fullmatch(f.name):
                f.unlink()
        if old != key:
            for f in self.folder.iterdir():
                if _OWN.fullmatch(f.name):
                    f.unlink()
            meta.write_text(json.dumps(key, indent=1))

    def _paths(self, frame: int) -> tuple[Path, Path]:
        return self.folder / f"{frame:06d}.png", self.folder / f"{frame:06d}.kp.npy"

    def _painted(self, frame: int) -> str:
        """The digest of what was painted over in ``frame`` ("" when nothing was)."""
        path = self.folder / f"{frame:06d}.paint"
        try:
            return path.read_text() if path.exists() else ""
        except OSError:
            return "unreadable"

    def get(self, frame: int, painted: str = "") -> tuple[Mask, Array] | None:
        """The cached mask and landmarks of ``frame``, segmented with ``painted`` (the digest
        of the other people painted over, :meth:`~twistcap.keypoints.others.OtherPeople.key`);
        ``None`` when there are none of those."""
        mpath, kpath = self._paths(frame)
        if not (mpath.exists() and kpath.exists()) or self._painted(frame) != painted:
            return None
        img = cv2.imread(str(mpath), cv2.IMREAD_GRAYSCALE)
        try:
            kp = np.load(kpath)
        except (OSError, ValueError):
            return None
        W, H = self.image_size
        if img is None or img.shape != (H, W) or kp.shape != (len(MEDIAPIPE_POSE), 3):
            return None  # unreadable or foreign: computed again
        return img > 127, kp

    def put(self, frame: int, mask: Mask, kp: Array, painted: str = "") -> None:
        mpath, kpath = self._paths(frame)
        mpath.unlink(missing_ok=True)  # the frame counts as cached once its mask is written
        paint = self.folder / f"{frame:06d}.paint"
        if painted:
            paint.write_text(painted)
        else:
            paint.unlink(missing_ok=True)
        tmp_m = mpath.with_name(mpath.stem + ".tmp.png")
        if not cv2.imwrite(str(tmp_m), mask.astype(np.uint8) * 255, [cv2.IMWRITE_PNG_BILEVEL, 1]):
            raise OSError(f"{tmp_m}: cannot write the cached mask")
        tmp_k = kpath.with_name(f"{frame:06d}.tmp.npy")
        np.save(tmp_k, kp)
        os.replace(tmp_k, kpath)
        os.replace(tmp_m, mpath)  # the mask last: a frame counts as cached once both exist


SOMEONE_ELSE_SHARE = 0.5  # a mask more on the other people's region than off it is theirs
CACHE_FORMAT = 2  # bump when what is cached, or how masks are made, changes
_OWN = re.compile(r"\d{6}\.(png|kp\.npy|paint)")
_TMP = re.compile(r"\d{6}\.tmp\.(png|npy)")


def _cache_key(path: str, n_video: int, first: int, stride: int) -> dict[str, object]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        mp_version = version("mediapipe")
    except PackageNotFoundError:
        mp_version = "not installed"
    st = os.stat(path)
    return {
        "format": CACHE_FORMAT,
        "mediapipe": mp_version,
        "video": str(Path(path).resolve()),
        "bytes": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "frames": n_video,
        "first": first,
        "stride": stride,
        **detector_key(),
    }


class SegmentedVideoSource:
    """A frame source (:class:`twistcap.sources.base.FrameSource`) from one video per camera: masks
    and keypoints (:data:`twistcap.keypoints.sets.MEDIAPIPE_POSE`) from the detector, cached in
    ``cache_dir``. ``seconds_detecting`` counts the detector's time (cache hits excluded)."""

    keypoint_set: KeypointSet = MEDIAPIPE_POSE

    def __init__(
        self,
        rig: CameraRig,
        videos: dict[str, str],
        cache_dir: str | Path,
        first: int = 0,
        end: int | None = None,
        stride: int = 1,
        lengths: str = "error",
        others: OtherPeople | None = None,
    ) -> None:
        from twistcap.keypoints.mediapipe_pose import INSTALL_HINT, mediapipe_available

        if not mediapipe_available():
            raise ValueError(f"input kind 'segment': {INSTALL_HINT}")
        self.rig = rig
        self.video = VideoFrames(rig, videos, first, end, stride, lengths)
        self.frames = self.video.frames
        self.others = others
        self.caches = {}
        for c in rig.names:
            key = _cache_key(self.video.paths[c], self.video.n_video, first, stride)
            self.caches[c] = DetectionCache(Path(cache_dir) / c, key, (rig[c].width, rig[c].height))
        self._detectors: dict[str, MediaPipePose] = {}
        self._last: dict[str, int] = {}  # the frame each camera's detector saw last
        self._memo: tuple[int, list[CameraView], Array] | None = None
        self.seconds_detecting = 0.0
        self.frames_detected = 0
        self.frames_repainted = 0  # detections made again with the other people painted over

    def __len__(self) -> int:
        return len(self.frames)

    def _detect(self, c: str, k: int) -> tuple[Mask | None, Array, str]:
        frame = self.frames[k]
        hit = self.caches[c].get(frame, self._painted(c, k))
        if hit is not None:
            mask, kp = hit
        else:
            img = self.video.read(c, frame)
            if img is None:  # the detector skips it, as it did in any earlier run
                return None, no_detection(len(self.keypoint_set)), f"unreadable video frame {frame}"
            if c not in self._detectors:
                self._detectors[c] = MediaPipePose()
            try:
                if self._last.get(c) != (self.frames[k - 1] if k else None):
                    self._detectors[c].reset()  # it tracks from frame to frame: replay the
                    for j in range(k):  # frames before this one (cached: not written again)
                        prior = self.video.read(c, self.frames[j])
                        if prior is not None:
                            self._run(c, j, prior)
                        self._last[c] = self.frames[j]
                mask, kp = self._run(c, k, img)
            finally:
                self._detectors[c].release_stderr()  # also when Ctrl-C stops the replay
            self.caches[c].put(frame, mask, kp, self._painted(c, k))
        if not mask.any() and not np.any(kp[:, 2] > 0):
            return None, kp, "no person detected"
        return mask, kp, ""

    def _painted(self, c: str, k: int) -> str:
        """The digest of what camera ``c``'s frame ``k`` is segmented with ("" for nothing)."""
        if self.others is None:
            return ""
        return self.others.key(self.rig.names.index(c), self.frames[k])

    def _hidden(self, c: str, k: int) -> CroppedMask | None:
        """Camera ``c``'s region of other people at frame ``k`` (``None``: nobody)."""
        if self.others is None:
            return None
        return self.others.region(self.rig.names.index(c), self.frames[k])

    def _run(self, c: str, k: int, img: Image) -> tuple[Mask, Array]:
        """The detector on frame ``k`` of camera ``c``, whose picture is ``img``; when its mask
        lies on another person, again from a reset on the picture with them painted over. The
        other people are cut from the mask."""
        hidden = self._hidden(c, k)
        full = None if hidden is None else hidden.full()
        window = None
        if self.others is not None:
            window = self.others.window(self.rig.names.index(c), self.frames[k])
        t0 = time.perf_counter()
        mask, kp = self._process(c, img, window)
        on_others = 0 if full is None else int((mask & full).sum())
        if on_others > SOMEONE_ELSE_SHARE * mask.sum():
            self._detectors[c].reset()  # it follows someone else: start again without them
            mask, kp = self._process(c, painted_over(img, full), window)
            self.frames_repainted += 1
        if full is not None:
            mask = mask & ~full
        self.seconds_detecting += time.perf_counter() - t0
        self.frames_detected += 1
        self._last[c] = self.frames[k]
        return mask, kp

    def _process(
        self, c: str, img: Image, window: tuple[int, int, int, int] | None
    ) -> tuple[Mask, Array]:
        """Camera ``c``'s detector on ``img``, or on its ``window`` (mapped back)."""
        if window is None:
            return self._detectors[c].process(img)
        x0, y0, x1, y1 = window  # a subject small in the image: segmented around it
        part, kp = self._detectors[c].process(np.ascontiguousarray(img[y0:y1, x0:x1]))
        mask = np.zeros(img.shape[:2], dtype=bool)
        mask[y0:y1, x0:x1] = part
        kp[:, :2] += (x0, y0)
        return mask, kp

    def _frame(self, k: int) -> tuple[list[CameraView], Array]:
        if self._memo is not None and self._memo[0] == k:
            return self._memo[1], self._memo[2]
        views, kps = [], []
        for c in self.rig.names:
            mask, kp, note = self._detect(c, k)
            views.append(observe(mask, note, self._hidden(c, k) if mask is not None else None))
            kps.append(kp)
        self._memo = (k, views, np.stack(kps))
        return views, self._memo[2]

    def views(self, k: int) -> list[CameraView]:
        return self._frame(k)[0]

    def keypoints(self, k: int) -> Array:
        """Frame ``k``'s landmarks ``(C, 33, 3)`` in every camera (confidence 0 where none)."""
        return self._frame(k)[1]

    def image(self, k: int, c: int) -> Image | None:
        return self.video.read(self.rig[c].name, self.frames[k])

    def close(self) -> None:
        for d in self._detectors.values():
            d.close()
        self.video.close()
