"""The preparation: the fits on a sequence's first frames before it is tracked, in one order.

1. From keypoints (when asked and the input has them): the body's height and limb lengths
   (``fit_lengths = "keypoints"``) and the first pose (``initial pose "auto"``), triangulated
   through the calibration's cameras.
2. The cameras refined first (``refine_cameras = "always"``, or ``"auto"`` before a lengths fit
   to the silhouettes, which would take a small disagreement of the views for a body of other
   proportions), then step 1 again through the refined cameras.
3. The contour offset (``contour_offset_px = "auto"``) with that body. When it does not settle,
   the views disagree: under ``refine_cameras = "auto"`` the cameras are refined now, step 1 is
   made again and the offset measured again.
4. The body from the silhouettes, tracked with the offset: the lengths
   (``fit_lengths = "silhouettes"``), then the girth (``fit_girth``).
5. The offset measured again for the new body.

Every fit tracks with the run's tracking options (the same cues); the body fits always fit the
ball-joint body, whichever model then tracks. What was done is recorded in one schema (see
:class:`Prepared`) and, with a folder, saved there: a resumed run reads it back instead of
fitting again.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import CameraRig
from twistcap.prepare.options import PrepareOptions
from twistcap.prepare.steps import (
    PreparationError,
    Say,
    State,
    contour_offset,
    girth_from_silhouettes,
    keypoints_of,
    lengths_from_keypoints,
    lengths_from_silhouettes,
    pose_from_keypoints,
    refined_cameras,
    views_disagree,
)
from twistcap.prepare.store import Prepared, is_prepared, load_prepared, save_prepared
from twistcap.sources.base import FrameSource
from twistcap.track.icp import IcpOptions

StartPose = Pose | Literal["auto"]


def _silent(message: str) -> None:
    pass


def lengths_by(options: PrepareOptions, source: FrameSource) -> str:
    """What the body's lengths are fitted to: 'keypoints', 'silhouettes' or 'off'."""
    has_keypoints = getattr(source, "keypoint_set", None) is not None
    if options.fit_lengths == "auto":
        return "keypoints" if has_keypoints else "silhouettes"
    if options.fit_lengths == "keypoints" and not has_keypoints:
        raise PreparationError("fit_lengths = 'keypoints' needs an input with keypoints")
    return options.fit_lengths


def prepare(
    body: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    start: StartPose,
    options: PrepareOptions,
    icp: IcpOptions,
    folder: Path | None = None,
    say: Say = _silent,
) -> Prepared:
    """Fit what ``options`` asks for on the first frames of ``source`` (see the module
    docstring), starting from ``body`` (ball joints), the calibration's cameras ``rig`` and the
    first pose ``start`` (or "auto": from the keypoints); ``icp`` is how the run tracks. With
    ``folder``, a preparation saved there is read back instead, and a new one is saved there
    and read back (so that a resumed run tracks with exactly what a new one does)."""
    if folder is not None and is_prepared(folder):
        return load_prepared(folder)
    t0 = time.perf_counter()
    run = _Preparation(body, rig, source, start, options, say)
    state, record = run.from_keypoints(rig, replace(icp, contour_offset_px=0.0))
    refine = options.refine_cameras
    if refine == "always" or (refine == "auto" and run.lengths == "silhouettes"):
        because = "asked" if refine == "always" else "before the lengths fit to the silhouettes"
        state, record = run.refined(state, record, because)
    state, record, fit = run.offset(state, record)
    if fit is not None and views_disagree(fit) and refine == "auto" and not record["cameras"]:
        state, record = run.refined(state, record, "the views disagree", fit.summary())
        state, record, fit = run.offset(state, record)
    state, record = run.body_fits(state, record)
    if fit is not None and state.body is not run.keypoint_body:  # the body changed
        before = record["contour_offset"]
        state, record, fit = run.offset(state, record)
        record["contour_offset"]["before_body_fits"] = before
    if fit is not None and not fit.settled:
        hint = "" if record["cameras"] else "refine_cameras = 'always' may help"
        say("warning: " + fit.message(hint))
    record["seconds"] = round(time.perf_counter() - t0, 2)
    prepared = Prepared(state.body, state.rig, state.start, state.icp.contour_offset_px, record)
    if folder is None:
        return prepared
    save_prepared(folder, prepared)
    return load_prepared(folder)


class _Preparation:
    """The steps of one preparation (see :func:`prepare`)."""

    def __init__(self, body: BodyModel, rig: CameraRig, source: FrameSource, start: StartPose,
                 options: PrepareOptions, say: Say) -> None:  # fmt: skip
        self.body, self.file_rig, self.source, self.start = body, rig, source, start
        self.options, self.say = options, say
        self.lengths = lengths_by(options, source)
        self.keypoint_body = body  # the body after step 1 (the body fits start from it)

    def from_keypoints(self, rig: CameraRig, icp: IcpOptions) -> tuple[State, dict[str, Any]]:
        """Step 1 through ``rig``: the lengths from keypoints and the first pose."""
        body, lengths = self.body, None
        triangulated = keypoints_of(self.source, rig)  # each frame once, for both fits
        if self.lengths == "keypoints":
            body, lengths = lengths_from_keypoints(self.body, triangulated, self.source, self.say)
        if isinstance(self.start, Pose):
            start, how = self.start, {"from": "given"}
        else:
            start, how = pose_from_keypoints(body, triangulated, self.source)
        self.keypoint_body = body
        record = {"lengths": lengths, "girth": None, "cameras": None, "initial_pose": how,
                  "contour_offset": {"offset_px": 0.0}}  # fmt: skip
        return State(body, rig, start, icp), record

    def refined(
        self, state: State, record: dict[str, Any], because: str, offset: Any = None
    ) -> tuple[State, dict[str, Any]]:
        """The cameras refined, then step 1 again through them."""
        n = self.options.fit_frames
        rig, cameras = refined_cameras(state, self.file_rig, self.source, n, because, self.say)
        if offset is not None:
            cameras["contour_offset"] = offset
        state, record = self.from_keypoints(rig, state.icp)
        if record["lengths"] is not None:
            record["lengths"]["through"] = "refined cameras"
        return state, {**record, "cameras": cameras}

    def offset(self, state: State, record: dict[str, Any]) -> tuple[State, dict[str, Any], Any]:
        """The contour offset as asked: measured ("auto"; the fit is returned) or given."""
        asked = self.options.contour_offset_px
        if state.icp.cues == "keypoints":  # no contour is matched
            entry = {"offset_px": 0.0, "skipped": "cues = 'keypoints': no contour is matched"}
            return replace(state, icp=replace(state.icp, contour_offset_px=0.0)), \
                {**record, "contour_offset": entry}, None  # fmt: skip
        if asked != "auto":
            given = float(asked)
            return replace(state, icp=replace(state.icp, contour_offset_px=given)), \
                {**record, "contour_offset": {"offset_px": given, "given": True}}, None  # fmt: skip
        fit = contour_offset(state, self.source, self.options.fit_frames, self.say)
        if fit.settled:
            self.say(fit.message())
        icp = replace(state.icp, contour_offset_px=fit.offset_px)
        return replace(state, icp=icp), {**record, "contour_offset": fit.summary()}, fit

    def body_fits(self, state: State, record: dict[str, Any]) -> tuple[State, dict[str, Any]]:
        """Step 4: the lengths and the girth from the silhouettes, as asked, scored at the
        segmentation's grow: the given contour offset, or, measured ("auto"), the head's."""
        n = self.options.fit_frames
        asked = self.options.contour_offset_px
        grow = None if asked == "auto" else float(asked)
        if self.lengths == "silhouettes":
            state, lengths = lengths_from_silhouettes(state, self.source, n, self.say, grow)
            if record["cameras"]:
                lengths["through"] = "refined cameras"
            record = {**record, "lengths": lengths}
        if self.options.fit_girth:
            state, girth = girth_from_silhouettes(state, self.source, n, self.say, grow)
            record = {**record, "girth": girth}
        return state, record


__all__ = ["PreparationError", "Prepared", "StartPose", "lengths_by", "prepare"]
