"""Calibration boards drawn into the synthetic studio's cameras at known poses, to test the
board calibrations on images rather than on projected corners.

A board is a flat texture in its own frame (OpenCV's: x along its columns, y along its rows, z
into the board, the first inner corner at the origin). Each image pixel is cut into
:data:`SUPERSAMPLE` x :data:`SUPERSAMPLE` rays, undistorted by the camera's own model, and each
ray is intersected with the board's plane and looks up the texture; their mean is the pixel, so
edges are anti-aliased as a lens and a sensor would blur them. A camera that sees the board's
back sees it blank.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.calibration.board import Board
from twistcap.camera import Camera

Image = NDArray[np.uint8]
Array = NDArray[np.float64]

SUPERSAMPLE = 3
TEXTURE_PX_PER_SQUARE = 64
BACKGROUND_GREY = 128
BACK_GREY = 200  # the board's blank back
OUTLINE_SAMPLES = 32  # per edge of the board, to bound it in a distorted image


@lru_cache(maxsize=4)
def board_texture(board: Board) -> tuple[Image, Array, float]:
    """The board's picture with a white margin of half a square, the board coordinates (m) of
    the picture's top-left corner, and its pixels per metre (made once per board and shared:
    not to be written to)."""
    px = TEXTURE_PX_PER_SQUARE
    if board.kind == "charuco":
        inner = board.charuco().generateImage((board.columns * px, board.rows * px), marginSize=0)
        origin_m = np.array([-0.5, -0.5]) * board.square_m
    else:  # (columns + 1) x (rows + 1) squares, the first inner corner at the origin
        ix, iy = np.meshgrid(np.arange(board.columns + 1), np.arange(board.rows + 1))
        squares = np.where((ix + iy) % 2 == 0, 0, 255).astype(np.uint8)  # the first square dark
        inner = np.kron(squares, np.ones((px, px), dtype=np.uint8))
        origin_m = np.array([-1.5, -1.5]) * board.square_m
    texture = cv2.copyMakeBorder(inner, px // 2, px // 2, px // 2, px // 2, cv2.BORDER_CONSTANT,
                                 value=255)  # fmt: skip
    return texture, origin_m, px / board.square_m


def _image_box(cam: Camera, T_cam_board: Array, corners_m: Array) -> tuple[int, ...] | None:
    """The pixel box ``(x0, y0, x1, y1)`` holding the board's outline, or ``None`` when the
    board is behind the camera or outside its image."""
    s = np.linspace(0, 1, OUTLINE_SAMPLES)[:, None]
    edges = np.concatenate([a + s * (b - a) for a, b in zip(corners_m, np.roll(corners_m, -1, 0),
                                                            strict=True)])  # fmt: skip
    in_cam = edges @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    if np.any(in_cam[:, 2] <= 1e-3):
        return None
    uv, _ = cam.at_origin().project(in_cam)
    x0, y0 = np.maximum(np.floor(uv.min(axis=0)).astype(int), 0)
    x1 = min(int(np.ceil(uv[:, 0].max())) + 1, cam.width)
    y1 = min(int(np.ceil(uv[:, 1].max())) + 1, cam.height)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def draw_board(image: Image, cam: Camera, board: Board, T_world_board: Array) -> None:
    """Draw ``board`` at ``T_world_board`` (4, 4) into ``cam``'s grey ``image`` (in place)."""
    texture, origin_m, px_per_m = board_texture(board)
    h_m, w_m = np.array(texture.shape) / px_per_m
    corners_m = np.array([[0, 0, 0], [w_m, 0, 0], [w_m, h_m, 0], [0, h_m, 0]])
    corners_m[:, :2] += origin_m
    T_cam_board = cam.T_cam_world @ T_world_board
    box = _image_box(cam, T_cam_board, corners_m)
    if box is None:
        return
    x0, y0, x1, y1 = box
    S = SUPERSAMPLE
    sub = (np.arange(S) + 0.5) / S - 0.5
    u = (np.arange(x0, x1)[:, None] + sub).ravel()
    v = (np.arange(y0, y1)[:, None] + sub).ravel()
    uu, vv = np.meshgrid(u, v)
    rays = np.concatenate([cam.pixels_to_normalised(np.stack([uu, vv], -1)),
                           np.ones((*uu.shape, 1))], axis=-1)  # fmt: skip
    T_board_cam = np.linalg.inv(T_cam_board)
    o, d = T_board_cam[:3, 3], rays @ T_board_cam[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -o[2] / d[..., 2]
    xy = o[:2] + lam[..., None] * d[..., :2]
    maps = ((xy - origin_m) * px_per_m - 0.5).astype(np.float32)
    maps[~(lam > 0)] = -1e6
    shade = texture.astype(np.float32) if o[2] < 0 else np.full_like(texture, BACK_GREY, np.float32)
    drawn = cv2.remap(shade, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)  # fmt: skip
    under = np.repeat(np.repeat(image[y0:y1, x0:x1].astype(np.float32), S, 0), S, 1)
    drawn = np.where(drawn < 0, under, drawn)
    mean = drawn.reshape(y1 - y0, S, x1 - x0, S).mean(axis=(1, 3))
    image[y0:y1, x0:x1] = np.clip(np.rint(mean), 0, 255).astype(np.uint8)


def board_positions(n: int, rng: np.random.Generator) -> list[Array]:
    """``T_world_board`` for ``n`` positions in the studio: the first flat on the floor at the
    origin, printed side up (the board's z into the floor), the others standing near the middle,
    turned about the vertical and tilted."""
    out = [np.diag([1.0, -1.0, -1.0, 1.0])]
    for _ in range(n - 1):
        T = np.eye(4)
        up = cv2.Rodrigues(np.array([np.radians(rng.uniform(60, 100)), 0, 0]))[0]
        turn = cv2.Rodrigues(np.array([0, 0, rng.uniform(0, 2 * np.pi)]))[0]
        T[:3, :3] = turn @ up
        T[:3, 3] = [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(0.3, 1.2)]
        out.append(T)
    return out


def write_board_views(folder: Path, cams: Sequence[Camera], board: Board,
                      positions: Sequence[Array]) -> None:  # fmt: skip
    """``folder/<camera>/view_NN.png``: each camera's image of the board at each position."""
    for cam in cams:
        (folder / cam.name).mkdir(parents=True, exist_ok=True)
        for k, T in enumerate(positions):
            img = np.full((cam.height, cam.width), BACKGROUND_GREY, np.uint8)
            draw_board(img, cam, board, T)
            cv2.imwrite(str(folder / cam.name / f"view_{k:02d}.png"), img)
