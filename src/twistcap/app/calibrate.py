"""``twistcap calibration extrinsics``: cameras posed from a board seen by several of them at
once, or from a recording's person."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from twistcap.app.inputs import close_source, open_calibration, open_source
from twistcap.calibration.board import parse_board
from twistcap.calibration.board_poses import board_extrinsics
from twistcap.calibration.board_views import BoardViews, read_board_views
from twistcap.calibration.person import PersonCalibration, person_extrinsics
from twistcap.camera import CameraRig
from twistcap.config import ConfigError, load_config
from twistcap.keypoints.triangulate import triangulate
from twistcap.sources.base import source_keypoints


def person_calibration(config: Path, height_m: float,
                       frames: int | None = None) -> tuple[PersonCalibration, dict[str, float]]:  # fmt: skip
    """The cameras of ``config``'s recording posed from the keypoints of its first ``frames``
    frames (all by default; the configuration's detections cache is used when it has one), with
    the calibration's intrinsics and not its poses; and the triangulation check's median
    reprojection (px) with the recovered rig and, for comparison, with the file's."""
    if frames is not None and frames < 1:
        raise ConfigError(f"--frames must be at least 1, got {frames}")
    cfg = load_config(config)
    where = str(config)
    rig, _ = open_calibration(cfg, where)
    with tempfile.TemporaryDirectory() as tmp:
        source = open_source(cfg, rig, Path(tmp), where)
        try:
            if getattr(source, "keypoints", None) is None:
                raise ConfigError(f"{where}: [input] gives no keypoints (input kind 'segment', "
                                  "or OpenPose files in [input.cameras])")  # fmt: skip
            n = len(source) if frames is None else min(frames, len(source))
            kps = np.stack([source_keypoints(source, k, len(rig)) for k in range(n)])
            names = source.keypoint_set.names  # type: ignore[attr-defined]
        finally:
            close_source(source)
    result = person_extrinsics(rig, kps, names, height_m)  # its poses are not read
    check = {label: float(np.nanmedian(np.concatenate(
        [triangulate(r, kp).reprojection_px.ravel() for kp in kps])))
        for label, r in (("recovered", result.rig), ("file", rig))}  # fmt: skip
    return result, check


def board_calibration(rig: CameraRig, board_spec: str, views: Path, every_s: float = 1.0
                      ) -> tuple[CameraRig, dict[str, float], BoardViews]:  # fmt: skip
    """``rig``'s cameras posed from the board views in ``views`` (intrinsics kept, the world on
    the board of the first position); each camera's reprojection RMS (px) and the views read."""
    board = parse_board(board_spec)
    found = read_board_views(views, rig.names, board, every_s)
    for cam in rig:
        if found.sizes[cam.name] != (cam.width, cam.height):
            w, h = found.sizes[cam.name]
            raise ValueError(f"camera {cam.name!r}: its board views are {w}x{h}, its intrinsics "
                             f"are for {cam.width}x{cam.height}")  # fmt: skip
    posed, rms = board_extrinsics(rig, board, found.observations)
    return posed, rms, found
