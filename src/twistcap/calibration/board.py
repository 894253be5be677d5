"""Calibration boards: a checkerboard or a ChArUco board, parsed from a short spec and found in
an image with OpenCV (its chessboard and ArUco detectors).

Specs (lengths in mm, cm or m):

* ``checkerboard:4x7:60mm``: 4 x 7 *inner* corners, 60 mm squares (Pose2Sim's convention).
* ``charuco:5x7:40mm:30mm:DICT_4X4_50``: 5 x 7 *squares*, 40 mm squares with 30 mm markers from
  that ArUco dictionary (the default ``DICT_4X4_50`` when left out).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]
Array = NDArray[np.float64]

_UNITS_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
MIN_CHARUCO_CORNERS = 6  # fewer corners of a ChArUco board than this: not used


@dataclass(frozen=True)
class Board:
    """A board: ``kind`` "checkerboard" (``columns`` x ``rows`` inner corners) or "charuco"
    (``columns`` x ``rows`` squares, markers of ``marker_m`` from ``dictionary``)."""

    kind: str
    columns: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = "DICT_4X4_50"

    @property
    def n_corners(self) -> int:
        if self.kind == "checkerboard":
            return self.columns * self.rows
        return (self.columns - 1) * (self.rows - 1)

    def corners_board(self) -> Array:
        """``(n_corners, 3)`` the corners on the board, metres, z = 0, in detection order."""
        if self.kind == "charuco":
            return self.charuco().getChessboardCorners().astype(np.float64)
        grid = np.mgrid[0 : self.columns, 0 : self.rows].T.reshape(-1, 2) * self.square_m
        return np.c_[grid, np.zeros(len(grid))]

    def charuco(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.columns, self.rows), self.square_m, self.marker_m,
                                      dictionary)  # fmt: skip


def _length_m(text: str, spec: str) -> float:
    m = re.fullmatch(r"([0-9.]+)\s*(mm|cm|m)", text.strip())
    if not m:
        raise ValueError(f"board {spec!r}: {text!r} is not a length such as 60mm")
    return float(m.group(1)) * _UNITS_M[m.group(2)]


def parse_board(spec: str) -> Board:
    """A :class:`Board` from its spec (see the module docstring); ``ValueError`` naming what is
    wrong."""
    parts = spec.split(":")
    kind = parts[0]
    size = re.fullmatch(r"(\d+)x(\d+)", parts[1]) if len(parts) > 1 else None
    if kind == "checkerboard" and len(parts) == 3 and size:
        board = Board(kind, int(size.group(1)), int(size.group(2)), _length_m(parts[2], spec))
    elif kind == "charuco" and len(parts) in (4, 5) and size:
        board = Board(kind, int(size.group(1)), int(size.group(2)), _length_m(parts[2], spec),
                      _length_m(parts[3], spec), *parts[4:5])  # fmt: skip
        if not hasattr(cv2.aruco, board.dictionary):
            raise ValueError(f"board {spec!r}: no ArUco dictionary {board.dictionary!r}")
        if board.marker_m >= board.square_m:
            raise ValueError(f"board {spec!r}: the markers must be smaller than the squares")
    else:
        raise ValueError(f"board {spec!r}: expected checkerboard:COLSxROWS:SQUARE (inner "
                         "corners) or charuco:COLSxROWS:SQUARE:MARKER[:DICT] (squares)")  # fmt: skip
    if min(board.columns, board.rows) < 2:
        raise ValueError(f"board {spec!r}: needs at least 2 x 2")
    return board


def detect(board: Board, gray: Image) -> tuple[Array, NDArray[np.int64]] | None:
    """The board's corners in ``gray``: pixels ``(n, 2)`` and their indices into
    :meth:`Board.corners_board`, or ``None`` when it is not found (or too little of it)."""
    if board.kind == "checkerboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCorners(gray, (board.columns, board.rows), flags=flags)
        if not ok:
            return None
        corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), _SUBPIX)
        return corners.reshape(-1, 2).astype(np.float64), np.arange(board.n_corners)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.charuco()).detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        return None
    return corners.reshape(-1, 2).astype(np.float64), ids.ravel().astype(np.int64)
