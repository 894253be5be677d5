"""Keypoints triangulated from several calibrated views.

Each detection becomes the Plücker line of its pixel's ray (distortion removed by
:meth:`twistcap.camera.Camera.backproject`); a keypoint's 3D point is the point nearest, in the
least-squares sense, to its rays weighted by confidence: it solves
``sum_c w_c (I - n_c n_cᵀ) (X - p_c) = 0`` with ``p_c = n_c × m_c`` a point of ray ``c``. A view
is dropped while a point's largest reprojection error exceeds ``outlier_px`` and more than
``min_views`` remain, so that one wrong detection (a swapped left and right, the other person)
does not drag the point. Which view goes is decided by leaving each one out in turn and keeping
the set whose largest error is smallest: the view with the largest error is not always the wrong
one, since the wrong one has already pulled the point towards itself (with four cameras and one
detection 80 px off, dropping the largest error dropped a good view in 4 % of trials).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.camera import CameraRig
from twistcap.keypoints.sets import check_detections, reprojection_distances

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


def triangulate(
    rig: CameraRig,
    kp: Array,
    min_confidence: float = 0.5,
    min_views: int = 2,
    outlier_px: float | None = 40.0,
) -> Triangulated:
    """Triangulate every keypoint of ``kp (C, K, 3)`` (pixels and confidence per camera) seen with
    at least ``min_confidence`` in at least ``min_views`` cameras."""
    kp = check_detections(kp, len(rig), None, "triangulate")
    C, K = kp.shape[:2]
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

    def solve(views: NDArray[np.bool_]) -> tuple[Array, Array]:
        """Points from ``views`` ``(C, K)`` and the largest reprojection error of each over
        those views (inf where a view's point is behind it or not fixed)."""
        enough = views.sum(axis=0) >= min_views
        X = _nearest_points(n, p, np.where(views & enough, conf, 0.0))
        X[~enough] = np.nan
        err = reprojection_distances(rig, X, np.where(views[..., None], kp, 0.0))
        worst = np.where(views, np.nan_to_num(err, nan=np.inf), -1.0).max(axis=0)
        return X, worst

    X, worst = solve(used)
    while outlier_px is not None:
        drop = (worst > outlier_px) & (used.sum(axis=0) > min_views)
        if not drop.any():
            break
        # by default the view with the largest error goes (always a used one); leaving another
        # view out replaces it when that fits the rest better
        err = reprojection_distances(rig, X, np.where(used[..., None], kp, 0.0))
        best_c = np.argmax(np.where(used, np.nan_to_num(err, nan=np.inf), -1.0), axis=0)
        best = np.full(K, np.inf)
        for c in range(C):  # leave camera c out for the keypoints it sees
            without = used.copy()
            without[c] = False
            _, w = solve(without)
            better = drop & used[c] & (w < best)
            best[better], best_c[better] = w[better], c
        k = np.flatnonzero(drop)
        assert used[best_c[k], k].all()  # every pass drops a view: the loop ends
        used[best_c[k], k] = False
        X, worst = solve(used)
    used &= (used.sum(axis=0) >= min_views)[None, :]
    return Triangulated(X, used, reprojection_distances(rig, X, kp))
