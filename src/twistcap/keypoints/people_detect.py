"""Every person in one image, from MediaPipe's legacy pose solution (the ``video`` extra).

That solution finds one person per image, and only one that fills enough of it: a person far in
the background of a portrait camera is too small in the whole image for its detector. So:

1. the whole image gives the most prominent person;
2. that person is painted over with the image's median colour (painted black, the outline is
   found again as a person), and the image is cut into overlapping tiles of ``TILE_PX``: each
   tile is an image of its own, in which a distant person is large enough.

A tile's detection is kept when its landmarks are confident on average (``MIN_VISIBILITY``),
its mask has ``MIN_PERSON_PX`` pixels, and little of it lies on the painted area (a remainder of
a person found already). One person found in several tiles is kept once, with its largest mask.
Each detection costs a MediaPipe inference: one for the whole image and one per tile (the cost is
in ``make bench``). No other detector is used: none on the package index ships its weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.keypoints.mediapipe_pose import MediaPipePose

Image = NDArray[np.uint8]
Mask = NDArray[np.bool_]
Array = NDArray[np.float64]

TILE_PX = 640  # a tile's side: a person a third of a portrait camera's height fills one
TILE_STEP = 0.6  # tiles start this share of a tile apart (they overlap by the rest)
ERASE_MARGIN_PX = 20  # a found person is painted over this far beyond its mask
MIN_PERSON_PX = 2000  # a tile's detection with a smaller mask is not kept
MIN_VISIBILITY = 0.5  # nor one whose landmarks' mean confidence is lower
MAX_PAINTED_SHARE = 0.3  # nor one with more of its mask on the painted area
SAME_PERSON_SHARE = 0.5  # a smaller mask this much inside a larger one: the same person


@dataclass(frozen=True)
class Detection:
    """One person in one image.

    Attributes:
        keypoints: ``(33, 3)`` MediaPipe's landmarks, pixels of the whole image and confidence.
        box: ``(x0, y0, x1, y1)`` the mask's bounding box (pixels, end exclusive).
        mask: ``(y1 - y0, x1 - x0)`` the person's pixels inside ``box``.
    """

    keypoints: Array
    box: tuple[int, int, int, int]
    mask: Mask

    @property
    def pixels(self) -> int:
        return int(self.mask.sum())

    def full_mask(self, height: int, width: int) -> Mask:
        """The mask in an image of ``height`` × ``width``."""
        out = np.zeros((height, width), bool)
        x0, y0, x1, y1 = self.box
        out[y0:y1, x0:x1] = self.mask
        return out


def _detection(mask: Mask, keypoints: Array, x0: int, y0: int) -> Detection | None:
    """The detection of a tile at ``(x0, y0)`` in whole-image coordinates (None: no mask)."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    bx0, by0, bx1, by1 = int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1
    kp = keypoints.copy()
    kp[:, 0] += x0
    kp[:, 1] += y0
    return Detection(kp, (bx0 + x0, by0 + y0, bx1 + x0, by1 + y0), mask[by0:by1, bx0:bx1])


def tile_origins(height: int, width: int) -> list[tuple[int, int]]:
    """``(x0, y0)`` of the tiles covering an image (one tile along a side shorter than
    ``TILE_PX``)."""

    def starts(n: int) -> NDArray[np.int64]:
        if n <= TILE_PX:
            return np.zeros(1, np.int64)
        count = int(np.ceil((n - TILE_PX) / (TILE_STEP * TILE_PX))) + 1
        return np.linspace(0, n - TILE_PX, count).round().astype(np.int64)

    return [(int(x), int(y)) for y in starts(height) for x in starts(width)]


def _overlap(a: Detection, b: Detection) -> int:
    """Pixels in both masks."""
    x0, y0 = max(a.box[0], b.box[0]), max(a.box[1], b.box[1])
    x1, y1 = min(a.box[2], b.box[2]), min(a.box[3], b.box[3])
    if x1 <= x0 or y1 <= y0:
        return 0
    ma = a.mask[y0 - a.box[1] : y1 - a.box[1], x0 - a.box[0] : x1 - a.box[0]]
    mb = b.mask[y0 - b.box[1] : y1 - b.box[1], x0 - b.box[0] : x1 - b.box[0]]
    return int((ma & mb).sum())


def distinct(detections: list[Detection]) -> list[Detection]:
    """The detections, largest mask first, without those mostly inside a larger one."""
    kept: list[Detection] = []
    for d in sorted(detections, key=lambda d: -d.pixels):
        if all(_overlap(d, k) < SAME_PERSON_SHARE * d.pixels for k in kept):
            kept.append(d)
    return kept


def painted_over(image_bgr: Image, mask: Mask) -> Image:
    """A copy of ``image_bgr`` with ``mask``'s pixels in the image's median colour (in black,
    the painted shape's outline is found as a person), taken over every 4th row and column."""
    out = image_bgr.copy()
    out[mask] = np.median(image_bgr[::4, ::4].reshape(-1, 3), axis=0).astype(np.uint8)
    return out


class PeopleDetector:
    """Every person in single images (see the module's notes)."""

    def __init__(self) -> None:
        self._pose = MediaPipePose(still=True)

    def close(self) -> None:
        self._pose.close()

    def detect(self, frame_bgr: Image) -> list[Detection]:
        """The people in a colour image ``(H, W, 3)``, largest mask first."""
        H, W = frame_bgr.shape[:2]
        mask, kp = self._pose.process(frame_bgr)
        first = _detection(mask, kp, 0, 0)
        found = [first] if first is not None else []
        painted = np.zeros((H, W), bool)
        if first is not None:
            size = 2 * ERASE_MARGIN_PX + 1
            painted = cv2.dilate(mask.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
        image = painted_over(frame_bgr, painted)
        for x0, y0 in tile_origins(H, W):
            tile = np.ascontiguousarray(image[y0 : y0 + TILE_PX, x0 : x0 + TILE_PX])
            d = _detection(*self._pose.process(tile), x0, y0)
            if d is None or d.pixels < MIN_PERSON_PX:
                continue
            if float(np.mean(d.keypoints[:, 2])) < MIN_VISIBILITY:
                continue
            x0b, y0b, x1b, y1b = d.box
            if (d.mask & painted[y0b:y1b, x0b:x1b]).sum() > MAX_PAINTED_SHARE * d.pixels:
                continue
            found.append(d)
        return distinct(found)
