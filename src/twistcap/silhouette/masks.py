"""Foreground masks from images: background differencing against a background image or a
background learnt over the sequence (per-pixel temporal median), then cleaning (morphological
opening and closing, the largest connected component, holes filled)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]
Mask = NDArray[np.bool_]


def _as_image(img: NDArray, name: str) -> NDArray[np.float32]:
    a = np.asarray(img)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3)):
        raise ValueError(f"{name} must be an (H, W) or (H, W, 3) image, got shape {a.shape}")
    return a.astype(np.float32).reshape(a.shape[0], a.shape[1], -1)


def median_background(frames: Sequence[NDArray]) -> Image:
    """Per-pixel temporal median of ``frames`` (all the same shape): the background where the
    person moves enough that each pixel is free more than half of the time."""
    if len(frames) == 0:
        raise ValueError("median_background needs at least one frame")
    shapes = {np.asarray(f).shape for f in frames}
    if len(shapes) != 1:
        raise ValueError(f"frames differ in shape: {sorted(shapes)}")
    return np.median(np.stack([np.asarray(f) for f in frames]), axis=0).astype(np.uint8)


def difference_mask(frame: NDArray, background: NDArray, threshold: float = 25.0) -> Mask:
    """Pixels whose colour differs from the background by more than ``threshold`` (Euclidean
    distance over the channels, 0-255 scale)."""
    f = _as_image(frame, "frame")
    b = _as_image(background, "background")
    if f.shape != b.shape:
        raise ValueError(f"frame {f.shape[:2]} and background {b.shape[:2]} differ in size")
    return np.sqrt(((f - b) ** 2).sum(axis=2)) > threshold


def clean_mask(
    mask: Mask,
    open_px: int = 2,
    close_px: int = 4,
    largest_only: bool = True,
    max_hole_px: int = 400,
) -> Mask:
    """Remove specks (opening with a disc of radius ``open_px``), close small gaps (closing,
    ``close_px``), keep the largest connected component, and fill holes smaller than
    ``max_hole_px`` pixels (larger ones can be real: an arm resting on the hip encloses
    background).

    After the opening, the work is done on the mask's bounding box with a margin the closing
    cannot cross: the result is that of :func:`_clean_opened` on the whole image (a person fills
    a small part of a camera's frame, and connected components cost in proportion to pixels)."""
    m = _opened(np.asarray(mask, dtype=np.uint8), open_px)
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if rows.size == 0:
        return np.zeros(m.shape, dtype=bool)
    margin = 2 * max(close_px, 0) + 2
    y0, x0 = max(rows[0] - margin, 0), max(cols[0] - margin, 0)
    y1, x1 = min(rows[-1] + margin + 1, m.shape[0]), min(cols[-1] + margin + 1, m.shape[1])
    out = np.zeros(m.shape, dtype=bool)
    out[y0:y1, x0:x1] = _clean_opened(m[y0:y1, x0:x1], close_px, largest_only, max_hole_px)
    return out


def _opened(m: NDArray[np.uint8], open_px: int) -> NDArray[np.uint8]:
    if open_px <= 0:
        return m
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1, 2 * open_px + 1))
    return cv2.morphologyEx(m, cv2.MORPH_OPEN, k)


def _clean_opened(m: NDArray[np.uint8], close_px: int, largest_only: bool,
                  max_hole_px: int) -> Mask:  # fmt: skip
    """:func:`clean_mask`'s steps after the opening, on every pixel of ``m``: holes are the
    background components that do not touch ``m``'s border."""
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1, 2 * close_px + 1))
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
    if largest_only:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        if n > 1:
            biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            m = (labels == biggest).astype(np.uint8)
    if max_hole_px > 0:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(1 - m, connectivity=4)
        H, W = m.shape
        x, y, w, h, area = stats.T
        touches_border = (x == 0) | (y == 0) | (x + w == W) | (y + h == H)
        filled = ~touches_border & (area < max_hole_px)
        filled[0] = False  # label 0 is the mask itself
        m = m | filled[labels]
    return m.astype(bool)
