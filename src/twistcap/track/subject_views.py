"""Whether each camera sees the subject: a view whose silhouette is someone else's sits the
frame out.

A segmentation that sees one person per image (MediaPipe's) can hold on to another person in a
view, an experimenter passing in front of the subject or a second participant. Fitted to, that
silhouette pulls the body towards someone else. So before a frame is fitted, each camera's
silhouette is compared with the body as the last frame left it, rendered in that camera (the IoU
of the two, ``subject_iou``). Between two frames the subject moves little, and every camera sees
that motion alike; a camera whose IoU falls below :data:`SOMEONE_ELSE_RATIO` times the best of
the other cameras' holds someone else, or no one where the subject is. It sits the frame out,
its silhouette and its keypoints (which come from the same detection), and its note says why.

The rule is relative, so a fast motion that lowers every camera's IoU declares nothing. It
compares with the best other camera, not with their median: a person who walks close past the
subject can be the more prominent one in most of the views at once, and then the median is
hers. The ratio was chosen before measuring anything: the subject's own silhouette overlaps
last frame's body about as well in every view, so half the best overlap means most of the
silhouette lies where the subject is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from twistcap.silhouette.views import CameraView, CroppedMask, iou

Array = NDArray[np.float64]

SOMEONE_ELSE_RATIO = 0.5
MIN_OTHERS = 1  # a camera is judged against at least this many others
# Below this many pixels of the body in a camera, a one-frame-old rendering's IoU is mostly
# its edge (the subject at the border of the view or far away): the camera is not judged.
MIN_JUDGED_PX = 1000


def subject_ious(predicted: Sequence[CroppedMask], views: Sequence[CameraView]) -> Array:
    """``(C,)`` the IoU of each camera's silhouette with ``predicted`` (the body rendered at the
    last frame's pose); NaN for a camera without a silhouette to match or with too little of
    the body in view to judge."""
    out = np.full(len(views), np.nan)
    for c, (body, view) in enumerate(zip(predicted, views, strict=True)):
        if view.contour is None or view.mask is None or body.area < MIN_JUDGED_PX:
            continue
        out[c] = iou(CroppedMask(body.bits, body.origin, view.mask.image_size), view.mask)
    return out


def someone_else(ious: Array) -> NDArray[np.bool_]:
    """``(C,)`` the cameras whose ``ious`` (:func:`subject_ious`) fall below
    :data:`SOMEONE_ELSE_RATIO` times the best of the other judged cameras'."""
    judged = np.isfinite(ious)
    out = np.zeros(ious.shape, dtype=bool)
    for c in np.flatnonzero(judged):
        others = ious[judged & (np.arange(ious.size) != c)]
        if others.size >= MIN_OTHERS:
            out[c] = ious[c] < SOMEONE_ELSE_RATIO * float(others.max())
    return out


def without_someone_else(
    views: Sequence[CameraView], keypoints: Array | None, ious: Array
) -> tuple[list[CameraView], Array | None]:
    """``views`` and ``keypoints`` ``(C, K, 3)`` with the cameras :func:`someone_else` names
    sitting out: no contour (the note gives the IoUs) and no keypoint confidence."""
    out = list(views)
    flags = someone_else(ious)
    if not flags.any():
        return out, keypoints
    kp = None if keypoints is None else np.array(keypoints, dtype=np.float64)
    for c in np.flatnonzero(flags):
        best = float(np.max(ious[np.isfinite(ious) & (np.arange(ious.size) != c)]))
        note = (f"not the subject: its silhouette overlaps the body at the last frame's pose by "
                f"IoU {ious[c]:.2f}, the best other camera's by {best:.2f}")  # fmt: skip
        out[c] = CameraView(views[c].mask, None, note)
        if kp is not None:
            kp[c, :, 2] = 0.0
    return out, kp
