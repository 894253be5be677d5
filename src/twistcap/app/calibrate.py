"""``twistcap calibration extrinsics``: cameras posed from a board seen by several of them at
once, or from a recording's person."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from twistcap.app.inputs import close_source, open_calibration, open_source
from twistcap.calibration.board import Board, parse_board
from twistcap.calibration.board_poses import board_extrinsics
from twistcap.calibration.board_views import BoardViews, read_board_views
from twistcap.calibration.person import PersonCalibration, leave_out_crowded, person_extrinsics
from twistcap.camera import CameraRig
from twistcap.config import ConfigError, load_config
from twistcap.keypoints.triangulate import triangulate
from twistcap.sources.base import source_keypoints


def recording_keypoints(config: Path, frames: int | None = None
                        ) -> tuple[CameraRig, np.ndarray, tuple[str, ...], np.ndarray | None]:  # fmt: skip
    """The rig of ``config``'s calibration (as its run reads it), the 2D keypoints ``(F, C, K,
    3)`` of its first ``frames`` frames (all by default; its detections cache is used when it
    has one), their names, and ``(F, C)`` how many people each view's detector listed (``None``
    when it does not say: MediaPipe sees one person)."""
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
            count = getattr(source, "people", None)
            people = [count(k) for k in range(n)] if count is not None else []
        finally:
            close_source(source)
    crowd = np.stack(people) if people and all(p is not None for p in people) else None
    return rig, kps, names, crowd


def triangulation_px(rig: CameraRig, kps: np.ndarray) -> dict[str, float]:
    """Per camera, the median distance (px) between its keypoints ``(F, C, K, 3)`` and the
    projections of the points triangulated from every camera; ``"all"`` over every camera."""
    err = np.stack([triangulate(rig, kp).reprojection_px for kp in kps], axis=1)  # (C, F, K)
    out = {cam: float(np.nanmedian(e)) for cam, e in zip(rig.names, err, strict=True)}
    return {**out, "all": float(np.nanmedian(err))}


def person_calibration(config: Path, height_m: float, frames: int | None = None
                       ) -> tuple[PersonCalibration, dict[str, float], dict[str, list[int]]]:  # fmt: skip
    """The cameras of ``config``'s recording posed from the keypoints of its first ``frames``
    frames, with the calibration's intrinsics and not its poses; the triangulation check's
    median reprojection (px) with the recovered rig and, for comparison, with the file's; and
    per camera the frames left out because its detector saw two or more people."""
    rig, kps, names, people = recording_keypoints(config, frames)
    crowded: dict[str, list[int]] = {}
    if people is not None:
        kps, crowded = leave_out_crowded(kps, people, rig.names)
    result = person_extrinsics(rig, kps, names, height_m)  # its poses are not read
    check = {label: triangulation_px(r, kps)["all"]
             for label, r in (("recovered", result.rig), ("file", rig))}  # fmt: skip
    return result, check, crowded


def recording_check(rig: CameraRig, config: Path, frames: int | None = None) -> dict[str, float]:
    """:func:`triangulation_px` of ``config``'s recording with ``rig`` instead of its own
    calibration (the cameras matched by name)."""
    own, kps, _, _ = recording_keypoints(config, frames)
    missing = sorted(set(own.names) - set(rig.names))
    if missing:
        raise ValueError(f"{config}: its cameras {missing} are not in the calibration checked "
                         f"(its cameras: {list(rig.names)})")  # fmt: skip
    return triangulation_px(CameraRig(tuple(rig[n] for n in own.names)), kps)


def board_check(rig: CameraRig, board_spec: str, views: Path,
                every_s: float = 1.0) -> dict[str, float]:  # fmt: skip
    """Per camera, the RMS distance (px) between the board corners it found in ``views`` and
    the projections of those corners triangulated from every camera that found them."""
    board = parse_board(board_spec)
    found = _board_views(rig, board, views, every_s)
    C, n = len(rig), board.n_corners
    squares: dict[str, list[np.ndarray]] = {c: [] for c in rig.names}
    for k in range(len(found.positions)):
        kp = np.zeros((C, n, 3))
        for c, cam in enumerate(rig.names):
            if (cam, k) in found.observations:
                px, ids = found.observations[(cam, k)]
                kp[c, ids] = np.c_[px, np.ones(len(ids))]
        err = triangulate(rig, kp, outlier_px=None).reprojection_px
        for c, cam in enumerate(rig.names):
            squares[cam].append(err[c][np.isfinite(err[c])] ** 2)
    return {cam: float(np.sqrt(np.concatenate(v).mean())) if np.concatenate(v).size else
            float("nan") for cam, v in squares.items()}  # fmt: skip


def board_calibration(rig: CameraRig, board_spec: str, views: Path, every_s: float = 1.0
                      ) -> tuple[CameraRig, dict[str, float], BoardViews]:  # fmt: skip
    """``rig``'s cameras posed from the board views in ``views`` (intrinsics kept, the world on
    the board of the first position); each camera's reprojection RMS (px) and the views read."""
    board = parse_board(board_spec)
    found = _board_views(rig, board, views, every_s)
    posed, rms = board_extrinsics(rig, board, found.observations)
    return posed, rms, found


def _board_views(rig: CameraRig, board: Board, views: Path, every_s: float) -> BoardViews:
    """The board's views, for cameras whose images are the size their intrinsics are for."""
    found = read_board_views(views, rig.names, board, every_s)
    for cam in rig:
        if found.sizes[cam.name] != (cam.width, cam.height):
            w, h = found.sizes[cam.name]
            raise ValueError(f"camera {cam.name!r}: its board views are {w}x{h}, its intrinsics "
                             f"are for {cam.width}x{cam.height}")  # fmt: skip
    return found
