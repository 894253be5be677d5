"""Calibration from boards and scene points: a camera's intrinsics from the Pose2Sim demo's 7
checkerboard images (1088 x 1920), detection and calibration together; the studio's eight
cameras posed from a checkerboard drawn into their images at 12 positions (detection in the
96 images, then the bundle adjustment) and from 16 scene points marked with 0.5 px noise. The
person method is timed on the recording, beside its segmentation (run.py)."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from twistcap.calibration.board import parse_board
from twistcap.calibration.board_poses import board_extrinsics
from twistcap.calibration.board_views import read_board_views
from twistcap.calibration.extrinsics import ScenePoints, scene_point_extrinsics
from twistcap.calibration.intrinsics import calibrate_intrinsics
from twistcap.camera import CameraRig, studio_ring
from twistcap.synth.boards import board_positions, write_board_views

IMAGES = Path(__file__).parents[1] / "tests" / "data" / "pose2sim-calibration" / "intrinsics"
BOARD = "checkerboard:5x8:100mm"


def _scene_points(rig: CameraRig) -> ScenePoints:
    rng = np.random.default_rng(0)
    world = np.c_[rng.uniform(-1.5, 1.5, (16, 2)), rng.choice([0.0, 0.5, 1.0], 16)]
    pixels = {c.name: c.project(world)[0] + rng.normal(0, 0.5, (16, 2)) for c in rig}
    return ScenePoints(tuple(f"p{i}" for i in range(16)), world, pixels)


def bench_calibration(report: Callable[..., None],
                      measure: Callable[..., tuple[float, float]]) -> None:  # fmt: skip
    board = parse_board("checkerboard:4x7:60mm")
    images = sorted((IMAGES / "int_cam01_img").glob("*.jpg"))
    result = calibrate_intrinsics(board, images)
    best, med = measure(lambda: calibrate_intrinsics(board, images), repeat=3)
    report(f"intrinsics of one camera from {len(images)} checkerboard images", best, med,
           note=f"{len(result.view_rms_px)} views used, {result.rms_px:.3f} px RMS")  # fmt: skip
    rig, studio_board = studio_ring(8), parse_board(BOARD)
    with tempfile.TemporaryDirectory() as tmp:
        write_board_views(
            Path(tmp), rig, studio_board, board_positions(12, np.random.default_rng(0))
        )
        views = read_board_views(tmp, rig.names, studio_board)
        best, med = measure(lambda: read_board_views(tmp, rig.names, studio_board), repeat=3)
    report("board views found, studio, 8 cameras x 12 positions, 1000x1000", best, med,
           note=f"{len(views.observations)} views with the board")  # fmt: skip
    best, med = measure(lambda: board_extrinsics(rig.at_origin(), studio_board, views.observations),
                        repeat=3)  # fmt: skip
    report("camera poses from the board views (bundle adjustment), studio, 8 cameras", best, med)
    points = _scene_points(rig)
    best, med = measure(lambda: scene_point_extrinsics(rig.at_origin(), points), repeat=3)
    report("camera poses from 16 scene points, studio, 8 cameras", best, med)
