"""Calibration formats: Qualisys .qca.txt against a hand computation, format detection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twistcap.calibration import load_calibration, save_rig_json
from twistcap.calibration.qualisys import load_qualisys
from twistcap.camera import studio_ring

QCA = Path(__file__).parent / "data" / "pose2sim" / "Calib.qca.txt"


def test_qualisys_projection_matches_a_hand_computation():
    """cam01 of the Pose2Sim demo, its numbers copied from the file, projected by hand with
    the conventions of the format (1/64 px intrinsics, centre in mm, y and z flipped)."""
    rq = np.array(
        [
            [0.5536380477336265, 0.8046719867383512, 0.2144479094331626],
            [-0.4345300743838753, 0.05946489349975602, 0.8986921279821063],
            [0.7104002579937896, -0.5907342212870501, 0.3825762057979294],
        ]
    )
    centre_mm = np.array([1460.2323709212087, -1909.1590482454608, 1896.5058524092062])
    fx, fy = 107599.671875 / 64, 107588.828125 / 64
    cx, cy = 34110.316406 / 64, 60680.792969 / 64  # fov_video left = top = 0
    k1, k2, p1, p2 = -0.046183, 0.139983, 0.000608, 0.00069
    X = np.array([0.3, -0.2, 1.2])  # metres
    # camera frame: Qualisys's rotation applied to X - centre, then y and z negated
    xc = rq @ (X * 1000 - centre_mm)
    xc = np.array([xc[0], -xc[1], -xc[2]])
    x, y = xc[0] / xc[2], xc[1] / xc[2]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    expected = np.array([fx * xd + cx, fy * yd + cy])

    cam = load_qualisys(QCA)["cam01"]
    px, depth = cam.project(X)
    np.testing.assert_allclose(px, expected, atol=1e-6)
    assert depth == pytest.approx(xc[2] / 1000)
    assert (cam.width, cam.height) == (1088, 1920)
    np.testing.assert_allclose(cam.centre_world, centre_mm / 1000, atol=1e-12)


def test_qualisys_cameras_see_the_floor_upright():
    rig = load_qualisys(QCA)
    assert rig.names == ("cam01", "cam02", "cam03", "cam04")
    for cam in rig:
        px, depth = cam.project(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
        assert np.all(depth > 0)
        assert np.all((px >= 0) & (px < [cam.width, cam.height]))
        assert px[1, 1] < px[0, 1]  # a point above the floor is higher in the image


def test_format_is_detected_from_the_file(tmp_path):
    assert load_calibration(QCA).names == ("cam01", "cam02", "cam03", "cam04")
    rig = studio_ring(2)
    save_rig_json(tmp_path / "rig.json", rig)
    assert load_calibration(tmp_path / "rig.json").names == rig.names
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(ValueError, match=r"x\.txt: unknown calibration format"):
        load_calibration(tmp_path / "x.txt")
    with pytest.raises(ValueError, match="unknown calibration format 'easymocap'"):
        load_calibration(QCA, "easymocap")
    broken = QCA.read_text().replace('r11="0.5536380477336265"', 'r11="abc"')
    (tmp_path / "b.qca.txt").write_text(broken)
    with pytest.raises(ValueError, match=r"camera 'cam01': <transform> r11='abc' is not a number"):
        load_calibration(tmp_path / "b.qca.txt")
