"""One tracked frame as a run folder stores it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.body.pose import Pose

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FrameRecord:
    """One tracked frame as the run folder stores it.

    ``correspondences`` and ``iou`` are ``(C,)`` per camera (IoU NaN for a camera that sat the
    frame out); ``joint_error_mm`` and ``rotation_error_deg`` are ``(J,)`` (export joints) or
    ``None`` without ground truth."""

    frame: int
    pose: Pose
    joints_world: Array  # (J, 3)
    rounds: int
    iterations: int
    residual_px: float
    condition: float
    seconds: float
    correspondences: NDArray[np.int64]
    iou: Array
    joint_error_mm: Array | None = None
    rotation_error_deg: Array | None = None
    keypoint_px: Array | None = None  # (C,) keypoint reprojection error per camera, or None
    keypoint_swapped: NDArray[np.bool_] | None = None  # (C,) detections used left/right swapped
    # (C,) per camera, the median reprojection error of the keypoints triangulated from this
    # frame's detections alone, over all its detections with a point (also the views the
    # triangulation left out): a check of the calibration that does not involve the model
    triangulation_px: Array | None = None
    index: int = -1  # position in the run's input (``frame`` is the input's own frame number)
    notes: str = ""  # JSON: camera -> why it sat the frame out ("fit": why the fit failed)
    angle_sigma: Array | None = None  # (A,) 1-sigma of the anatomical angles (degrees, metres)
    angle_error: Array | None = None  # (A,) estimated minus true angles, with ground truth
    # the limb check (twistcap.track.limb_check): (L,) share of each limb outside the
    # silhouettes, (C,) share of each camera's silhouette the model leaves uncovered, and the
    # limbs declared lost (space-separated)
    limb_outside: Array | None = None
    unexplained: Array | None = None
    lost_limbs: str = ""
    # (C,) the IoU of each camera's silhouette with the body at the last frame's pose, the
    # test of whether the view sees the subject (twistcap.track.subject_views); NaN: not judged
    subject_iou: Array | None = None

    def __post_init__(self) -> None:
        if self.index < 0:
            object.__setattr__(self, "index", self.frame)


def or_nan(x: Array | None, n: int) -> Array:
    return np.full(n, np.nan) if x is None else x


def shares(x: Array | None, n: int) -> list[str]:
    return ["" if not np.isfinite(v) else f"{v:.4f}" for v in or_nan(x, n)]
