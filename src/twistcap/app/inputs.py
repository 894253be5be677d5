"""A ``twistcap track`` configuration's inputs opened: the calibration (checked against the
inputs' cameras and the videos' image sizes), the frame source of its input kind (with OpenPose
keypoints when given), the body model, the first pose and the ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from twistcap.body.model import BodyModel
from twistcap.camera import CameraRig
from twistcap.config import ConfigError, TrackConfig
from twistcap.prepare import StartPose
from twistcap.sources.base import FrameSource
from twistcap.sources.truth import GroundTruth


def open_calibration(cfg: TrackConfig, where: str) -> tuple[CameraRig, list[str]]:
    """The calibration's cameras, in its order, and the findings of its check against the
    videos (image sizes a few pixels off are taken from the videos, K kept)."""
    from twistcap.calibration import load_calibration

    rig = load_calibration(cfg.calibration.file)
    unknown = sorted(set(cfg.input.cameras) - set(rig.names))
    if unknown:
        raise ConfigError(f"{where}: [input.cameras] {unknown} are not in the calibration "
                          f"{cfg.calibration.file} (its cameras: {list(rig.names)})")  # fmt: skip
    missing = [c for c in rig.names if c not in cfg.input.cameras]
    if missing:
        raise ConfigError(f"{where}: [input.cameras] has no table for the calibration's "
                          f"camera(s) {missing}")  # fmt: skip
    if cfg.input.kind == "masks":
        return rig, []
    from twistcap.calibration.check import check_rig, fit_to_video_sizes

    sizes = {c: s for c in rig.names if (s := _video_size(cfg.input.cameras[c].video))}
    findings = [str(f) for f in check_rig(rig, sizes)]
    return fit_to_video_sizes(rig, sizes), findings


def _video_size(video: str) -> tuple[int, int] | None:
    import cv2

    cap = cv2.VideoCapture(video)
    ok, frame = cap.read()
    cap.release()
    return (frame.shape[1], frame.shape[0]) if ok else None


def source_end(cfg: TrackConfig, at_least: int = 1) -> int | None:
    """The input frame after the last a source opened with ``at_least`` frames holds (``None``:
    to the recording's end)."""
    inp = cfg.input
    return max(inp.end, inp.first + at_least * inp.stride) if inp.end else None


def open_source(
    cfg: TrackConfig, rig: CameraRig, out: Path, where: str, at_least: int = 1,
    others: Any = None,
) -> FrameSource:  # fmt: skip
    """The frame source the ``[input]`` section describes, for the cameras of ``rig``, with at
    least ``at_least`` frames from the first where the recording has them (past ``end``: the
    preparation's frames); ``others``: the other people's regions for input kind 'segment'
    (:class:`twistcap.keypoints.others.OtherPeople`)."""
    inp = cfg.input
    end = source_end(cfg, at_least)
    cams = {c: inp.cameras[c] for c in rig.names}
    source: Any
    try:
        if inp.kind == "masks":
            from twistcap.sources.files import MaskFolderSource

            source = MaskFolderSource(rig, {c: v.masks for c, v in cams.items()}, inp.first,
                                      end, inp.stride, inp.lengths)  # fmt: skip
        elif inp.kind == "video":
            from twistcap.sources.files import VideoSource

            source = VideoSource(rig, {c: v.video for c, v in cams.items()},
                                 {c: v.background for c, v in cams.items()}, inp.first, end,
                                 inp.stride, inp.lengths, inp.threshold)  # fmt: skip
        else:
            from twistcap.sources.segmented import SegmentedVideoSource

            source = SegmentedVideoSource(rig, {c: v.video for c, v in cams.items()},
                                          inp.cache or out / "detections", inp.first, end,
                                          inp.stride, inp.lengths, others)  # fmt: skip
    except ValueError as e:  # no files, different counts, a bad size: say which config
        raise ConfigError(f"{where}: [input]: {e}") from None
    if any(v.keypoints for v in cams.values()):
        from twistcap.keypoints.openpose import OpenPoseFolders
        from twistcap.sources.base import WithKeypoints

        patterns = {c: v.keypoints for c, v in cams.items()}
        source = WithKeypoints(source, OpenPoseFolders(rig, patterns, source.frames))
    return source


def close_source(source: Any) -> None:
    """Close a source's videos and detectors, if it has any."""
    close = getattr(getattr(source, "source", source), "close", None)
    if close is not None:
        close()


def open_body(cfg: TrackConfig) -> BodyModel:
    """The body model to prepare and track (ball joints)."""
    from twistcap.body import load_default_human, load_model

    return load_model(cfg.model.file) if cfg.model.file else load_default_human("decimated")


def start_pose(cfg: TrackConfig, body: BodyModel) -> StartPose:
    """The first pose as the preparation takes it: a pose, or "auto"."""
    from twistcap.body.pose_file import load_pose_json
    from twistcap.body.poses import t_pose

    pose = cfg.initial_pose.pose
    if pose == "auto":
        return "auto"
    if pose == "rest":
        return body.rest_pose()
    if pose == "t":
        return t_pose(body)
    return load_pose_json(pose, body)


def ground_truth(cfg: TrackConfig, body: BodyModel, source: FrameSource) -> GroundTruth | None:
    """The ``[truth]`` joint centres of the source's frames, or ``None``."""
    from twistcap.sources.truth import read_joints_csv

    if not cfg.truth.joints:
        return None
    frames = list(getattr(source, "frames", range(len(source))))
    return read_joints_csv(cfg.truth.joints, body.skeleton.names, frames)
