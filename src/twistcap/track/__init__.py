"""Tracking over sequences: absolute twists (Section 3.5); the ICP loop arrives with the tracker."""

from twistcap.track.absolute import (
    AbsoluteTwists,
    RelativeMotion,
    absolute_twists,
    compose_absolute,
    pose_from_absolute,
    relative_motion,
)

__all__ = [
    "AbsoluteTwists",
    "RelativeMotion",
    "absolute_twists",
    "compose_absolute",
    "pose_from_absolute",
    "relative_motion",
]
