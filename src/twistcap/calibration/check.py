"""Plausibility checks of a calibrated rig, with messages that name the camera.

Readers already refuse what cannot be a camera (a rotation that is not orthonormal with
determinant +1, a non-positive focal length, non-finite numbers). :func:`check_rig` reports what
is legal but suspicious:

* ``image size``: the video's frames differ in size from the calibration's image. A difference
  of a few pixels (the Pose2Sim demo: 1080 x 1920 videos, a 1088 x 1920 sensor) is taken as
  cropped sensor rows: :func:`fit_to_video_sizes` keeps K and uses the video's size. A larger
  difference (more than 2 %) is an error: the video was probably resized, and K would have to be
  scaled;
* ``field of view``: a horizontal field of view outside 5-150 degrees;
* ``distortion``: ``|k1| > 1`` or ``|k2| > 5``;
* ``common volume``: the point nearest to every camera's optical axis must lie in front of each
  camera and inside its image (cameras that do not look at a shared volume cannot triangulate);
* ``coincident centres``: two cameras less than 1 cm apart.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from twistcap.camera import Camera, CameraRig


@dataclass(frozen=True)
class Finding:
    """One problem: ``level`` is ``"error"`` or ``"warning"``; ``camera`` may be ``""``."""

    level: str
    camera: str
    what: str
    message: str

    def __str__(self) -> str:
        where = f"camera {self.camera!r}: " if self.camera else ""
        return f"{self.level}: {where}{self.what}: {self.message}"


SIZE_TOLERANCE = 0.02


def _size_findings(cam: Camera, size: tuple[int, int]) -> list[Finding]:
    w, h = size
    if (w, h) == (cam.width, cam.height):
        return []
    rel = max(abs(w - cam.width) / cam.width, abs(h - cam.height) / cam.height)
    msg = f"the images are {w}x{h}, the calibration says {cam.width}x{cam.height}"
    if rel <= SIZE_TOLERANCE:
        return [Finding("warning", cam.name, "image size", msg + "; tracking keeps K and uses "
                        "the images' size")]  # fmt: skip
    return [Finding("error", cam.name, "image size", msg + "; a resized video needs a scaled K")]


def common_point(rig: CameraRig) -> np.ndarray:
    """``(3,)`` the point nearest (least squares) to every camera's optical axis."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in rig:
        d = cam.R_cam_world[2]  # optical axis in the world
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.centre_world
    return np.linalg.lstsq(A, b, rcond=None)[0]


def check_rig(
    rig: CameraRig, video_sizes: Mapping[str, tuple[int, int]] | None = None
) -> list[Finding]:
    """Findings for ``rig`` (see the module docstring); ``video_sizes`` maps camera names to
    the ``(width, height)`` of their videos."""
    out: list[Finding] = []
    for cam in rig:
        if video_sizes and cam.name in video_sizes:
            out += _size_findings(cam, tuple(video_sizes[cam.name]))
        fov = np.degrees(2 * np.arctan(cam.width / (2 * cam.K[0, 0])))
        if not 5.0 <= fov <= 150.0:
            out.append(Finding("warning", cam.name, "field of view",
                               f"horizontal field of view {fov:.1f} degrees"))  # fmt: skip
        k1, k2 = cam.dist[0], cam.dist[1]
        if abs(k1) > 1 or abs(k2) > 5:
            out.append(Finding("warning", cam.name, "distortion", f"k1 = {k1:.3g}, k2 = {k2:.3g}"))
    if len(rig) >= 2:
        X = common_point(rig)
        for cam in rig:
            px, depth = cam.project(X)
            inside = 0 <= px[0] < cam.width and 0 <= px[1] < cam.height
            if depth <= 0 or not inside:
                out.append(Finding(
                    "warning", cam.name, "common volume",
                    f"does not see the point the cameras look at together "
                    f"({np.round(X, 3).tolist()} m: depth {depth:.2f} m, pixel "
                    f"{np.round(px, 0).tolist()})",
                ))  # fmt: skip
        centres = np.array([c.centre_world for c in rig])
        for i in range(len(rig)):
            for j in range(i + 1, len(rig)):
                if np.linalg.norm(centres[i] - centres[j]) < 0.01:
                    out.append(Finding("warning", rig[i].name, "coincident centres",
                                       f"less than 1 cm from camera {rig[j].name!r}"))  # fmt: skip
    return out


def fit_to_video_sizes(rig: CameraRig, video_sizes: Mapping[str, tuple[int, int]]) -> CameraRig:
    """The rig with each camera's image size set to its video's, K unchanged, when the two
    differ by at most 2 % (else ``ValueError`` naming the camera)."""
    cams = []
    for cam in rig:
        size = tuple(video_sizes.get(cam.name, (cam.width, cam.height)))
        bad = [f for f in _size_findings(cam, size) if f.level == "error"]
        if bad:
            raise ValueError(str(bad[0]))
        cams.append(Camera(cam.name, cam.K, cam.dist, cam.R_cam_world, cam.t_cam_world, *size))
    return CameraRig(tuple(cams))
