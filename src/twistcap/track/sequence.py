"""Tracking a sequence frame to frame (Section 3.5): each frame starts from the previous pose,
optionally moved on by constant-velocity prediction, and is fitted by the silhouette ICP loop.

Prediction is off by default: with the per-frame fit as it is now (a fixed budget of matching
rounds, not always converged), extrapolating fitted poses amplifies their errors; on the
generated fast-arm-rotation motion it diverged after 35 frames, while tracking from the previous
pose stayed within a few millimetres (measured 2026-12-15). Measured again the same day with the
tangent-plane matches, on the 90-frame demo (ball joints, clean): the rounds per frame fall
(3.3 / 4.1 against 5.1 / 6.8 on the walk / the arms), but tracking is lost at frame 20 of the
walk and frame 41 of the arms (MPJPE up to then 13.3 / 6.8 mm, against 1.8 / 1.4 mm over all 90
frames without prediction). Measured again on 2026-12-21, after the predicted rotations were
projected back onto rotations (``tools/prediction_check.py``): the walk is still lost at frame 20,
the arms at frame 89 (a joint over 100 mm from frame 82 on). With the normal check of the
matches (the default since that day) neither is lost, and the arms improve (0.84 against 1.4 mm),
but the walk has 2 frames with a joint over 100 mm (5.1 against 1.6 mm).

A frame whose fit has lost the person (mean match distance above ``lost_px``, or far fewer
correspondences than the first frame) stops the run with :class:`TrackingLost`; the frames before
it are kept."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from twistcap import lie
from twistcap.body.pose import Pose
from twistcap.silhouette.correspondences import ContourIndex
from twistcap.track.icp import FrameFit, SilhouetteFitter


def predict_constant_velocity(previous: Pose, current: Pose) -> Pose:
    """The next pose if the motion from ``previous`` to ``current`` repeats: the root's and each
    joint's rotation increment applied once more (in the same frames as the pose parameters),
    angles extrapolated linearly. The rotations are projected back onto rotations: the
    extrapolation doubles each matrix's rounding error, and over a tracked sequence (each
    frame's fit starting from its prediction) the error would grow by about 2.4 times a frame."""
    root = (current.root @ lie.se3_inverse(previous.root)) @ current.root
    root[:3, :3] = lie.so3_project(root[:3, :3])
    dR = current.rotations @ np.swapaxes(previous.rotations, 1, 2)
    rot = lie.so3_project(dR @ current.rotations)
    ang = 2.0 * current.angles - previous.angles
    return Pose(root, rot, ang)


class TrackingLost(RuntimeError):
    """The fit of a frame no longer matches the silhouettes; ``frame`` is its index and
    ``result`` holds the frames fitted before it."""

    def __init__(self, frame: int, why: str, result: SequenceResult | None = None) -> None:
        super().__init__(f"tracking lost at frame {frame}: {why}")
        self.frame = frame
        self.result = result


@dataclass
class SequenceResult:
    """Per-frame fits (``fits[k].pose`` is frame k's pose)."""

    fits: list[FrameFit] = field(default_factory=list)

    @property
    def poses(self) -> list[Pose]:
        return [f.pose for f in self.fits]


def lost_reason(
    fit: FrameFit, reference_count: int, lost_px: float = 10.0, lost_fraction: float = 0.25
) -> str | None:
    """Why ``fit`` has lost the person, or ``None``: its mean match distance is above
    ``lost_px``, or it has fewer than ``lost_fraction`` of ``reference_count`` correspondences
    (those of the first frame)."""
    if not fit.residual_px <= lost_px:
        return f"mean match distance {fit.residual_px:.1f} px > {lost_px} px"
    count = int(fit.correspondences.sum())
    if count < lost_fraction * reference_count:
        return f"{count} correspondences, the first frame had {reference_count}"
    return None


def track_sequence(
    fitter: SilhouetteFitter,
    contours: Iterable[Sequence[ContourIndex]],
    initial: Pose,
    predict: bool = False,
    on_frame: Callable[[int, FrameFit], None] | None = None,
    lost_px: float = 10.0,
    lost_fraction: float = 0.25,
) -> SequenceResult:
    """Track every frame of ``contours`` (one list of per-camera contours per frame) from the
    first frame's pose ``initial``. ``on_frame(k, fit)`` is called as each frame is done (to write
    results as they come, or show progress). Raises :class:`TrackingLost` (see the module
    docstring); ``on_frame`` has seen every frame before it."""
    out = SequenceResult()
    previous: Pose | None = None
    start = initial
    first_count = None
    for k, frame in enumerate(contours):
        fit = fitter.fit(frame, start)
        if first_count is None:
            first_count = int(fit.correspondences.sum())
        why = lost_reason(fit, first_count, lost_px, lost_fraction)
        if why is not None:
            raise TrackingLost(k, why, out)
        out.fits.append(fit)
        if on_frame is not None:
            on_frame(k, fit)
        start = (
            fit.pose
            if (previous is None or not predict)
            else predict_constant_velocity(previous, fit.pose)
        )
        previous = fit.pose
    return out
