"""Camera poses from a board seen by several cameras at once: the synthetic studio's eight
cameras, the board at 12 positions (the first flat on the floor at the world's origin), its
corners projected with noise into every camera that faces it, against the true poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.helpers import pose_errors, unposed
from twistcap.calibration.board import parse_board
from twistcap.calibration.board_poses import board_extrinsics
from twistcap.camera import studio_ring

RIG = studio_ring(8)
BOARD = parse_board("checkerboard:6x8:100mm")


def _positions(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``T_world_board``: the first on the floor at the origin, the others standing up near
    the middle, turned about the vertical and tilted."""
    out = [np.eye(4)]
    for _ in range(n - 1):
        T = np.eye(4)
        up = cv2.Rodrigues(np.array([np.radians(rng.uniform(60, 100)), 0, 0]))[0]
        turn = cv2.Rodrigues(np.array([0, 0, rng.uniform(0, 2 * np.pi)]))[0]
        T[:3, :3] = turn @ up
        T[:3, 3] = [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(0.3, 1.2)]
        out.append(T)
    return out


def _observations(noise_px: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    corners = BOARD.corners_board()
    obs = {}
    for k, T in enumerate(_positions(12, rng)):
        world = corners @ T[:3, :3].T + T[:3, 3]
        normal, centre = T[:3, 2], world.mean(axis=0)
        for cam in RIG:
            to_cam = cam.centre_world - centre
            if normal @ to_cam / np.linalg.norm(to_cam) < 0.2:  # its back, or edge on
                continue
            uv, depth = cam.project(world)
            if not np.all(cam.in_image(uv, depth)):
                continue
            obs[(cam.name, k)] = (uv + rng.normal(0, noise_px, uv.shape), np.arange(len(uv)))
    return obs


def test_exact_corners_give_the_true_poses_in_the_board_s_world():
    got, rms = board_extrinsics(unposed(RIG), BOARD, _observations(0.0, seed=0))
    for g, t in zip(got, RIG, strict=True):
        np.testing.assert_allclose(g.R_cam_world, t.R_cam_world, atol=1e-6)
        np.testing.assert_allclose(g.t_cam_world, t.t_cam_world, atol=1e-5)
    assert max(rms.values()) < 1e-3


def test_the_error_grows_with_the_corner_noise():
    """Mean over 3 draws: measured rotation 0.06, 0.13, 0.25 deg and centre 4.8, 9.4, 18.7 mm
    at 0.5, 1 and 2 px of corner noise: in proportion."""
    table = {}
    for noise in (0.5, 1.0, 2.0):
        posed = [board_extrinsics(unposed(RIG), BOARD, _observations(noise, s))[0]
                 for s in range(3)]  # fmt: skip
        table[noise] = np.mean([pose_errors(got, RIG) for got in posed], axis=0)
    assert table[0.5][0] < table[1.0][0] < table[2.0][0]
    assert table[0.5][1] < table[1.0][1] < table[2.0][1]
    assert table[1.0][0] < 0.5 and table[1.0][1] < 30.0


def test_cameras_that_share_no_board_position_are_named():
    obs = {key: v for key, v in _observations(0.0, seed=0).items() if key[0] != "cam05"}
    first = next(k for c, k in obs if c == "cam04")
    obs[("cam05", 99)] = obs[("cam04", first)]  # a position no other camera saw
    with pytest.raises(ValueError, match=r"cameras \['cam05'\] share no board position"):
        board_extrinsics(unposed(RIG), BOARD, obs)
