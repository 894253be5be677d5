"""Camera poses (extrinsics) from scene points of known world coordinates marked in each
camera's image, refined by one bundle adjustment over all cameras.

Each camera with at least :data:`MIN_POINTS` marked points gets a first pose from OpenCV's
``solvePnP`` (its intrinsics kept), then every pose is refined together by scipy's
``least_squares`` on the reprojection errors (Huber loss of :data:`HUBER_PX`, so that a badly
marked point pulls little), the world points held fixed: they define the world frame.

The points file (TOML): world coordinates in metres, and per camera the pixels of the points
it shows (a point a camera does not show is left out of its table)::

    [points]
    corner_a = [-2.0, 0.3, 0.0]
    corner_b = [0.0, 0.3, 0.0]

    [cameras.cam01]
    corner_a = [512.3, 880.1]
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from twistcap.camera import Camera, CameraRig
from twistcap.textfiles import read_toml

Array = NDArray[np.float64]

MIN_POINTS = 6  # marked points a camera needs for its pose
HUBER_PX = 2.0


@dataclass(frozen=True)
class ScenePoints:
    """``names`` of the points, their ``world`` coordinates ``(P, 3)`` (metres), and per camera
    their pixels ``(P, 2)`` (NaN where the camera does not show the point)."""

    names: tuple[str, ...]
    world: Array
    pixels: dict[str, Array]


def load_scene_points(path: str | Path) -> ScenePoints:
    """Read a points file (see the module docstring); ``ValueError`` naming what is wrong."""
    data = read_toml(path, "scene points file")
    points, cameras = data.get("points"), data.get("cameras")
    if not isinstance(points, dict) or not points:
        raise ValueError(f"{path}: needs a [points] table: name = [x, y, z] in metres")
    if not isinstance(cameras, dict) or not cameras:
        raise ValueError(f"{path}: needs [cameras.<name>] tables: point = [u, v] in pixels")
    names = tuple(points)
    world = np.array([_numbers(points[n], 3, f"{path}: [points] {n}") for n in names])
    pixels = {}
    for cam, table in cameras.items():
        unknown = sorted(set(table) - set(names))
        if unknown:
            raise ValueError(f"{path}: [cameras.{cam}] marks {unknown}, which [points] does not "
                             "have")  # fmt: skip
        uv = np.full((len(names), 2), np.nan)
        for i, n in enumerate(names):
            if n in table:
                uv[i] = _numbers(table[n], 2, f"{path}: [cameras.{cam}] {n}")
        pixels[cam] = uv
    return ScenePoints(names, world, pixels)


def _numbers(value: object, n: int, where: str) -> list[float]:
    if not (isinstance(value, list) and len(value) == n
            and all(isinstance(v, int | float) for v in value)):  # fmt: skip
        raise ValueError(f"{where}: expected {n} numbers, got {value!r}")
    return [float(v) for v in value]


def _first_pose(cam: Camera, world: Array, uv: Array) -> tuple[Array, Array]:
    ok, rvec, tvec = cv2.solvePnP(world, uv, cam.K, cam.dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise ValueError(f"camera {cam.name!r}: no pose fits its marked points")
    return rvec.ravel(), tvec.ravel()


def _residuals(x: Array, cams: list[Camera], world: Array, seen: list[NDArray]) -> Array:
    out = []
    for c, (cam, uv) in enumerate(zip(cams, seen, strict=True)):
        idx = np.flatnonzero(np.isfinite(uv[:, 0]))
        px, _ = cv2.projectPoints(world[idx], x[6 * c : 6 * c + 3], x[6 * c + 3 : 6 * c + 6],
                                  cam.K, cam.dist)  # fmt: skip
        out.append((px.reshape(-1, 2) - uv[idx]).ravel())
    return np.concatenate(out)


def _sparsity(seen: list[NDArray]) -> lil_matrix:
    """Each residual depends on its own camera's six pose parameters only."""
    rows = sum(2 * int(np.isfinite(uv[:, 0]).sum()) for uv in seen)
    jac = lil_matrix((rows, 6 * len(seen)), dtype=int)
    r = 0
    for c, uv in enumerate(seen):
        n = 2 * int(np.isfinite(uv[:, 0]).sum())
        jac[r : r + n, 6 * c : 6 * c + 6] = 1
        r += n
    return jac


def scene_point_extrinsics(rig: CameraRig, points: ScenePoints) -> tuple[CameraRig, dict]:
    """``rig``'s cameras posed from ``points`` (their intrinsics kept), and per camera the
    reprojection RMS after the bundle adjustment, pixels."""
    missing = sorted(set(rig.names) - set(points.pixels))
    if missing:
        raise ValueError(f"cameras {missing} have no marked points ([cameras.<name>] tables)")
    cams = list(rig)
    seen = [points.pixels[c.name] for c in cams]
    for cam, uv in zip(cams, seen, strict=True):
        n = int(np.isfinite(uv[:, 0]).sum())
        if n < MIN_POINTS:
            raise ValueError(f"camera {cam.name!r}: {n} marked points, at least {MIN_POINTS} "
                             "are needed for its pose")  # fmt: skip
    x0 = np.concatenate([np.concatenate(_first_pose(cam, points.world[np.isfinite(uv[:, 0])],
                                                    uv[np.isfinite(uv[:, 0])]))
                         for cam, uv in zip(cams, seen, strict=True)])  # fmt: skip
    fit = least_squares(_residuals, x0, jac_sparsity=_sparsity(seen), loss="huber",
                        f_scale=HUBER_PX, x_scale="jac", args=(cams, points.world, seen))  # fmt: skip
    posed = []
    for c, cam in enumerate(cams):
        R = cv2.Rodrigues(fit.x[6 * c : 6 * c + 3])[0]
        posed.append(Camera(cam.name, cam.K, cam.dist, R, fit.x[6 * c + 3 : 6 * c + 6],
                            cam.width, cam.height))  # fmt: skip
    rig = CameraRig(tuple(posed))
    return rig, scene_point_rms(rig, points)


def scene_point_rms(rig: CameraRig, points: ScenePoints) -> dict[str, float]:
    """Per camera, the RMS distance (px) between its marked points and their projections."""
    out = {}
    for cam in rig:
        uv = points.pixels.get(cam.name)
        seen = np.isfinite(uv[:, 0]) if uv is not None else np.zeros(0, bool)
        if not seen.any():
            out[cam.name] = float("nan")
            continue
        px, _ = cam.project(points.world[seen])
        out[cam.name] = float(np.sqrt(np.mean(np.sum((px - uv[seen]) ** 2, axis=1))))
    return out
