"""Cameras: OpenCV agreement, back-projection round trips, the studio ring, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from twistcap import lie
from twistcap.camera import Camera, CameraRig, look_at, studio_ring

DIST = np.array([-0.21, 0.08, 0.0012, -0.0007, -0.015])


def lab_camera(dist=DIST, skew=0.0) -> Camera:
    # cv2.projectPoints ignores the skew K[0, 1]; our cameras honour it (tested separately).
    K = np.array([[1210.5, skew, 548.2], [0.0, 1198.7, 951.9], [0.0, 0.0, 1.0]])
    R, t = look_at([3.0, -2.5, 1.6], [0.0, 0.2, 1.0])
    return Camera("lab", K, dist, R, t, 1088, 1920)


def reference_distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """OpenCV's radial-tangential model on normalised points ``(N, 2)``, written out in numpy."""
    if not np.any(dist):
        return xy
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def reference_undistort(xy_d: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Newton's method on whole arrays, every point stepping until all have converged."""
    from twistcap.camera import UNDISTORT_ITERATIONS, UNDISTORT_TOLERANCE

    if not np.any(dist):
        return xy_d.copy()
    k1, k2, p1, p2, k3 = dist
    xy = xy_d.copy()
    for _ in range(UNDISTORT_ITERATIONS):
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = 2.0 * k1 + r2 * (4.0 * k2 + 6.0 * k3 * r2)
        err = reference_distort(xy, dist) - xy_d
        j00 = radial + dradial * x * x + 2.0 * p1 * y + 6.0 * p2 * x
        j01 = dradial * x * y + 2.0 * p1 * x + 2.0 * p2 * y
        j11 = radial + dradial * y * y + 6.0 * p1 * y + 2.0 * p2 * x
        det = j00 * j11 - j01 * j01
        xy[:, 0] -= (j11 * err[:, 0] - j01 * err[:, 1]) / det
        xy[:, 1] -= (-j01 * err[:, 0] + j00 * err[:, 1]) / det
        if np.all(np.abs(err) < UNDISTORT_TOLERANCE):
            break
    return xy


def test_projection_matches_cv2_project_points(rng):
    cam = lab_camera()
    X = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 2.0], size=(500, 3))
    ours, depth = cam.project(X)
    rvec, _ = cv2.Rodrigues(cam.R_cam_world)
    ref, _ = cv2.projectPoints(X, rvec, cam.t_cam_world, cam.K, cam.dist)
    assert np.all(depth > 0)
    np.testing.assert_allclose(ours, ref[:, 0], atol=1e-9, rtol=0)


def test_compiled_projection_is_the_distortion_model_written_out(rng):
    """The compiled projection gives the model of ``reference_distort`` and ``K`` bit for bit,
    with and without distortion and skew, and inf or NaN (not an error) for points in the
    camera's plane (z = 0); points behind the camera project as the formula says."""

    def written_out(cam, X):
        Xc = cam.world_to_camera(X)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = reference_distort(Xc[:, :2] / Xc[:, 2:], cam.dist)
        K = cam.K
        u = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2]
        return np.stack([u, K[1, 1] * xy[:, 1] + K[1, 2]], axis=-1), Xc[:, 2]

    for cam in (lab_camera(), lab_camera(dist=np.zeros(5)), lab_camera(skew=3.5)):
        X = rng.uniform([-3.0, -3.0, -1.0], [3.0, 3.0, 3.0], size=(300, 3))
        c, R = cam.centre_world, cam.R_cam_world
        X[0] = c + R[0]  # in the camera's plane (z = 0): x / 0
        X[1] = c  # the centre itself: 0 / 0
        got, want = cam.project(X), written_out(cam, X)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        assert not np.isfinite(got[0][:2]).any()  # inf or NaN, as the formula gives


def test_backprojected_line_reprojects_to_the_same_pixel(rng):
    cam = lab_camera()
    px = rng.uniform([0, 0], [1087, 1919], size=(400, 2))
    n, m = cam.backproject(px)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)
    c = cam.centre_world
    # the camera centre lies on every line
    np.testing.assert_allclose(
        lie.point_line_distance(np.broadcast_to(c, n.shape), n, m), 0, atol=1e-12
    )
    for s in (0.5, 2.0, 7.0):
        again, depth = cam.project(c + s * n)
        assert np.all(depth > 0)
        np.testing.assert_allclose(again, px, atol=1e-6, rtol=0)


def test_undistortion_matches_cv2_where_cv2_converges(rng):
    cam = lab_camera(dist=np.array([-0.05, 0.01, 0.0005, -0.0003, 0.0]))
    px = rng.uniform([200, 300], [900, 1600], size=(100, 2))
    ours = cam.pixels_to_normalised(px)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    ref = cv2.undistortPoints(
        px[:, None], cam.K, cam.dist, R=np.eye(3), P=np.eye(3), criteria=criteria
    )[:, 0]
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def test_compiled_undistortion_is_the_newton_method_and_inverts_the_distortion(rng):
    """Point by point (the compiled form) and on whole arrays (the numpy form) the Newton method
    lands on the same points, and they distort back onto the input, for the lab lens and a
    strong one; an empty input gives an empty output."""
    from twistcap.camera import _undistort

    for dist in (DIST, np.array([-0.4, 0.2, 0.004, -0.003, -0.05])):
        xy = rng.uniform(-0.6, 0.6, size=(2000, 2))
        xy_d = reference_distort(xy, dist)
        got = _undistort(xy_d, dist)
        np.testing.assert_allclose(got, reference_undistort(xy_d, dist), rtol=0, atol=1e-14)
        np.testing.assert_allclose(got, xy, rtol=0, atol=1e-12)
        np.testing.assert_allclose(reference_distort(got, dist), xy_d, rtol=0, atol=1e-14)
    assert _undistort(np.zeros((0, 2)), DIST).shape == (0, 2)
    # NaN stays NaN where the numpy form has it; a strided view gives what a copy gives; far
    # outside the lens's range (where Newton need not converge) both forms agree on what is
    # finite
    xy_d = rng.uniform(-0.6, 0.6, size=(400, 2))
    xy_d[3] = np.nan
    xy_d[7, 1] = np.nan
    got = _undistort(xy_d, DIST)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(reference_undistort(xy_d, DIST)))
    assert np.isnan(got[3]).all() and np.isnan(got[7]).all()
    wide = np.repeat(xy_d, 2, axis=1)[:, ::2]  # every second column: not contiguous
    assert not wide.flags.c_contiguous
    np.testing.assert_array_equal(_undistort(wide, DIST), got)
    far = rng.uniform(-40.0, 40.0, size=(400, 2))
    a, b = _undistort(far, DIST), reference_undistort(far, DIST)
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))


def test_skew_is_honoured_both_ways(rng):
    cam = lab_camera(skew=2.5)
    X = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], size=(50, 3))
    px, _ = cam.project(X)
    xc = cam.world_to_camera(X)
    xy = cam.pixels_to_normalised(px)
    # undistorted normalised coordinates are the pinhole ones
    np.testing.assert_allclose(xy, xc[:, :2] / xc[:, 2:], atol=1e-12)
    no_skew, _ = lab_camera(skew=0.0).project(X)
    assert np.max(np.abs(px[:, 0] - no_skew[:, 0])) > 0.1


def test_projection_batch_shapes():
    cam = lab_camera()
    X = np.zeros((2, 5, 3)) + [0.1, 0.2, 1.0]
    px, z = cam.project(X)
    assert px.shape == (2, 5, 2) and z.shape == (2, 5)
    n, m = cam.backproject(px)
    assert n.shape == (2, 5, 3) and m.shape == (2, 5, 3)


def test_points_behind_the_camera_have_negative_depth():
    cam = lab_camera()
    behind = cam.centre_world - 2.0 * cam.R_cam_world[2]
    px, z = cam.project(behind[None])
    assert z[0] < 0
    assert not cam.in_image(px, z)[0]


def test_look_at_puts_the_target_at_the_principal_point():
    R, t = look_at([4.0, 1.0, 2.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    xc = R @ np.array([0.0, 0.0, 1.0]) + t
    np.testing.assert_allclose(xc[:2], 0.0, atol=1e-14)
    assert xc[2] > 0
    # world up appears as image up (negative y)
    up = R @ np.array([0.0, 0.0, 2.0]) + t
    assert up[1] / up[2] < 0


def test_studio_ring_defaults_match_the_paper_lab():
    rig = studio_ring()
    assert len(rig) == 8
    assert {(c.width, c.height) for c in rig} == {(1000, 1000)}
    centres = np.array([c.centre_world for c in rig])
    assert len(np.unique(np.round(centres[:, 2], 6))) == 2
    np.testing.assert_allclose(np.linalg.norm(centres[:, :2], axis=1), 4.5)
    for cam in rig:
        px, _ = cam.project(np.array([[0.0, 0.0, 0.9]]))
        np.testing.assert_allclose(px[0], [499.5, 499.5], atol=1e-9)
    assert rig["cam03"] is rig[3]
    with pytest.raises(KeyError, match="no camera named 'nope'"):
        rig["nope"]


def test_camera_validation_messages():
    K = np.eye(3)
    with pytest.raises(ValueError, match="camera 'c': focal lengths must be positive"):
        Camera("c", np.diag([0.0, 1.0, 1.0]), np.zeros(5), np.eye(3), np.zeros(3), 10, 10)
    with pytest.raises(ValueError, match="camera 'c': R_cam_world is not a rotation"):
        Camera("c", K, np.zeros(5), np.diag([1.0, 1.0, 2.0]), np.zeros(3), 10, 10)
    with pytest.raises(ValueError, match="dist must hold 4 or 5"):
        Camera("c", K, np.zeros(3), np.eye(3), np.zeros(3), 10, 10)
    with pytest.raises(ValueError, match="image size must be positive"):
        Camera("c", K, np.zeros(5), np.eye(3), np.zeros(3), 0, 10)
    cam = Camera("c", K, np.zeros(4), np.eye(3), np.zeros(3), 10, 10)
    assert cam.dist.shape == (5,)
    with pytest.raises(ValueError, match="camera names must be unique; repeated: c"):
        CameraRig((cam, cam))


def test_scaled_camera_maps_pixel_centres(rng):
    cam = studio_ring(8, dist=(-0.1, 0.02, 0.001, -0.002, 0.0))[3]
    X = rng.uniform([-1, -1, 0], [1, 1, 2], size=(50, 3))
    u, _ = cam.project(X)
    for f in (0.5, 0.25, 2.0):
        small = cam.scaled(f)
        us, _ = small.project(X)
        np.testing.assert_allclose(us, f * (u + 0.5) - 0.5, atol=1e-9)
        assert (small.width, small.height) == (round(1000 * f), round(1000 * f))
    with pytest.raises(ValueError, match="scale factor must be positive"):
        cam.scaled(0.0)


def test_undistortion_needs_five_coefficients():
    from twistcap.camera import _undistort

    with pytest.raises(ValueError, match="5 values"):
        _undistort(np.zeros((3, 2)), np.array([0.1, 0.0, 0.0, 0.0]))
