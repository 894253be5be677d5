"""Tracking: absolute twists over sequences (Section 3.5), the per-frame silhouette ICP loop,
frame-to-frame tracking and accuracy metrics."""

from twistcap.track.absolute import (
    AbsoluteTwists,
    RelativeMotion,
    absolute_twists,
    compose_absolute,
    pose_from_absolute,
    relative_motion,
)
from twistcap.track.icp import FrameFit, IcpOptions, SilhouetteFitter
from twistcap.track.sequence import SequenceResult, TrackingLost, track_sequence

__all__ = [
    "AbsoluteTwists",
    "FrameFit",
    "IcpOptions",
    "RelativeMotion",
    "SequenceResult",
    "SilhouetteFitter",
    "TrackingLost",
    "absolute_twists",
    "compose_absolute",
    "pose_from_absolute",
    "relative_motion",
    "track_sequence",
]
