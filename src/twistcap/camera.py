"""Pinhole cameras in OpenCV conventions, camera rigs, and the synthetic studio ring.

Conventions: a camera frame has x right, y down, z forward. ``x_cam = R @ X_world + t`` (so ``R``
is ``R_cam_world``), the normalised point ``(x, y) = x_cam[:2] / x_cam[2]`` is distorted with the
OpenCV model ``(k1, k2, p1, p2, k3)`` and mapped to pixels by ``K``. Pixel (0, 0) is the centre of
the top-left pixel, as in OpenCV.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie

Array = NDArray[np.float64]

UNDISTORT_ITERATIONS = 20  # Newton steps; converges to ~1e-15 for lab-grade distortion
UNDISTORT_TOLERANCE = 1e-15


@numba.njit(cache=True, nogil=True, inline="always")
def _distort_point(x, y, k1, k2, p1, p2, k3):
    """OpenCV's radial-tangential model for one normalised point: ``(x_d, y_d)``."""
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pixels_kernel(Xc: Array, K: Array, dist: Array, px: Array) -> None:
    """``px`` ``(N, 2)``: the pixels of camera-frame points ``Xc`` ``(N, 3)``: divided by z,
    distorted (:func:`_distort_point`) and mapped by ``K`` (inf or NaN for points at z = 0)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    distorted = k1 != 0.0 or k2 != 0.0 or p1 != 0.0 or p2 != 0.0 or k3 != 0.0
    for i in range(Xc.shape[0]):
        x = Xc[i, 0] / Xc[i, 2]
        y = Xc[i, 1] / Xc[i, 2]
        if distorted:
            x, y = _distort_point(x, y, k1, k2, p1, p2, k3)
        px[i, 0] = K[0, 0] * x + K[0, 1] * y + K[0, 2]
        px[i, 1] = K[1, 1] * y + K[1, 2]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _undistort_kernel(xy_d: Array, dist: Array, iterations: int, tol: float, out: Array) -> None:
    """:func:`_undistort` for points ``xy_d`` ``(N, 2)``, each by Newton's method with the
    analytic Jacobian, stopping after the step at which its own residual was below ``tol``."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    for i in range(xy_d.shape[0]):
        xt, yt = xy_d[i, 0], xy_d[i, 1]
        x, y = xt, yt
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = 2.0 * k1 + r2 * (4.0 * k2 + 6.0 * k3 * r2)  # d radial / d(x) = dradial * x
            xd, yd = _distort_point(x, y, k1, k2, p1, p2, k3)
            ex = xd - xt
            ey = yd - yt
            j00 = radial + dradial * x * x + 2.0 * p1 * y + 6.0 * p2 * x
            j01 = dradial * x * y + 2.0 * p1 * x + 2.0 * p2 * y
            j11 = radial + dradial * y * y + 6.0 * p1 * y + 2.0 * p2 * x
            det = j00 * j11 - j01 * j01
            x -= (j11 * ex - j01 * ey) / det
            y -= (-j01 * ex + j00 * ey) / det
            if abs(ex) < tol and abs(ey) < tol:
                break
        out[i, 0] = x
        out[i, 1] = y


def _undistort(xy_d: Array, dist: Array) -> Array:
    """Invert the distortion of normalised points ``(N, 2)`` (:func:`_distort_point`), point by
    point (compiled)."""
    if not np.any(dist):
        return xy_d.copy()
    if np.shape(dist) != (5,):  # the kernel reads five coefficients (Camera pads four)
        raise ValueError(f"dist must hold 5 values (k1 k2 p1 p2 k3), got shape {np.shape(dist)}")
    out = np.empty_like(xy_d, dtype=np.float64)
    _undistort_kernel(
        np.ascontiguousarray(xy_d, dtype=np.float64), np.ascontiguousarray(dist, dtype=np.float64),
        UNDISTORT_ITERATIONS, UNDISTORT_TOLERANCE, out,
    )  # fmt: skip
    return out


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole camera (OpenCV conventions).

    Attributes:
        name: identifier, unique within a rig.
        K: ``(3, 3)`` intrinsic matrix.
        dist: ``(5,)`` distortion ``(k1, k2, p1, p2, k3)``; 4 values are padded with ``k3 = 0``.
        R_cam_world: ``(3, 3)`` world-to-camera rotation.
        t_cam_world: ``(3,)`` world-to-camera translation (``x_cam = R X + t``).
        width, height: image size in pixels.
    """

    name: str
    K: Array
    dist: Array
    R_cam_world: Array
    t_cam_world: Array
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        R = np.asarray(self.R_cam_world, dtype=np.float64)
        t = np.asarray(self.t_cam_world, dtype=np.float64).ravel()
        where = f"camera {self.name!r}"
        if K.shape != (3, 3):
            raise ValueError(f"{where}: K must be a 3x3 matrix, got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            names = ("fx", "skew", "cx", "", "fy", "cy", "", "", "1")
            bad = [names[i] or f"K[{i // 3}][{i % 3}]" for i in np.flatnonzero(~np.isfinite(K))]
            raise ValueError(f"{where}: K has non-finite entries ({', '.join(bad)}): {K.tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"{where}: focal lengths must be positive, got {K[0, 0]}, {K[1, 1]}")
        if dist.size == 4:
            dist = np.append(dist, 0.0)
        if dist.shape != (5,) or not np.all(np.isfinite(dist)):
            raise ValueError(f"{where}: dist must hold 4 or 5 finite values (k1 k2 p1 p2 [k3])")
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"{where}: R_cam_world must be a finite 3x3 matrix")
        if lie.first_non_rotation(R[None]) >= 0:
            raise ValueError(f"{where}: R_cam_world is not a rotation (orthonormal, det +1)")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"{where}: t_cam_world must hold 3 finite values")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(
                f"{where}: image size must be positive, got {self.width}x{self.height}"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "R_cam_world", R)
        object.__setattr__(self, "t_cam_world", t)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    def scaled(self, factor: float) -> Camera:
        """The same camera at ``factor`` times the resolution (image size rounded): pixel
        ``(u, v)`` here sees what ``((u + 0.5) / factor - 0.5, ...)`` sees in this camera, since
        pixel centres sit at integer coordinates."""
        if not factor > 0:
            raise ValueError(f"camera {self.name!r}: scale factor must be positive, got {factor}")
        S = np.array([[factor, 0.0, 0.5 * factor - 0.5], [0.0, factor, 0.5 * factor - 0.5]])
        K = self.K.copy()
        K[:2] = S @ K
        w = max(1, round(self.width * factor))
        h = max(1, round(self.height * factor))
        return Camera(self.name, K, self.dist, self.R_cam_world, self.t_cam_world, w, h)

    def at_origin(self) -> Camera:
        """The same intrinsics at the world's origin, looking along +z: a camera as an
        intrinsic calibration leaves it, or one whose frame is the world's."""
        return Camera(self.name, self.K, self.dist, np.eye(3), np.zeros(3), self.width,
                      self.height)  # fmt: skip

    @property
    def centre_world(self) -> Array:
        """Camera centre ``(3,)`` in world coordinates, ``-R^T t``."""
        return -self.R_cam_world.T @ self.t_cam_world

    @property
    def T_cam_world(self) -> Array:
        """``(4, 4)`` world-to-camera rigid motion."""
        return lie.se3_from_rt(self.R_cam_world, self.t_cam_world)

    def world_to_camera(self, points_world: ArrayLike) -> Array:
        """Points ``(..., 3)`` from world to camera coordinates."""
        X = np.asarray(points_world, dtype=np.float64)
        return X @ self.R_cam_world.T + self.t_cam_world

    def project(self, points_world: ArrayLike) -> tuple[Array, Array]:
        """Project world points ``(..., 3)`` to pixels.

        Returns ``(pixels (..., 2), depth (...))``; ``depth`` is the camera-frame z, so points with
        ``depth <= 0`` are behind the camera and their pixels are meaningless.
        """
        X = np.asarray(points_world, dtype=np.float64)
        if X.shape[-1] != 3:
            raise ValueError(f"points_world must have shape (..., 3), got {X.shape}")
        batch = X.shape[:-1]
        Xc = self.world_to_camera(X.reshape(-1, 3))
        px = np.empty((Xc.shape[0], 2))
        _pixels_kernel(
            Xc, np.ascontiguousarray(self.K, dtype=np.float64),
            np.ascontiguousarray(self.dist, dtype=np.float64), px,
        )  # fmt: skip
        return px.reshape(*batch, 2), Xc[:, 2].reshape(batch)

    def pixels_to_normalised(self, pixels: ArrayLike) -> Array:
        """Undistorted normalised image points ``(..., 2)`` (z = 1 plane) of pixels ``(..., 2)``."""
        px = np.asarray(pixels, dtype=np.float64)
        if px.shape[-1] != 2:
            raise ValueError(f"pixels must have shape (..., 2), got {px.shape}")
        batch = px.shape[:-1]
        flat = px.reshape(-1, 2)
        K = self.K
        y_d = (flat[:, 1] - K[1, 2]) / K[1, 1]
        x_d = (flat[:, 0] - K[0, 2] - K[0, 1] * y_d) / K[0, 0]
        xy = _undistort(np.stack([x_d, y_d], axis=-1), self.dist)
        return xy.reshape(*batch, 2)

    def backproject(self, pixels: ArrayLike) -> tuple[Array, Array]:
        """Plücker lines ``(n, m)`` in world coordinates of the rays through pixels ``(..., 2)``.

        ``n`` (unit, pointing away from the camera) and ``m = c x n`` with ``c`` the camera
        centre; each ``(..., 3)``.
        """
        xy = self.pixels_to_normalised(pixels)
        rays_cam = np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)
        dirs_world = rays_cam @ self.R_cam_world  # R^T @ ray, batched
        return lie.plucker_from_point_direction(self.centre_world, dirs_world)

    def in_image(self, pixels: ArrayLike, depth: ArrayLike) -> NDArray[np.bool_]:
        """True where a projected point is in front of the camera and inside the image."""
        px = np.asarray(pixels, dtype=np.float64)
        z = np.asarray(depth, dtype=np.float64)
        return (
            (z > 0)
            & (px[..., 0] >= -0.5)
            & (px[..., 0] < self.width - 0.5)
            & (px[..., 1] >= -0.5)
            & (px[..., 1] < self.height - 0.5)
        )


@dataclass(frozen=True)
class CameraRig:
    """An ordered, named set of cameras. Camera index ``c`` in correspondences means
    ``rig.cameras[c]``."""

    cameras: tuple[Camera, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        names = [c.name for c in cams]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"camera names must be unique; repeated: {', '.join(dupes)}")
        object.__setattr__(self, "cameras", cams)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise KeyError(f"no camera named {key!r}; the rig has {list(self.names)}")
        return self.cameras[key]

    @property
    def names(self) -> tuple[str, ...]:
        """The cameras' names, in the rig's order."""
        return tuple(c.name for c in self.cameras)

    def at_origin(self) -> CameraRig:
        """Every camera's intrinsics at the world's origin (:meth:`Camera.at_origin`)."""
        return CameraRig(tuple(c.at_origin() for c in self.cameras))


def look_at(
    centre_world: ArrayLike, target_world: ArrayLike, up_world: ArrayLike = (0.0, 0.0, 1.0)
) -> tuple[Array, Array]:
    """``(R_cam_world, t_cam_world)`` of a camera at ``centre_world`` looking at ``target_world``
    with image-up along ``up_world`` (OpenCV axes: z forward, y down, x right)."""
    c = np.asarray(centre_world, dtype=np.float64)
    z = np.asarray(target_world, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    up = np.asarray(up_world, dtype=np.float64)
    x = np.cross(-up, z)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("look_at: the viewing direction is parallel to the up vector")
    x /= nx
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


def studio_ring(
    n_cameras: int = 8,
    radius: float = 4.5,
    heights: Sequence[float] = (1.0, 2.2),
    target: ArrayLike = (0.0, 0.0, 0.9),
    image_size: tuple[int, int] = (1000, 1000),
    focal_px: float = 1400.0,
    dist: ArrayLike = (0.0, 0.0, 0.0, 0.0, 0.0),
) -> CameraRig:
    """The synthetic studio: ``n_cameras`` on a horizontal ring of ``radius`` metres around the
    world z axis, alternating between the two ``heights``, all looking at ``target`` (the body's
    centre). Defaults match the paper's lab: 8 cameras of 1000 x 1000 px. Camera 0 stands in front
    of the subject (who faces -y), the others follow counter-clockwise seen from above."""
    if n_cameras < 1:
        raise ValueError(f"n_cameras must be at least 1, got {n_cameras}")
    width, height = image_size
    K = np.array([[focal_px, 0.0, (width - 1) / 2], [0.0, focal_px, (height - 1) / 2], [0, 0, 1]])
    cams = []
    for i in range(n_cameras):
        angle = -np.pi / 2 + 2 * np.pi * i / n_cameras
        centre = np.array(
            [radius * np.cos(angle), radius * np.sin(angle), heights[i % len(heights)]]
        )
        R, t = look_at(centre, target)
        cams.append(Camera(f"cam{i:02d}", K, np.asarray(dist), R, t, width, height))
    return CameraRig(tuple(cams))
