"""The fits of the preparation, one function each: every step takes the state so far and
returns the new state with what it found (a plain dict, as ``prepared.json`` records it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import CameraRig
from twistcap.prepare.options import AUTO_POSE_FRAMES, KEYPOINT_FRAMES
from twistcap.sources.base import FrameSource
from twistcap.track.contour_offset import ContourOffsetFit, fit_contour_offset_to_source
from twistcap.track.icp import IcpOptions

Say = Callable[[str], None]


class PreparationError(ValueError):
    """A fit before tracking that could not be made; the message names the step."""


@dataclass(frozen=True)
class State:
    """What the preparation has so far: the ball-joint body, the cameras, the first frame's
    pose, and the tracking options with the contour offset."""

    body: BodyModel
    rig: CameraRig
    start: Pose
    icp: IcpOptions


Triangulated = Callable[[int], np.ndarray]  # frame k -> its keypoints triangulated, (K, 3)


def keypoints_of(source: FrameSource, rig: CameraRig) -> Triangulated:
    """Frame ``k``'s keypoints triangulated in ``rig``, each frame once."""
    from twistcap.keypoints.triangulate import triangulate

    cache: dict[int, np.ndarray] = {}

    def triangulated(k: int) -> np.ndarray:
        if k not in cache:
            cache[k] = triangulate(rig, source.keypoints(k)).points  # type: ignore[attr-defined]
        return cache[k]

    return triangulated


def lengths_from_keypoints(
    body: BodyModel, triangulated: Triangulated, source: FrameSource, say: Say
) -> tuple[BodyModel, dict[str, Any]]:
    """``body`` scaled to the keypoints triangulated over the first frames (``triangulated``:
    :func:`keypoints_of` the source)."""
    from twistcap.keypoints.initialise import InitialisationError, fit_subject

    n = min(KEYPOINT_FRAMES, len(source))
    say(f"fitting the height and limb lengths to the keypoints of the first {n} frame(s)")
    try:
        kset = source.keypoint_set  # type: ignore[attr-defined]
        sf = fit_subject(body, kset, np.stack([triangulated(k) for k in range(n)]))
    except InitialisationError as e:
        raise PreparationError(f"fit_lengths = 'keypoints': {e}") from None
    record = {"from": "keypoints", "overall": sf.overall, "limbs": sf.limbs,
              "height_m": sf.model.height, "measured_m": sf.measured_m,
              "frames_used": sf.frames_used, "notes": sf.notes}  # fmt: skip
    return sf.model, record


def pose_from_keypoints(
    body: BodyModel, triangulated: Triangulated, source: FrameSource
) -> tuple[Pose, dict[str, Any]]:
    """The first pose the triangulated keypoints fix, from the first of the first frames that
    fixes one."""
    from twistcap.keypoints.initialise import InitialisationError, initial_pose

    kset = source.keypoint_set  # type: ignore[attr-defined]
    errors = []
    for k in range(min(AUTO_POSE_FRAMES, len(source))):
        try:
            return initial_pose(body, kset, triangulated(k)), {"from": "keypoints", "frame": k}
        except InitialisationError as e:
            errors.append(f"frame {k}: {e}")
    raise PreparationError("initial pose 'auto': cannot find the first pose; " + "; ".join(errors))


def _track_fit(key: str, fit: Callable[..., Any], state: State, rig: CameraRig,
               source: FrameSource, n_frames: int) -> Any:  # fmt: skip
    """``fit(body, rig, source, start, icp, n_frames)`` (a fit of :mod:`twistcap.track`) with the
    state's body, first pose and tracking options; its ``ValueError`` as a
    :class:`PreparationError` naming the option ``key``."""
    try:
        return fit(state.body, rig, source, state.start, state.icp, n_frames)
    except ValueError as e:
        raise PreparationError(f"{key}: {e}") from None


def refined_cameras(
    state: State, file_rig: CameraRig, source: FrameSource, n_frames: int, because: str, say: Say
) -> tuple[CameraRig, dict[str, Any]]:
    """The calibration's cameras ``file_rig`` turned to fit the first ``n_frames`` frames, tracked
    with the state's body (see :mod:`twistcap.track.rig_fit`)."""
    from twistcap.track.rig_fit import refine_camera_rotations

    say(f"refining the cameras' orientations over the first {n_frames} frame(s) ({because})")
    rf = _track_fit("refine_cameras", refine_camera_rotations, state, file_rig, source, n_frames)
    turns = {cam.name: round(float(x), 4) for cam, x in zip(file_rig, rf.turns_deg, strict=True)}
    return rf.rig, {"because": because, "turns_deg": turns, "frames": rf.frames,
                    "rounds": len(rf.round_max_deg),
                    "round_max_deg": [round(x, 4) for x in rf.round_max_deg]}  # fmt: skip


def contour_offset(state: State, source: FrameSource, n_frames: int, say: Say) -> ContourOffsetFit:
    """The segmentation's offset measured over the first ``n_frames`` frames with the state's
    body, cameras and first pose, from the state's offset."""
    say(f"measuring the contour offset over the first {n_frames} frame(s)")
    return _track_fit("contour_offset_px", fit_contour_offset_to_source, state, state.rig, source,
                      n_frames)  # fmt: skip


def views_disagree(fit: ContourOffsetFit) -> bool:
    """The offset fit had matches and did not settle: no offset explains every view."""
    return bool(fit.matches) and not fit.settled


def lengths_from_silhouettes(
    state: State, source: FrameSource, n_frames: int, say: Say, grow_px: float | None = None
) -> tuple[State, dict[str, Any]]:
    """The state's body with the overall scale and limb factor that fit the first ``n_frames``
    frames' silhouettes best (each candidate tracked from the first pose), scored at the
    segmentation's grow ``grow_px`` (``None``: measured on the head)."""
    from twistcap.track.subject import fit_lengths_to_source

    say(f"fitting the height and limb length to the first {n_frames} frame(s)' silhouettes")
    fit = partial(fit_lengths_to_source, grow_px=grow_px)
    lf = _track_fit("fit_lengths = 'silhouettes'", fit, state, state.rig, source, n_frames)
    record = {"from": "silhouettes", "overall": lf.overall, "limbs": lf.limbs,
              "height_m": lf.model.height, "at_grid_end": lf.at_grid_end,
              "scored_at": {"girth": lf.girth, "grow_px": round(lf.grow_px, 4)},
              "iou": [[o, f, v] for (o, f), v in lf.scores.items()]}  # fmt: skip
    return replace(state, body=lf.model), record


def girth_from_silhouettes(
    state: State, source: FrameSource, n_frames: int, say: Say, grow_px: float | None = None
) -> tuple[State, dict[str, Any]]:
    """The state's body with the girth that fits the first ``n_frames`` frames' silhouettes,
    scored at the segmentation's grow ``grow_px`` (``None``: measured on the head)."""
    from twistcap.track.subject import fit_girth_to_source

    say(f"fitting the girth to the first {n_frames} frame(s)' silhouettes")
    fit = partial(fit_girth_to_source, grow_px=grow_px)
    gf = _track_fit("fit_girth", fit, state, state.rig, source, n_frames)
    record = {"girth": gf.girth, "at_grid_end": gf.at_grid_end, "iou": gf.scores}
    return replace(state, body=gf.model), record
