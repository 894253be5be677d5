"""What a frame source is: per-frame camera views of a sequence, in rig order, and optionally 2D
keypoint detections (a ``keypoint_set`` and ``keypoints(k)``); :class:`WithKeypoints` adds
another provider's keypoints to any source, :class:`FirstFrames` shows only a source's first
frames."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from twistcap.keypoints.sets import check_detections
from twistcap.silhouette.views import CameraView

Image = NDArray[np.uint8]


class FrameSource(Protocol):
    """Per-frame camera views of a sequence."""

    def __len__(self) -> int: ...

    def views(self, k: int) -> list[CameraView]:
        """Frame ``k``'s view in every camera of the rig, in rig order."""
        ...

    def image(self, k: int, c: int) -> Image | None:
        """Frame ``k``'s picture in camera ``c`` for overlays, or ``None``."""
        ...


def source_keypoints(source: FrameSource, k: int, n_cameras: int) -> NDArray[np.float64] | None:
    """Frame ``k``'s keypoint detections ``(C, K, 3)`` if the source gives keypoints (it then
    has ``keypoint_set`` and ``keypoints(k)``), else ``None``."""
    get = getattr(source, "keypoints", None)
    if get is None:
        return None
    kset = source.keypoint_set  # type: ignore[attr-defined]
    return check_detections(get(k), n_cameras, kset, f"frame {k}'s keypoints")


class WithKeypoints:
    """A frame source with keypoints from another provider (anything with ``keypoint_set`` and
    ``keypoints(k)``: OpenPose files beside silhouette folders or videos with a background, or
    the studio's simulated detector)."""

    def __init__(self, source: Any, provider: Any) -> None:
        self.source = source
        self.provider = provider
        self.keypoint_set = provider.keypoint_set
        self.frames = list(getattr(source, "frames", range(len(source))))

    def __len__(self) -> int:
        return len(self.source)

    def views(self, k: int) -> list[CameraView]:
        return self.source.views(k)

    def image(self, k: int, c: int) -> Image | None:
        return self.source.image(k, c)

    def keypoints(self, k: int) -> NDArray[np.float64]:
        return self.provider.keypoints(k)

    def people(self, k: int) -> NDArray[np.int64] | None:
        """``(C,)`` how many people each camera's detector listed in frame ``k``, when the
        provider says (OpenPose files do; MediaPipe sees one person)."""
        count = getattr(self.provider, "people", None)
        return None if count is None else count(k)


class FirstFrames:
    """The first ``n`` frames of a frame source (with its keypoints, if it has them)."""

    def __init__(self, source: Any, n: int) -> None:
        if not 0 < n <= len(source):
            raise ValueError(f"the first {n} of {len(source)} frames")
        self.source, self.n = source, n
        self.frames = list(getattr(source, "frames", range(len(source))))[:n]
        if hasattr(source, "keypoint_set"):
            self.keypoint_set = source.keypoint_set
            self.keypoints = source.keypoints
        if hasattr(source, "people"):
            self.people = source.people

    def __len__(self) -> int:
        return self.n

    def views(self, k: int) -> list[CameraView]:
        if not 0 <= k < self.n:
            raise IndexError(f"frame {k} is outside the first {self.n}")
        return self.source.views(k)

    def image(self, k: int, c: int) -> Image | None:
        return self.source.image(k, c)
