"""The ``[run]`` section: what a run writes besides the tracking, and how it runs."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np

from twistcap.options import Checked, OptionError, option
from twistcap.run.summary import LOST_FRACTION, LOST_PX_PER_DIAGONAL


@dataclass(frozen=True)
class RunOptions(Checked):
    """What a run writes besides the tracking, and how it runs (the ``[run]`` section of a
    configuration)."""

    overlay_video: bool = option(
        True,
        doc="write overlays/overlay.mp4 (and, for videos, one MP4 per camera) of every frame; "
        "PNG overlays are written either way",
        why="the MP4s take most of the time after tracking and the disk space",
        resume_may_change=True,
    )
    overlay_every: int = option(
        25,
        doc="a PNG overlay every this many frames (and of the worst frame)",
        why="how many stills you want to look through",
        resume_may_change=True,
    )
    report: bool = option(
        True,
        doc="write report.html (the motion in 3-D, the overlays, the per-frame plots and the "
        "summary, one file for a browser); twistcap report RUN_DIR writes it later",
        why="batch runs on a cluster where nobody opens a browser",
        resume_may_change=True,
    )
    opensim: bool = option(
        False,
        doc="after tracking, OpenSim's scaling and inverse kinematics on virtual markers of the "
        "tracked body (files in opensim/; needs the extra twistcap[opensim])",
        why="the musculoskeletal analyses that follow in OpenSim",
        resume_may_change=True,
    )
    opensim_model: str = option(
        "",
        doc="the OpenSim model to scale ('': Pose2Sim's simplified full-body model, bundled)",
        why="your lab's own OpenSim model",
        resume_may_change=True,
        path="file",
    )
    opensim_markers: str = option(
        "",
        doc="its marker set, named as twistcap's virtual markers (docs/opensim.md; '': "
        "Pose2Sim's BlazePose marker set)",
        why="a model whose markers are not Pose2Sim's",
        resume_may_change=True,
        path="file",
    )
    subject_mass_kg: float = option(
        70.0,
        doc="the subject's mass, which the scaled OpenSim model gets",
        why="inverse dynamics in OpenSim needs the subject's mass",
        resume_may_change=True,
    )
    stop_when_lost: bool = option(
        False,
        doc="stop the run at the first frame that loses the person (mean match distance above "
        f"{100 * LOST_PX_PER_DIAGONAL:g} % of the image diagonal, or under "
        f"{LOST_FRACTION:g} of the first frame's matches)",
        why="batch runs where a lost track should fail fast rather than drift on",
    )

    def __post_init__(self) -> None:
        if self.overlay_every < 1:
            raise OptionError("overlay_every", f"must be at least 1, got {self.overlay_every}")
        if not (np.isfinite(self.subject_mass_kg) and self.subject_mass_kg > 0):
            raise OptionError("subject_mass_kg", f"must be positive, got {self.subject_mass_kg}")
        if self.opensim and importlib.util.find_spec("opensim") is None:
            raise OptionError(
                "opensim", "needs OpenSim's Python package: pip install 'twistcap[opensim]'"
            )
        super().__post_init__()
