"""Calibration from boards on the example data: a camera's intrinsics from the Pose2Sim demo's
7 checkerboard images (1088 x 1920), detection and calibration together."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from twistcap.calibration.board import parse_board
from twistcap.calibration.intrinsics import calibrate_intrinsics

IMAGES = Path(__file__).parents[1] / "tests" / "data" / "pose2sim-calibration" / "intrinsics"


def bench_calibration(report: Callable[..., None],
                      measure: Callable[..., tuple[float, float]]) -> None:  # fmt: skip
    board = parse_board("checkerboard:4x7:60mm")
    images = sorted((IMAGES / "int_cam01_img").glob("*.jpg"))
    result = calibrate_intrinsics(board, images)
    best, med = measure(lambda: calibrate_intrinsics(board, images), repeat=3)
    report(f"intrinsics of one camera from {len(images)} checkerboard images", best, med,
           note=f"{len(result.view_rms_px)} views used, {result.rms_px:.3f} px RMS")  # fmt: skip
