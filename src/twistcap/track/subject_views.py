"""Whether each camera sees the subject: a view whose silhouette is someone else's sits the
frame out.

A segmentation that sees one person per image (MediaPipe's) can hold on to another person in a
view, an experimenter passing in front of the subject or a second participant. Fitted to, that
silhouette pulls the body towards someone else. So before a frame is fitted, each camera's
silhouette is compared with the body as the last frame left it, rendered in that camera (the IoU
of the two, ``subject_iou``). A camera whose IoU falls below :data:`SOMEONE_ELSE_RATIO` times
the best other camera's is suspect. It is judged once more against the body fitted without it
(:func:`confirmed`): the subject's own view overlaps that fit again, someone else's does not
(a body that moves sideways by a few centimetres between frames keeps its IoU in the cameras
that look along the motion and loses it in those across it). A camera named both times sits
the frame out, its silhouette and its keypoints (with input kind `segment` they come from the
same detection; OpenPose files' keypoints sit out all the same), and its note says why.

The rule is relative, so a fast motion that lowers every camera's IoU declares nothing. It
compares with the best other camera, not with their median: a person who walks close past the
subject can be the more prominent one in most of the views at once, and then the median is
hers. The first frame of a run is not judged: its start pose was not fitted to the
silhouettes. The ratio was chosen before measuring anything: the subject's own silhouette
overlaps the body about as well in every view, so half the best overlap means most of the
silhouette lies where the subject is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from twistcap.silhouette.views import CameraView, CroppedMask, iou

Array = NDArray[np.float64]

SOMEONE_ELSE_RATIO = 0.5
MIN_OTHERS = 2  # with one other camera, nothing tells which of the two sees someone else
NOT_THE_SUBJECT = "not the subject"  # how a camera's note says it sat the frame out for this
# Below this many pixels of the body in a camera, a one-frame-old rendering's IoU is mostly
# its edge (the subject at the border of the view or far away): the camera is not judged.
MIN_JUDGED_PX = 1000


def subject_ious(predicted: Sequence[CroppedMask], views: Sequence[CameraView]) -> Array:
    """``(C,)`` the IoU of each camera's silhouette with ``predicted`` (the body rendered at the
    last frame's pose); NaN for a camera without a silhouette to match or with too little of
    the body in view to judge."""
    out = np.full(len(views), np.nan)
    for c, (body, view) in enumerate(zip(predicted, views, strict=True)):
        if view.contour is None or view.mask is None:
            continue
        seen = view.seen(CroppedMask(body.bits, body.origin, view.mask.image_size))
        if seen.area >= MIN_JUDGED_PX:  # what others hide of the body is not judged
            out[c] = iou(seen, view.seen(view.mask))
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


def confirmed(flags: NDArray[np.bool_], ious_after: Array) -> NDArray[np.bool_]:
    """The cameras of ``flags`` that :func:`someone_else` names again from ``ious_after``,
    their IoUs against the body fitted without them."""
    return flags & someone_else(ious_after)


def without_cameras(
    views: Sequence[CameraView], keypoints: Array | None, flags: NDArray[np.bool_], ious: Array
) -> tuple[list[CameraView], Array | None]:
    """``views`` and ``keypoints`` ``(C, K, 3)`` with the cameras ``flags`` names sitting out:
    no contour (the note, which begins with :data:`NOT_THE_SUBJECT`, gives the IoUs) and no
    keypoint confidence. The caller's arrays are left as they are."""
    out = list(views)
    if not flags.any():
        return out, keypoints
    kp = None if keypoints is None else np.array(keypoints, dtype=np.float64)
    for c in np.flatnonzero(flags):
        best = float(np.max(ious[np.isfinite(ious) & (np.arange(ious.size) != c)]))
        note = (f"{NOT_THE_SUBJECT}: its silhouette overlaps the body at the last frame's pose "
                f"by IoU {ious[c]:.2f}, the best other camera's by {best:.2f}")  # fmt: skip
        out[c] = CameraView(views[c].mask, None, note, views[c].hidden)
        if kp is not None:
            kp[c, :, 2] = 0.0
    return out, kp
