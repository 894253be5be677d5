"""A camera's intrinsics from images (or a video) of a board (:mod:`twistcap.calibration.board`)
with OpenCV's ``calibrateCamera``, the camera model the calibration formats carry (fx, fy, cx,
cy; k1, k2, p1, p2, k3).

Views left out, each with its reason: no board found; a ChArUco board seen in part (under half
its corners); a checkerboard blurred (its edges wider than :data:`BLUR_MAX_PX` on average, by
OpenCV's ``estimateChessboardSharpness``; not measured for ChArUco boards); and, found from a
first calibration and then calibrated without, the board nearly parallel to the image plane
(tilted less than :data:`MIN_TILT_DEG`, which leaves the focal length undetermined) or a view
whose error is an outlier (:data:`OUTLIER_FACTOR` times the median view's and over
:data:`OUTLIER_MIN_PX`). k3 is fixed at 0 below :data:`K3_MIN_VIEWS` views: with few views it
fits noise.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.calibration.board import Board, detect
from twistcap.camera import Camera, CameraRig

Array = NDArray[np.float64]
Image = NDArray[np.uint8]

MIN_VIEWS = 3
K3_MIN_VIEWS = 15
MIN_TILT_DEG = 10.0
BLUR_MAX_PX = 10.0  # a checkerboard whose edges are wider than this, on average, is blurred
PART_FRACTION = 0.5  # of a ChArUco board's corners
OUTLIER_FACTOR = 3.0  # a view whose RMS error is this many times the median view's ...
OUTLIER_MIN_PX = 1.0  # ... and above this is an outlier (a board that moved, a wrong corner)
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


@dataclass
class View:
    name: str
    pixels: Array  # (n, 2)
    ids: NDArray[np.int64]  # (n,) into Board.corners_board()
    edge_px: float  # the mean width of the board's edges (NaN: not measured)


@dataclass
class Intrinsics:
    """The result: ``K`` (3, 3), ``dist`` (5,), ``image_size`` (width, height), the RMS
    reprojection error and each used view's, and every view left out with why."""

    K: Array
    dist: Array
    image_size: tuple[int, int]
    rms_px: float
    view_rms_px: dict[str, float]
    rejected: dict[str, str] = field(default_factory=dict)
    k3_fixed: bool = True
    reprojected: dict[str, Array] = field(default_factory=dict)  # view -> (n, 2) pixels
    detected: dict[str, Array] = field(default_factory=dict)  # view -> (n, 2) corners found


def frames(inputs: Sequence[str | Path], every_s: float) -> Iterator[tuple[str, Image]]:
    """Grey images from image files and videos, named ``file`` or ``file@<seconds>s``: of a
    video, the frame nearest to each multiple of ``every_s`` seconds, named by that multiple,
    so that synchronised videos at different frame rates give the same names."""
    for path in map(Path, inputs):
        if path.suffix.lower() in VIDEO_SUFFIXES:
            yield from _video_frames(path, every_s)
        else:
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ValueError(f"{path}: not an image OpenCV can read")
            yield path.name, img


def _video_frames(path: Path, every_s: float) -> Iterator[tuple[str, Image]]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: OpenCV cannot read this video")
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    if every_s * fps < 1.0:
        cap.release()
        raise ValueError(f"{path}: a frame every {every_s:g} s is more often than the video's "
                         f"{fps:g} frames per second")  # fmt: skip
    k, j = 0, 0
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                break
            if k >= round(j * every_s * fps):
                yield (
                    f"{path.name}@{round(j * every_s, 6):g}s",
                    cv2.cvtColor(img, cv2.COLOR_BGR2GRAY),
                )
                j += 1
            k += 1
    finally:
        cap.release()


def _edge_px(board: Board, gray: Image, pixels: Array) -> float:
    """The mean width of a checkerboard's edges, pixels (NaN for a ChArUco board)."""
    if board.kind != "checkerboard":
        return float("nan")
    corners = pixels.reshape(-1, 1, 2).astype(np.float32)
    return float(cv2.estimateChessboardSharpness(gray, (board.columns, board.rows), corners)[0][0])


def _views(board: Board, inputs: Sequence[str | Path], every_s: float
           ) -> tuple[list[View], dict[str, str], tuple[int, int]]:  # fmt: skip
    views, rejected, size = [], {}, None
    for name, gray in frames(inputs, every_s):
        here = (gray.shape[1], gray.shape[0])
        if size is not None and here != size:
            raise ValueError(f"{name}: {here[0]}x{here[1]}, the other images {size[0]}x{size[1]}"
                             ": one camera's images only")  # fmt: skip
        size = here
        found = detect(board, gray)
        if found is None:
            rejected[name] = "no board found"
        elif len(found[1]) < PART_FRACTION * board.n_corners:
            rejected[name] = f"the board in part ({len(found[1])} of {board.n_corners} corners)"
        elif (edge := _edge_px(board, gray, found[0])) > BLUR_MAX_PX:
            rejected[name] = f"blurred (its edges {edge:.1f} px wide, more than {BLUR_MAX_PX:g})"
        else:
            views.append(View(name, found[0], found[1], edge))
    if size is None:
        raise ValueError("no images or video frames given")
    return views, rejected, size


def _calibrate(board: Board, views: list[View], size: tuple[int, int]) -> tuple:
    obj = board.corners_board()
    flags = cv2.CALIB_FIX_K3 if len(views) < K3_MIN_VIEWS else 0
    return cv2.calibrateCamera([obj[v.ids].astype(np.float32) for v in views],
                               [v.pixels.astype(np.float32) for v in views], size, None, None,
                               flags=flags)  # fmt: skip


def _view_rms(board: Board, views: list[View], rvecs, tvecs, K: Array, dist: Array) -> list:
    obj = board.corners_board()
    out = []
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        px, _ = cv2.projectPoints(obj[v.ids], r, t, K, dist)
        out.append(float(np.sqrt(np.mean(np.sum((px.reshape(-1, 2) - v.pixels) ** 2, axis=1)))))
    return out


def _left_out(views: list[View], rvecs, errors: list[float]) -> dict[str, str]:
    """The views a calibration shows to be too flat or too far off, each with why."""
    median = float(np.median(errors))
    limit = max(OUTLIER_MIN_PX, OUTLIER_FACTOR * median)
    out = {}
    for v, r, e in zip(views, rvecs, errors, strict=True):
        tilt = np.degrees(np.arccos(abs(cv2.Rodrigues(r)[0][2, 2])))
        if tilt < MIN_TILT_DEG:
            out[v.name] = f"nearly parallel to the image plane (tilted {tilt:.1f} deg)"
        elif e > limit:
            out[v.name] = f"an outlier ({e:.2f} px RMS, the views' median {median:.2f})"
    return out


def calibrate_intrinsics(board: Board, inputs: Sequence[str | Path],
                         every_s: float = 1.0) -> Intrinsics:  # fmt: skip
    """Calibrate one camera from ``inputs`` (see the module docstring)."""
    views, rejected, size = _views(board, inputs, every_s)
    for check in (True, True, False):  # until no view is left out; the last pass as it is
        if len(views) < MIN_VIEWS:
            raise ValueError(f"{len(views)} usable views of the board, at least {MIN_VIEWS} are "
                             f"needed; left out: {rejected}")  # fmt: skip
        _, K, dist, rvecs, tvecs = _calibrate(board, views, size)
        errors = _view_rms(board, views, rvecs, tvecs, K, dist)
        out = _left_out(views, rvecs, errors) if check else {}
        if not out:
            break
        rejected.update(out)
        views = [v for v in views if v.name not in out]
    obj = board.corners_board()
    reprojected = {v.name: cv2.projectPoints(obj[v.ids], r, t, K, dist)[0].reshape(-1, 2)
                   for v, r, t in zip(views, rvecs, tvecs, strict=True)}  # fmt: skip
    squares = np.concatenate([np.sum((reprojected[v.name] - v.pixels) ** 2, axis=1)
                              for v in views])  # fmt: skip
    return Intrinsics(K, np.asarray(dist, dtype=np.float64).ravel()[:5], size,
                      float(np.sqrt(squares.mean())),
                      {v.name: e for v, e in zip(views, errors, strict=True)}, rejected,
                      len(views) < K3_MIN_VIEWS, reprojected,
                      {v.name: v.pixels for v in views})  # fmt: skip


def corner_figure(gray: Image, detected: Array, reprojected: Array, label: str) -> Image:
    """The image with the detected corners (green circles) and their reprojections (red
    crosses)."""
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    scale = max(1, round(max(img.shape[:2]) / 1000))
    for (u, v), (x, y) in zip(detected, reprojected, strict=True):
        cv2.circle(img, (round(u), round(v)), 6 * scale, (0, 200, 0), scale)
        cv2.drawMarker(img, (round(x), round(y)), (0, 0, 255), cv2.MARKER_CROSS, 8 * scale, scale)
    cv2.putText(img, label, (10, 30 * scale), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 200, 255),
                2 * scale)  # fmt: skip
    return img


def with_intrinsics(rig: CameraRig | None, name: str, result: Intrinsics) -> CameraRig:
    """``rig`` with camera ``name``'s intrinsics, distortion and image size from ``result``,
    its pose kept; a camera the rig does not have is added at the world origin, looking along
    +z (its pose for an extrinsic calibration to find)."""
    cameras = list(rig) if rig is not None else []
    old = next((c for c in cameras if c.name == name), None)
    R, t = (old.R_cam_world, old.t_cam_world) if old else (np.eye(3), np.zeros(3))
    new = Camera(name, result.K, result.dist, R, t, *result.image_size)
    if old is None:
        return CameraRig((*cameras, new))
    return CameraRig(tuple(new if c.name == name else c for c in cameras))
