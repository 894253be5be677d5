"""A board seen by several cameras at once, read from one folder: per camera either a
sub-folder of images (``DIR/<camera>/*.png|jpg``; the same file name in two cameras' folders is
the board at one position, taken at one instant) or a synchronised video (``DIR/<camera>.mp4``,
a frame every ``every_s`` seconds; the same time is the same position).

Positions are numbered in the natural order of their names; the first is the one the world
frame is put on, so it must show the board lying on the floor. Views where the board is not
found are left out and named; what makes the calibration impossible is an error that names the
camera or the position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from twistcap.calibration.board import Board, detect
from twistcap.calibration.board_poses import MIN_CORNERS
from twistcap.calibration.intrinsics import VIDEO_SUFFIXES, frames
from twistcap.textfiles import natural_key

Array = NDArray[np.float64]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
MIN_POSITIONS = 3  # board positions that two or more cameras must see at once


@dataclass(frozen=True)
class BoardViews:
    """``observations``: (camera, position) -> corner pixels ``(n, 2)`` and their ids;
    ``positions``: the positions' names, in order; ``rejected``: ``"camera/name"`` -> why a view
    was left out; ``sizes``: each camera's image size."""

    observations: dict[tuple[str, int], tuple[Array, NDArray[np.int64]]]
    positions: tuple[str, ...]
    rejected: dict[str, str]
    sizes: dict[str, tuple[int, int]]


def _inputs(folder: Path, camera: str) -> list[Path]:
    sub = folder / camera
    if sub.is_dir():
        images = [p for p in sub.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
        if images:
            return sorted(images, key=lambda p: natural_key(p.name))
    videos = [
        folder / f"{camera}{s}" for s in VIDEO_SUFFIXES if (folder / f"{camera}{s}").is_file()
    ]
    if videos:
        return videos[:1]
    raise ValueError(f"{folder}: no images in {camera}/ and no video {camera}.mp4 (or "
                     f"{', '.join(VIDEO_SUFFIXES[1:])}) for camera {camera!r}")  # fmt: skip


def _position_name(name: str) -> str:
    """``view_03.png`` -> ``view_03``; a video's ``cam01.mp4@12.0s`` -> ``12.0s``."""
    return name.partition("@")[2] if "@" in name else Path(name).stem


def _camera_views(board: Board, folder: Path, camera: str, every_s: float) -> tuple:
    """(position name -> (pixels, ids), rejected, image size, every position's name) of one
    camera."""
    found, rejected, size, names = {}, {}, (0, 0), []
    for name, gray in frames(_inputs(folder, camera), every_s):
        names.append(_position_name(name))
        size = (gray.shape[1], gray.shape[0])
        corners = detect(board, gray)
        if corners is None:
            rejected[f"{camera}/{name}"] = "no board found"
        elif len(corners[1]) < MIN_CORNERS:
            rejected[f"{camera}/{name}"] = f"{len(corners[1])} corners, fewer than {MIN_CORNERS}"
        else:
            found[_position_name(name)] = corners
    if not found:
        raise ValueError(f"camera {camera!r}: the board {board.spec} is found in none of its {len(names)} "
                         "views; does the spec match the board (a checkerboard counts its inner "
                         "corners, a ChArUco board its squares)?")  # fmt: skip
    return found, rejected, size, names


def read_board_views(folder: str | Path, cameras: Sequence[str], board: Board,
                     every_s: float = 1.0) -> BoardViews:  # fmt: skip
    """Every camera's views of ``board`` in ``folder`` (see the module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder of board views")
    if board.symmetric:
        raise ValueError(f"board {board.spec}: with {board.columns} x {board.rows} inner corners "
                         "it looks the same turned half a turn, so two cameras may number its "
                         "corners differently; use one with an odd number of inner corners on "
                         "one side and an even number on the other (e.g. 5x8), or a ChArUco "
                         "board")  # fmt: skip
    per_camera, rejected, sizes, every = {}, {}, {}, set()
    for cam in cameras:
        per_camera[cam], left_out, sizes[cam], names = _camera_views(board, folder, cam, every_s)
        rejected.update(left_out)
        every.update(names)
    names = sorted(every, key=natural_key)
    if not any(names[0] in found for found in per_camera.values()):
        raise ValueError(f"{folder}: the first position, {names[0]!r}, which puts the world on "
                         "the board lying on the floor, is found by no camera")  # fmt: skip
    obs = {(cam, names.index(p)): corners
           for cam, found in per_camera.items() for p, corners in found.items()}  # fmt: skip
    shared = [p for k, p in enumerate(names) if sum((c, k) in obs for c in cameras) >= 2]
    if len(shared) < MIN_POSITIONS:
        raise ValueError(f"{folder}: {len(shared)} board position(s) {shared} are seen by two "
                         f"cameras or more at once; at least {MIN_POSITIONS} are needed: show "
                         "the board to several cameras together, at several places")  # fmt: skip
    return BoardViews(obs, tuple(names), rejected, sizes)
