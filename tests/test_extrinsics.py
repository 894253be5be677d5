"""Camera poses from scene points: the synthetic studio's eight cameras posed from points of
known world coordinates whose pixels are their projections with noise, against the studio's
true poses; and bad points files."""

from __future__ import annotations

import re

import numpy as np
import pytest

from tests.helpers import pose_errors, unposed
from twistcap.calibration import load_calibration, save_calibration
from twistcap.calibration.extrinsics import (
    ScenePoints,
    load_scene_points,
    scene_point_extrinsics,
)
from twistcap.camera import Camera, CameraRig, studio_ring
from twistcap.cli import main

RIG = studio_ring(8)
N_POINTS = 16


def _points(noise_px: float, seed: int) -> ScenePoints:
    """16 points on the floor and up to 1 m above it, each camera missing 4 of them, their pixels
    the true projections plus Gaussian noise."""
    rng = np.random.default_rng(seed)
    world = np.c_[rng.uniform(-1.5, 1.5, (N_POINTS, 2)), rng.choice([0.0, 0.5, 1.0], N_POINTS)]
    pixels = {}
    for cam in RIG:
        uv = cam.project(world)[0] + rng.normal(0, noise_px, (N_POINTS, 2))
        uv[rng.choice(N_POINTS, 4, replace=False)] = np.nan
        pixels[cam.name] = uv
    return ScenePoints(tuple(f"p{i}" for i in range(N_POINTS)), world, pixels)


def test_exact_points_give_the_true_poses():
    got, rms = scene_point_extrinsics(unposed(RIG), _points(0.0, seed=1))
    for g, t in zip(got, RIG, strict=True):
        np.testing.assert_allclose(g.R_cam_world, t.R_cam_world, atol=1e-7)
        np.testing.assert_allclose(g.t_cam_world, t.t_cam_world, atol=1e-6)
    assert max(rms.values()) < 1e-4


def test_the_error_grows_with_the_marking_noise():
    """Mean over 4 draws: measured rotation 0.06, 0.12, 0.24 deg and centre 4.2, 8.3, 16.8 mm
    at 0.5, 1 and 2 px (cameras 4.5 m from the points, f = 1400 px): in proportion."""
    table = {}
    for noise in (0.5, 1.0, 2.0):
        errs = [pose_errors(scene_point_extrinsics(unposed(RIG), _points(noise, s))[0], RIG)
                for s in range(4)]  # fmt: skip
        table[noise] = np.mean(errs, axis=0)
    assert table[0.5][0] < table[1.0][0] < table[2.0][0]
    assert table[0.5][1] < table[1.0][1] < table[2.0][1]
    assert table[1.0][0] < 0.5 and table[1.0][1] < 30.0


def _points_toml(points: ScenePoints, digits: int) -> str:
    """The points file of ``points``, numbers with ``digits`` decimals."""
    lines = ["[points]"] + [f"{n} = [{x:.{digits}f}, {y:.{digits}f}, {z:.{digits}f}]"
                            for n, (x, y, z) in zip(points.names, points.world, strict=True)]  # fmt: skip
    for cam, uv in points.pixels.items():
        lines.append(f"[cameras.{cam}]")
        lines += [f"{n} = [{u:.{digits}f}, {v:.{digits}f}]"
                  for n, (u, v) in zip(points.names, uv, strict=True) if np.isfinite(u)]  # fmt: skip
    return "\n".join(lines) + "\n"


def test_the_command_with_a_points_file(tmp_path, capsys):
    points = _points(0.3, seed=2)
    (tmp_path / "points.toml").write_text(_points_toml(points, digits=4))
    save_calibration(tmp_path / "intrinsics.json", unposed(RIG), "opencv-json")
    assert main(["calibration", "extrinsics", "--scene-points", str(tmp_path / "points.toml"),
                 "--intrinsics", str(tmp_path / "intrinsics.json"), "--out",
                 str(tmp_path / "posed.toml")]) == 0  # fmt: skip
    assert "cam07: centre" in capsys.readouterr().out
    rot, centre = pose_errors(load_calibration(tmp_path / "posed.toml"), RIG)
    assert rot < 0.3 and centre < 20.0


def test_bad_points(tmp_path):
    p = tmp_path / "points.toml"
    p.write_text("[cameras.cam00]\na = [1, 2]\n")
    with pytest.raises(ValueError, match=r"needs a \[points\] table"):
        load_scene_points(p)
    p.write_text("[points]\na = [0, 0, 0]\n[cameras.cam00]\nb = [1, 2]\n")
    with pytest.raises(ValueError, match=r"\[cameras\.cam00\] marks \['b'\]"):
        load_scene_points(p)
    p.write_text("[points]\na = [0, 0]\n[cameras.cam00]\na = [1, 2]\n")
    with pytest.raises(ValueError, match=r"\[points\] a: expected 3 numbers"):
        load_scene_points(p)
    few = _points(0.0, seed=3)
    few.pixels["cam03"][:11] = np.nan  # 16 - 11 = 5 left, at most
    with pytest.raises(ValueError, match=r"camera 'cam03': [0-5] marked points, at least 6"):
        scene_point_extrinsics(unposed(RIG), few)
    del few.pixels["cam05"]
    with pytest.raises(ValueError, match=r"cameras \['cam05'\] have no marked points"):
        scene_point_extrinsics(unposed(RIG), few)


def test_the_check_reprojects_the_scene_points(tmp_path, capsys):
    """``calibration check --scene-points``: with the true rig each camera's RMS is the marking
    noise's, 0.5 px per axis: sqrt(2) x 0.5 = 0.71 px expected, over 12 points; a camera moved
    2 cm sideways is the one that stands out."""
    points = _points(0.5, seed=3)
    path = tmp_path / "points.toml"
    path.write_text(_points_toml(points, digits=12))
    moved = CameraRig(tuple(c if c.name != "cam05" else Camera(
        c.name, c.K, c.dist, c.R_cam_world, c.t_cam_world + [0.02, 0, 0], c.width, c.height)
        for c in RIG))  # fmt: skip
    rms = {}
    for label, rig in (("true", RIG), ("moved", moved)):
        save_calibration(tmp_path / f"{label}.json", rig, "opencv-json")
        assert main(["calibration", "check", str(tmp_path / f"{label}.json"), "--scene-points",
                     str(path)]) == 0, capsys.readouterr().err  # fmt: skip
        line = re.search(r"reprojection of scene points.*", capsys.readouterr().out).group(0)
        rms[label] = {c: float(v) for c, v in re.findall(r"(cam\d\d) ([\d.]+) px", line)}
    assert all(0.45 < v < 0.95 for v in rms["true"].values()), rms
    assert max(rms["moved"], key=rms["moved"].get) == "cam05" and rms["moved"]["cam05"] > 4.0
