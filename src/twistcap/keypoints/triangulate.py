"""Keypoints triangulated from several calibrated views.

Each detection becomes the Plücker line of its pixel's ray (distortion removed by
:meth:`twistcap.camera.Camera.backproject`); a keypoint's 3D point is the point nearest, in the
least-squares sense, to its rays weighted by confidence: it solves
``sum_c w_c (I - n_c n_cᵀ) (X - p_c) = 0`` with ``p_c = n_c × m_c`` a point of ray ``c``. A view
whose reprojection error exceeds ``outlier_px`` is dropped (the worst first, one at a time) while
at least ``min_views`` remain, so that one wrong detection (a swapped left and right, the other
person) does not drag the point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.camera import CameraRig

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Triangulated:
    """Triangulated keypoints of one frame.

    Attributes:
        points: ``(K, 3)`` world points, NaN where fewer than ``min_views`` views saw the keypoint.
        used: ``(C, K)`` which views each point was triangulated from.
        reprojection_px: ``(C, K)`` distance between each detection and its point's projection
            (NaN where there is no detection or no point); dropped views keep their error.
    """

    points: Array
    used: NDArray[np.bool_]
    reprojection_px: Array

    @property
    def views(self) -> NDArray[np.int64]:
        return self.used.sum(axis=0)


def _nearest_points(n: Array, p: Array, w: Array) -> Array:
    """``(K, 3)`` least-squares points nearest to rays ``(C, K)`` of directions ``n``, points
    ``p`` and weights ``w`` (zero weight: unused); NaN where the rays do not fix a point."""
    P = np.eye(3) - n[..., :, None] * n[..., None, :]  # (C, K, 3, 3)
    P = np.where(np.isfinite(P), P, 0.0)
    pw = np.where(np.isfinite(p), p, 0.0)
    A = np.einsum("ck,ckab->kab", w, P)
    b = np.einsum("ck,ckab,ckb->ka", w, P, pw)
    out = np.full(b.shape, np.nan)
    ok = np.linalg.cond(A) < 1e8
    if ok.any():
        out[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return out


def reprojection_errors(rig: CameraRig, points: Array, kp: Array) -> Array:
    """``(C, K)`` pixel distance between detections ``kp (C, K, 3)`` and the projections of
    ``points (K, 3)``; NaN where a detection has confidence 0, a point is NaN or lies behind the
    camera."""
    C, K = kp.shape[:2]
    out = np.full((C, K), np.nan)
    ok_pt = np.all(np.isfinite(points), axis=1)
    for c, cam in enumerate(rig):
        sel = ok_pt & (kp[c, :, 2] > 0)
        if not sel.any():
            continue
        px, depth = cam.project(points[sel])
        d = np.linalg.norm(px - kp[c, sel, :2], axis=1)
        d[depth <= 0] = np.nan
        out[c, sel] = d
    return out


def triangulate(
    rig: CameraRig,
    kp: Array,
    min_confidence: float = 0.5,
    min_views: int = 2,
    outlier_px: float | None = 40.0,
) -> Triangulated:
    """Triangulate every keypoint of ``kp (C, K, 3)`` (pixels and confidence per camera) seen with
    at least ``min_confidence`` in at least ``min_views`` cameras."""
    kp = np.asarray(kp, dtype=np.float64)
    C, K = kp.shape[:2]
    if C != len(rig):
        raise ValueError(f"keypoints are for {C} cameras, the rig has {len(rig)}")
    if min_views < 2:
        raise ValueError(f"min_views must be at least 2, got {min_views}")
    n = np.full((C, K, 3), np.nan)
    p = np.full((C, K, 3), np.nan)
    used = kp[..., 2] >= min_confidence
    for c, cam in enumerate(rig):
        if used[c].any():
            nc, mc = cam.backproject(kp[c, used[c], :2])
            n[c, used[c]] = nc
            p[c, used[c]] = np.cross(nc, mc)
    conf = np.where(used, kp[..., 2], 0.0)
    while True:
        enough = used.sum(axis=0) >= min_views
        X = _nearest_points(n, p, np.where(used & enough, conf, 0.0))
        X[~enough] = np.nan
        err = reprojection_errors(rig, X, np.where(used[..., None], kp, 0.0))
        if outlier_px is None:
            break
        worst = np.where(used, np.nan_to_num(err, nan=np.inf), -1.0)
        c_worst = np.argmax(worst, axis=0)
        e_worst = worst[c_worst, np.arange(K)]
        drop = (e_worst > outlier_px) & (used.sum(axis=0) > min_views)
        if not drop.any():
            break
        used[c_worst[drop], np.flatnonzero(drop)] = False
    used &= (used.sum(axis=0) >= min_views)[None, :]
    return Triangulated(X, used, reprojection_errors(rig, X, kp))
