"""``twistcap calibration extrinsics --person``: a recording's cameras posed from its person."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from twistcap.app.inputs import close_source, open_calibration, open_source
from twistcap.calibration.person import PersonCalibration, person_extrinsics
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
