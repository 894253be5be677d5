"""How far one calibration's camera poses are from another's, after the similarity (rotation,
translation, scale) that a calibration without a marker system leaves free: Umeyama's fit of
one rig's camera centres to the other's."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap import lie
from twistcap.camera import CameraRig

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PoseErrors:
    """``scale`` of the similarity, its rotation ``R`` (3, 3) from ``got``'s world to the
    reference's, and per camera the rotation error (degrees) and centre error (mm) after it."""

    scale: float
    R: Array
    rotation_deg: Array
    centre_mm: Array


def similarity_errors(got: CameraRig, reference: CameraRig) -> PoseErrors:
    """The camera poses of ``got`` against ``reference`` (the cameras in the same order; three
    or more whose centres are not on one line, or the similarity is not fixed)."""
    A = np.array([c.centre_world for c in got])
    B = np.array([c.centre_world for c in reference])
    ma, mb = A.mean(axis=0), B.mean(axis=0)
    U, S, Vt = np.linalg.svd((B - mb).T @ (A - ma))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum((A - ma) ** 2))
    centre = 1000 * np.linalg.norm(s * (A - ma) @ R.T + mb - B, axis=1)
    rot = [np.degrees(np.linalg.norm(lie.so3_log(g.R_cam_world @ R.T @ t.R_cam_world.T)))
           for g, t in zip(got, reference, strict=True)]  # fmt: skip
    return PoseErrors(s, R, np.array(rot), centre)
