"""What one camera contributes to one frame: its silhouette (kept as a crop, cheap to hold for
many frames), the contour the ICP matches against, or the reason it sits the frame out.

A camera sits a frame out (``CameraView.contour is None``) when its mask is missing or unreadable,
empty (the person left the view), covers nearly the whole image (a failed background model), or
leaves fewer than ``MIN_CONTOUR_PX`` contour pixels inside the image;
the tracker then solves from the other cameras. Contour pixels on the image border are dropped:
there the silhouette is cut by the image, not by the person's outline. So are those within
``HIDDEN_MARGIN_PX`` of where another person hides the subject (a view's ``hidden`` region, the
other people's masks): there the silhouette is cut by someone in front, and the subject's outline
behind is not matched either (:mod:`twistcap.silhouette.correspondences`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.silhouette.correspondences import ContourIndex, Hidden
from twistcap.silhouette.outline import TANGENT_SIGMA_PX, boundary_pixels, boundary_tangents

Mask = NDArray[np.bool_]

FULL_FRACTION = 0.9  # a mask covering more of the image than this is not a person
MIN_CONTOUR_PX = 20  # fewer contour pixels than this: too little to match against
TANGENT_BORDER_PX = math.ceil(3 * TANGENT_SIGMA_PX) + 1  # no contour tangents this near a border
HIDDEN_MARGIN_PX = 3  # the hidden region grown by this: two masks' edges meet within a few px


@dataclass(frozen=True)
class CroppedMask:
    """A silhouette stored as its bounding box: ``bits`` ``(h, w)`` at ``origin`` ``(u0, v0)`` of
    an image of ``image_size`` ``(W, H)``."""

    bits: Mask
    origin: tuple[int, int]
    image_size: tuple[int, int]

    @classmethod
    def from_full(cls, mask: Mask) -> CroppedMask:
        m = np.asarray(mask, dtype=bool)
        if m.ndim != 2:
            raise ValueError(f"a mask must be (H, W), got shape {m.shape}")
        H, W = m.shape
        rows = np.flatnonzero(m.any(axis=1))
        if rows.size == 0:
            return cls(np.zeros((0, 0), dtype=bool), (0, 0), (W, H))
        cols = np.flatnonzero(m.any(axis=0))
        v0, v1, u0, u1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        return cls(m[v0:v1, u0:u1].copy(), (int(u0), int(v0)), (W, H))

    def tight(self) -> CroppedMask:
        """The same mask cropped to its own bounding box."""
        rows = np.flatnonzero(self.bits.any(axis=1))
        if rows.size == 0:
            return CroppedMask(np.zeros((0, 0), dtype=bool), (0, 0), self.image_size)
        cols = np.flatnonzero(self.bits.any(axis=0))
        v0, v1, u0, u1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        o = (self.origin[0] + int(u0), self.origin[1] + int(v0))
        return CroppedMask(self.bits[v0:v1, u0:u1].copy(), o, self.image_size)

    def grown(self, px: float) -> CroppedMask:
        """The mask grown (``px > 0``) or shrunk (``px < 0``) by ``|px|`` rounded to whole pixels
        (halves away from zero; a mask of pixels moves its edge by whole pixels, and a radius
        below 1 would change nothing): grown by ``r``, every pixel whose centre lies within
        ``r`` of a mask pixel's centre is added; shrunk, a mask pixel is kept when it lies
        farther than ``r`` from every pixel outside the mask (the exact Euclidean distance of
        the centres, as ``twistcap.synth.noise.erode_dilate``). Clipped to the image; the image
        border does not shrink it."""
        if not np.isfinite(px):
            raise ValueError(f"a mask can only grow by a finite number of pixels, got {px}")
        px = float(np.copysign(np.floor(abs(px) + 0.5), px))
        if px == 0 or self.bits.size == 0:
            return self
        W, H = self.image_size
        u0, v0 = self.origin
        h, w = self.bits.shape
        if px > 0:
            r = int(np.ceil(px)) + 1
            a, b = max(0, u0 - r), max(0, v0 - r)
            c, d = min(W, u0 + w + r), min(H, v0 + h + r)
            window = self.region((a, b), (d - b, c - a))
            out = distance_to_zeros(~window) <= px
            return CroppedMask(out, (a, b), self.image_size).tight()
        # pad by one pixel of background, except where the crop touches the image border
        pad = ((int(v0 > 0), int(v0 + h < H)), (int(u0 > 0), int(u0 + w < W)))
        edge = ((1 - pad[0][0], 1 - pad[0][1]), (1 - pad[1][0], 1 - pad[1][1]))
        window = np.pad(self.bits, pad, constant_values=False)
        window = np.pad(window, edge, mode="edge")  # the border: mask continues beyond it
        keep = distance_to_zeros(window) > -px
        (t, _), (left, _) = pad[0], pad[1]
        (et, _), (el, _) = edge[0], edge[1]
        keep = keep[t + et : t + et + h, left + el : left + el + w]
        return CroppedMask(keep & self.bits, self.origin, self.image_size).tight()

    @property
    def area(self) -> int:
        return int(self.bits.sum())

    def region(self, origin: tuple[int, int], shape: tuple[int, int]) -> Mask:
        """``shape`` ``(h, w)`` the mask over the pixels ``u0 <= u < u0 + w``,
        ``v0 <= v < v0 + h`` of the image, ``origin = (u0, v0)`` (False outside its box)."""
        h, w = shape
        out = np.zeros((h, w), dtype=bool)
        (mu, mv), (ru, rv) = self.origin, origin
        mh, mw = self.bits.shape
        u0, v0 = max(mu, ru), max(mv, rv)
        u1, v1 = min(mu + mw, ru + w), min(mv + mh, rv + h)
        if u1 > u0 and v1 > v0:
            out[v0 - rv : v1 - rv, u0 - ru : u1 - ru] = self.bits[
                v0 - mv : v1 - mv, u0 - mu : u1 - mu
            ]
        return out

    def full(self) -> Mask:
        """``(H, W)`` the whole mask."""
        W, H = self.image_size
        out = np.zeros((H, W), dtype=bool)
        u0, v0 = self.origin
        h, w = self.bits.shape
        out[v0 : v0 + h, u0 : u0 + w] = self.bits
        return out


def union_box(*masks: CroppedMask | None) -> tuple[int, int, int, int] | None:
    """``(u0, v0, u1, v1)`` (ends excluded) around the boxes of ``masks`` (``None`` and empty
    ones left out); ``None`` when none is left."""
    boxes = [(m.origin, m.bits.shape) for m in masks if m is not None and m.bits.size]
    if not boxes:
        return None
    return (min(o[0] for o, _ in boxes), min(o[1] for o, _ in boxes),
            max(o[0] + s[1] for o, s in boxes), max(o[1] + s[0] for o, s in boxes))  # fmt: skip


def overlap(a: CroppedMask, b: CroppedMask) -> tuple[int, int]:
    """The pixel counts of the intersection and the union of two cropped masks of the same
    image, computed on the union of their boxes."""
    if a.image_size != b.image_size:
        raise ValueError(f"masks of different images: {a.image_size} and {b.image_size}")
    box = union_box(a, b)
    if box is None:
        return 0, 0
    u0, v0, u1, v1 = box
    canvas = np.zeros((2, v1 - v0, u1 - u0), dtype=bool)
    for i, m in enumerate((a, b)):
        if m.bits.size == 0:
            continue
        h, w = m.bits.shape
        du, dv = m.origin[0] - u0, m.origin[1] - v0
        canvas[i, dv : dv + h, du : du + w] = m.bits
    inter = int(np.logical_and(canvas[0], canvas[1]).sum())
    return inter, int(np.logical_or(canvas[0], canvas[1]).sum())


def iou(a: CroppedMask, b: CroppedMask) -> float:
    """Intersection over union of two cropped masks of the same image (1.0 when both are
    empty), computed on the union of their boxes."""
    inter, union = overlap(a, b)
    return 1.0 if union == 0 else inter / union


def distance_to_zeros(mask: Mask) -> NDArray[np.float32]:
    """Each pixel's exact Euclidean distance to the nearest False pixel of ``mask`` (0 on
    them; far beyond any image's size where there is none): OpenCV's exact transform, the
    distances of scipy's and several times faster on silhouettes."""
    return cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _cut(m: CroppedMask, hidden: CroppedMask | None) -> CroppedMask:
    """``m`` without the pixels of ``hidden`` (``m`` itself when there are none)."""
    if hidden is None or m.bits.size == 0:
        return m
    return CroppedMask(m.bits & ~hidden.region(m.origin, m.bits.shape), m.origin, m.image_size)


def grown_iou(
    model: CroppedMask, observed: CroppedMask, px: float, hidden: CroppedMask | None = None
) -> float:
    """The IoU of ``observed`` and ``model`` grown by ``px`` pixels (shrunk if negative), for a
    fractional ``px`` the IoU of the soft mask that blends the model grown by the two whole
    radii around it (``(1 - f)`` of the nearer to zero, ``f`` of the farther, ``f`` the
    fraction): its intersection and union are those blends of the two masks', so the score
    moves smoothly with ``px`` (a mask's edge moves by whole pixels). 1.0 when both are
    empty. ``hidden`` pixels are left out of both masks, after the growing."""
    if not np.isfinite(px):
        raise ValueError(f"a mask can only grow by a finite number of pixels, got {px}")
    near = float(np.trunc(px))
    f = abs(px - near)
    observed = _cut(observed, hidden)
    inter, union = overlap(_cut(model.grown(near), hidden), observed)
    if f > 0:
        far = _cut(model.grown(near + np.copysign(1.0, px)), hidden)
        far_i, far_u = overlap(far, observed)
        inter, union = (1 - f) * inter + f * far_i, (1 - f) * union + f * far_u
    return 1.0 if union == 0 else float(inter / union)


@dataclass(frozen=True)
class CameraView:
    """One camera in one frame: the observed silhouette (``None`` if there is none), the contour
    to match (``None``: the camera sits this frame out, ``note`` says why)."""

    mask: CroppedMask | None
    contour: ContourIndex | None
    note: str = ""
    hidden: CroppedMask | None = None  # where others hide the subject, grown by the margin

    def seen(self, body: CroppedMask) -> CroppedMask:
        """``body`` (a mask of this camera's image: the rendered body, or the silhouette
        itself) without the hidden pixels: the part the image can confirm or deny."""
        return _cut(body, self.hidden)


def observe(
    mask: Mask | CroppedMask | None, note: str = "", hidden: Mask | CroppedMask | None = None
) -> CameraView:
    """The view of a camera from its silhouette ``(H, W)`` and the pixels where other people
    hide the subject, ``hidden`` (see the module docstring)."""
    if mask is None:
        return CameraView(None, None, note or "no mask")
    m = mask if isinstance(mask, CroppedMask) else CroppedMask.from_full(mask)
    h = _hidden_region(hidden, m.image_size)
    W, H = m.image_size
    area = m.area
    if area == 0:
        return CameraView(m, None, "empty mask (the person is not in view)", h)
    if area > FULL_FRACTION * W * H:
        msg = f"the mask covers {100 * area / (W * H):.0f}% of the image"
        return CameraView(m, None, msg, h)
    local = boundary_pixels(m.bits)
    px = local + np.asarray(m.origin)
    inner = (px[:, 0] > 0) & (px[:, 0] < W - 1) & (px[:, 1] > 0) & (px[:, 1] < H - 1)
    hid = None if h is None else Hidden(h.bits, h.origin)
    if hid is not None:
        inner &= ~hid.covers(px)
    px = px[inner]
    if px.shape[0] < MIN_CONTOUR_PX:
        return CameraView(m, None, f"only {px.shape[0]} contour pixels inside the image", h)
    tangents = boundary_tangents(m.bits, local[inner])
    # near a border that cuts the silhouette the smoothing sees background beyond the image:
    # those pixels are matched as rays
    b = TANGENT_BORDER_PX
    near = (px[:, 0] < b) | (px[:, 0] >= W - b) | (px[:, 1] < b) | (px[:, 1] >= H - b)
    tangents[near] = 0.0
    return CameraView(m, ContourIndex.build(px, tangents, hid), "", h)


def _hidden_region(
    hidden: Mask | CroppedMask | None, image_size: tuple[int, int]
) -> CroppedMask | None:
    """``hidden`` as a cropped mask grown by :data:`HIDDEN_MARGIN_PX` (``None`` when empty)."""
    if hidden is None:
        return None
    h = hidden if isinstance(hidden, CroppedMask) else CroppedMask.from_full(hidden)
    if h.image_size != image_size:
        raise ValueError(f"a hidden region of a {h.image_size} image for a {image_size} mask")
    if h.area == 0:
        return None
    return h.grown(HIDDEN_MARGIN_PX)
