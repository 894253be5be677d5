"""The ``[preparation]`` section: which fits run on a sequence's first frames before it is
tracked (see :func:`twistcap.prepare.prepare` for their order)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from twistcap.options import Checked, OptionError, option

KEYPOINT_FRAMES = 30  # the lengths fit to keypoints triangulates the first this many frames
AUTO_POSE_FRAMES = 10  # the first pose from keypoints: the first of these frames that fixes one


@dataclass(frozen=True)
class PrepareOptions(Checked):
    """The fits before tracking."""

    fit_lengths: Literal["auto", "keypoints", "silhouettes", "off"] = option(
        "auto",
        doc="fit the body's height and limb lengths to the person: 'keypoints' (triangulated "
        f"over the first {KEYPOINT_FRAMES} frames; fast), 'silhouettes' (every candidate size "
        "tracked over the first fit_frames frames; slower, needs no keypoints), 'off' (the body "
        "as given); "
        "'auto': keypoints when the input has them, else silhouettes",
        why="a person of other proportions than the body model; off for a body already fitted",
    )
    fit_girth: bool = option(
        True,
        doc="fit the girth of limbs and torso to the first fit_frames frames' silhouettes",
        why="off for a body already fitted, or a person tracked from keypoints alone",
    )
    refine_cameras: Literal["auto", "always", "never"] = option(
        "auto",
        doc="turn each camera about its centre to fit the first fit_frames frames (the "
        "silhouettes, and keypoints with both cues): 'always'; 'auto': before a lengths fit to "
        "the silhouettes, and else only when the measured contour offset (contour_offset_px = "
        "'auto') does not settle, i.e. the views disagree; 'never'",
        why="a calibration a fraction of a degree off (a camera knocked, a rig that sagged)",
    )
    contour_offset_px: float | Literal["auto"] = option(
        "auto",
        doc="how far the segmentation grows (+) or shrinks (-) the silhouettes, in pixels; the "
        "contours are moved back by it. 'auto': measured over the first fit_frames frames; 0: "
        "the contours as segmented",
        why="a background subtraction or segmenter that draws the person too wide or too thin",
    )
    fit_frames: int = option(
        5,
        doc="the first frames the silhouette fits and the camera refinement use (counted from "
        "the first frame tracked, also when fewer are tracked)",
        why="more frames steady the fits when the first frames are unusual; each costs time",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.fit_frames < 1:
            raise OptionError("fit_frames", f"must be at least 1, got {self.fit_frames}")


def frames_needed(options: PrepareOptions, has_keypoints: bool, auto_pose: bool) -> int:
    """How many of a sequence's first frames the preparation uses: the silhouette fits'
    ``fit_frames``, the keypoints' lengths fit's ``KEYPOINT_FRAMES`` and the first pose's
    ``AUTO_POSE_FRAMES``, where they apply. The fits use these frames even when fewer are
    tracked, so that a trial that a resume extends gives what one run would."""
    lengths = options.fit_lengths
    keypoint_lengths = lengths == "keypoints" or (lengths == "auto" and has_keypoints)
    return max(options.fit_frames, KEYPOINT_FRAMES if keypoint_lengths else 0,
               AUTO_POSE_FRAMES if auto_pose else 0)  # fmt: skip
