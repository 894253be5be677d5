"""Intrinsics from board images: the Pose2Sim demo's real checkerboard images against the
Qualisys calibration of the same cameras, rendered checkerboards and ChArUco boards against
the camera that rendered them, and bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers import EXAMPLES
from twistcap.calibration import load_calibration, save_calibration
from twistcap.calibration.board import parse_board
from twistcap.calibration.intrinsics import calibrate_intrinsics
from twistcap.cli import main

IMAGES = Path(__file__).parent / "data" / "pose2sim-calibration" / "intrinsics"
QUALISYS = load_calibration(EXAMPLES / "pose2sim-demo" / "Calib.qca.txt")
CHECKERBOARD = "checkerboard:4x7:60mm"  # the demo's board (its Config.toml)


def _images(camera: str) -> list[Path]:
    return sorted((IMAGES / f"int_{camera}_img").glob("*.jpg"))


@pytest.mark.parametrize("camera", ["cam01", "cam02", "cam03", "cam04"])
def test_the_demo_s_checkerboard_against_qualisys(camera):
    """Seven images per camera of one board (4 to 6 used): the focal length within 2 % of
    Qualisys's (measured: 0.72, 0.10, 0.22, 0.13 %), the principal point within 60 px (measured
    37, 34, 50, 33 px: a few views of one board leave it loosely determined), under 0.5 px RMS
    (0.21, 0.22, 0.16, 0.21)."""
    got = calibrate_intrinsics(parse_board(CHECKERBOARD), _images(camera))
    ref = QUALISYS[camera]
    assert got.image_size == (ref.width, ref.height) == (1088, 1920)
    f_err = abs(np.array([got.K[0, 0], got.K[1, 1]]) / ref.K[[0, 1], [0, 1]] - 1)
    assert f_err.max() < 0.02, f_err
    assert np.hypot(*(got.K[:2, 2] - ref.K[:2, 2])) < 60
    assert got.rms_px < 0.5 and max(got.view_rms_px.values()) < 1.0
    assert any(why == "no board found" for why in got.rejected.values())  # one image each
    assert got.k3_fixed and got.dist[4] == 0.0


def _camera_matrix(f: float, size: tuple[int, int]) -> np.ndarray:
    return np.array([[f, 0, size[0] / 2 - 3.5], [0, f * 1.002, size[1] / 2 + 6.0], [0, 0, 1]])


def _render(board_img: np.ndarray, board_m: tuple[float, float], K: np.ndarray, rvec, tvec,
            size: tuple[int, int]) -> np.ndarray:  # fmt: skip
    """The board picture (its top-left at the board's origin, ``board_m`` wide and high) seen by
    the pinhole camera ``K`` at pose ``rvec``, ``tvec``, on grey."""
    h, w = board_img.shape
    corners_m = np.array([[0, 0, 0], [board_m[0], 0, 0], [board_m[0], board_m[1], 0],
                          [0, board_m[1], 0]], dtype=np.float64)  # fmt: skip
    px, _ = cv2.projectPoints(corners_m, rvec, tvec, K, None)
    H = cv2.getPerspectiveTransform(np.float32([[0, 0], [w, 0], [w, h], [0, h]]),
                                    px.reshape(-1, 2).astype(np.float32))  # fmt: skip
    out = cv2.warpPerspective(board_img, H, size, flags=cv2.INTER_AREA, borderValue=128)
    return cv2.GaussianBlur(out, (3, 3), 0.6)


def _poses(n: int, rng: np.random.Generator, board_m: tuple[float, float]
           ) -> list[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """Board poses as a user takes them: filling a good part of the image (its centre 2.5 to 4
    board widths away, shifted up to a board width), tilted 20-45 degrees about varied axes."""
    out = []
    w, h = board_m
    for _ in range(n):
        axis = rng.normal(size=3) * [1, 1, 0.3]
        rvec = axis / np.linalg.norm(axis) * np.radians(rng.uniform(20, 45))
        R = cv2.Rodrigues(rvec)[0]
        centre = np.array([rng.uniform(-w, w), rng.uniform(-w, w) * 0.75, rng.uniform(2.5, 4) * w])
        out.append((rvec, centre - R @ np.array([w / 2, h / 2, 0])))
    return out


def _write_views(tmp_path: Path, board_img, board_m, K, size, n, seed=3) -> list[Path]:
    paths = []
    for i, (r, t) in enumerate(_poses(n, np.random.default_rng(seed), board_m)):
        p = tmp_path / f"view_{i:02d}.png"
        cv2.imwrite(str(p), _render(board_img, board_m, K, r, t, size))
        paths.append(p)
    return paths


def test_a_rendered_charuco_board_gives_the_camera_that_rendered_it(tmp_path):
    board = parse_board("charuco:5x7:40mm:30mm:DICT_4X4_50")
    px_per_m = 4000
    board_img = board.charuco().generateImage((int(0.2 * px_per_m), int(0.28 * px_per_m)))
    size = (1280, 960)
    K = _camera_matrix(1100.0, size)
    got = calibrate_intrinsics(board, _write_views(tmp_path, board_img, (0.2, 0.28), K, size, 12))
    assert not got.rejected, got.rejected
    # measured: f 0.23 and 0.27 % low, the principal point 8.5 px off, 0.26 px RMS (ArUco's
    # corner refinement is less precise than the chessboard's)
    np.testing.assert_allclose(got.K[[0, 1], [0, 1]], K[[0, 1], [0, 1]], rtol=0.005)
    assert np.hypot(*(got.K[:2, 2] - K[:2, 2])) < 15.0
    assert got.rms_px < 0.5


def test_a_rendered_checkerboard_and_its_bad_views(tmp_path):
    """The checkerboard the same way, with a blurred view, a view without a board and a view of
    the board facing the camera: each left out with its reason, the camera found."""
    board = parse_board("checkerboard:6x8:30mm")  # 7 x 9 squares
    square_px = 120
    tiles = (np.indices((9, 7)).sum(axis=0) % 2 == 0).astype(np.uint8) * 255
    board_img = np.kron(tiles, np.ones((square_px, square_px), np.uint8))
    board_img = np.pad(board_img, square_px, constant_values=255)  # a white margin
    board_m = (board_img.shape[1] / square_px * 0.03, board_img.shape[0] / square_px * 0.03)
    size = (1280, 960)
    K = _camera_matrix(1100.0, size)
    paths = _write_views(tmp_path, board_img, board_m, K, size, 10, seed=5)
    # the board's first inner corner is one square in from the picture's corner
    cv2.imwrite(str(tmp_path / "view_blurred.png"),
                cv2.GaussianBlur(cv2.imread(str(paths[0]), 0), (0, 0), 9))  # fmt: skip
    cv2.imwrite(str(tmp_path / "view_empty.png"), np.full((size[1], size[0]), 128, np.uint8))
    flat = _render(board_img, board_m, K, np.zeros(3), np.array([-0.13, -0.16, 1.0]), size)
    cv2.imwrite(str(tmp_path / "view_flat.png"), flat)
    got = calibrate_intrinsics(board, sorted(tmp_path.glob("*.png")))
    assert got.rejected["view_empty.png"] == "no board found"
    assert got.rejected["view_flat.png"].startswith("nearly parallel to the image plane")
    assert got.rejected["view_blurred.png"].startswith("blurred (its edges 2")  # 20 px wide
    assert len(got.view_rms_px) == 10
    # measured: f 0.29 and 0.36 % low, the principal point 3.0 px off, 0.17 px RMS
    np.testing.assert_allclose(got.K[[0, 1], [0, 1]], K[[0, 1], [0, 1]], rtol=0.005)
    assert np.hypot(*(got.K[:2, 2] - K[:2, 2])) < 8.0


def test_bad_boards_and_too_few_views(tmp_path):
    with pytest.raises(ValueError, match="expected checkerboard:COLSxROWS:SQUARE"):
        parse_board("checkerboard:4x7")
    with pytest.raises(ValueError, match="'60' is not a length"):
        parse_board("checkerboard:4x7:60")
    with pytest.raises(ValueError, match="no ArUco dictionary"):
        parse_board("charuco:5x7:40mm:30mm:DICT_NOPE")
    with pytest.raises(ValueError, match="markers must be smaller"):
        parse_board("charuco:5x7:40mm:40mm")
    # the demo's images with a board spec they do not show: no view, each said
    with pytest.raises(ValueError, match=r"0 usable views.*cam01_01_int\.jpg': 'no board found'"):
        calibrate_intrinsics(parse_board("checkerboard:5x7:60mm"), _images("cam01"))
    with pytest.raises(ValueError, match="2 usable views of the board, at least 3"):
        calibrate_intrinsics(parse_board(CHECKERBOARD), _images("cam01")[:3])
    with pytest.raises(ValueError, match="not an image OpenCV can read"):
        (tmp_path / "x.jpg").write_text("no")
        calibrate_intrinsics(parse_board(CHECKERBOARD), [tmp_path / "x.jpg"])


def test_the_command_merges_one_camera_into_a_calibration(tmp_path, capsys):
    """twistcap calibration intrinsics into an existing file: that camera's intrinsics replaced,
    its pose and the other cameras kept; the figures written."""
    file = tmp_path / "calib.json"
    save_calibration(file, QUALISYS, "opencv-json")
    assert main(["calibration", "intrinsics", *map(str, _images("cam02")), "--board",
                 CHECKERBOARD, "--camera", "cam02", "--out", str(file), "--figures",
                 str(tmp_path / "figures")]) == 0  # fmt: skip
    out = capsys.readouterr()
    assert "left out cam02_06_int.jpg: no board found" in out.err
    assert "merged into" in out.out
    rig = load_calibration(file)
    assert rig.names == QUALISYS.names
    new, old = rig["cam02"], QUALISYS["cam02"]
    assert abs(new.K[0, 0] - old.K[0, 0]) > 0.01 and abs(new.K[0, 0] / old.K[0, 0] - 1) < 0.04
    np.testing.assert_allclose(new.R_cam_world, old.R_cam_world, atol=1e-9)
    np.testing.assert_allclose(new.t_cam_world, old.t_cam_world, atol=1e-9)
    for c in ("cam01", "cam03", "cam04"):
        np.testing.assert_allclose(rig[c].K, QUALISYS[c].K, atol=1e-9)
    assert len(list((tmp_path / "figures").glob("*_corners.jpg"))) == 6


def test_frames_from_a_video_every_n_seconds(tmp_path):
    """A video at 4 frames/s sampled every 0.5 s: every second frame, named by its time."""
    from twistcap.calibration.intrinsics import frames

    path = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 4.0, (64, 48))
    for k in range(8):
        writer.write(np.full((48, 64, 3), 30 * k, np.uint8))
    writer.release()
    got = list(frames([path], every_s=0.5))
    assert [name for name, _ in got] == [f"board.avi@{t:g}s" for t in (0, 0.5, 1.0, 1.5)]
    np.testing.assert_allclose([img.mean() for _, img in got], [0, 60, 120, 180], atol=3)
