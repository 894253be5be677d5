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
    def spec(self) -> str:
        """The spec this board is parsed from (lengths in mm)."""
        size = f"{self.columns}x{self.rows}:{self.square_m * 1e3:g}mm"
        if self.kind == "checkerboard":
            return f"checkerboard:{size}"
        return f"charuco:{size}:{self.marker_m * 1e3:g}mm:{self.dictionary}"

    @property
    def symmetric(self) -> bool:
        """A checkerboard whose inner corners are odd by odd or even by even looks the same
        turned half a turn: its corners cannot be numbered alike in two cameras."""
        return self.kind == "checkerboard" and (self.columns + self.rows) % 2 == 0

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


def _subpix_window(board: Board, pixels: Array) -> int:
    """Half the side of the corner refinement's window: at most 11 px, and a third of the
    nearest two corners' distance, so that a board seen at a slant keeps one corner per window."""
    grid = pixels.reshape(board.rows, board.columns, 2)
    steps = np.r_[np.linalg.norm(np.diff(grid, axis=0), axis=-1).ravel(),
                  np.linalg.norm(np.diff(grid, axis=1), axis=-1).ravel()]  # fmt: skip
    return int(np.clip(steps.min() / 3, 2, 11))


def _square_grey(board: Board, gray: Image, pixels: Array, i: int, j: int) -> float:
    """The mean grey near the centre of the square between inner corners (i, j) and
    (i + 1, j + 1)."""
    grid = pixels.reshape(board.rows, board.columns, 2)
    centre = grid[j : j + 2, i : i + 2].reshape(-1, 2).mean(axis=0)
    r = max(1, int(0.15 * np.linalg.norm(grid[j, i] - grid[j + 1, i + 1])))
    x, y = round(centre[0]), round(centre[1])
    patch = gray[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
    return float(patch.mean()) if patch.size else float("nan")


def _dark_square_first(board: Board, gray: Image, pixels: Array) -> Array:
    """OpenCV numbers a checkerboard's corners from either end; this numbers them from the end
    whose first square (between the first two rows and columns of inner corners) is dark, so
    that every camera numbers them alike. A symmetric board is left as found."""
    if board.symmetric:
        return pixels
    i, j = (1, 0) if board.columns >= 3 else (0, 1)  # a neighbouring square, of the other colour
    if _square_grey(board, gray, pixels, 0, 0) > _square_grey(board, gray, pixels, i, j):
        return pixels[::-1].copy()
    return pixels


def detect(board: Board, gray: Image) -> tuple[Array, NDArray[np.int64]] | None:
    """The board's corners in ``gray``: pixels ``(n, 2)`` and their indices into
    :meth:`Board.corners_board`, or ``None`` when it is not found (or too little of it)."""
    if board.kind == "checkerboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCorners(gray, (board.columns, board.rows), flags=flags)
        if not ok:
            return None
        win = _subpix_window(board, corners.reshape(-1, 2))
        corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), _SUBPIX)
        pixels = corners.reshape(-1, 2).astype(np.float64)
        return _dark_square_first(board, gray, pixels), np.arange(board.n_corners)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.charuco()).detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        return None
    return corners.reshape(-1, 2).astype(np.float64), ids.ravel().astype(np.int64)
