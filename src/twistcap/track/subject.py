"""Subject fitting from the silhouettes: how thick the person is.

Keypoints give lengths (:func:`twistcap.keypoints.initialise.fit_subject`) but not girth: a
muscular or heavy person's silhouette is wider than the default human's at any pose. Here the
girth factor of :func:`twistcap.body.proportions.thickened_model` is chosen by the silhouettes of
the first frames: the pose of each frame is fitted once with the unthickened model, then every
factor of a grid is scored by the mean silhouette IoU over those frames and cameras at those
poses, and the best one is kept (the grid's step is the resolution; a factor at the grid's end
is reported as such, since the best may lie beyond it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.proportions import thickened_model
from twistcap.camera import CameraRig
from twistcap.silhouette.views import CameraView, CroppedMask, iou
from twistcap.synth.raster import rasterize

if TYPE_CHECKING:
    from twistcap.track.icp import IcpOptions

GIRTH_GRID = tuple(np.round(np.arange(0.8, 1.501, 0.05), 2))


@dataclass(frozen=True)
class GirthFit:
    """The thickened model, its factor, and the mean IoU of every factor tried."""

    model: BodyModel
    girth: float
    scores: dict[float, float]
    at_grid_end: bool


def mean_iou(
    model: BodyModel, rig: CameraRig, frames: Sequence[tuple[Pose, Sequence[CameraView]]]
) -> float:
    """Mean silhouette IoU of ``model`` over the frames' poses and the cameras that see them."""
    scores = []
    for pose, views in frames:
        verts = model.vertices(pose)
        for cam, view in zip(rig, views, strict=True):
            if view.mask is None or view.contour is None:
                continue
            r = rasterize(cam, verts, model.mesh.faces, crop=True)
            scores.append(iou(CroppedMask(r.mask, r.origin, (cam.width, cam.height)), view.mask))
    if not scores:
        raise ValueError("no camera view with a silhouette to fit the girth to")
    return float(np.mean(scores))


def fit_girth(
    model: BodyModel,
    rig: CameraRig,
    frames: Sequence[tuple[Pose, Sequence[CameraView]]],
    grid: Sequence[float] = GIRTH_GRID,
) -> GirthFit:
    """The girth factor of ``grid`` whose thickened model overlaps the silhouettes of ``frames``
    (pose, views) best."""
    scores: dict[float, float] = {}
    for g in grid:
        scores[float(g)] = mean_iou(thickened_model(model, float(g)), rig, frames)
    best = max(scores, key=lambda g: scores[g])
    values: NDArray[np.float64] = np.asarray(list(scores))
    at_end = best in (float(values.min()), float(values.max()))
    return GirthFit(thickened_model(model, best), best, scores, at_end)


def fit_girth_to_source(
    model: BodyModel,
    rig: CameraRig,
    source: Any,
    start: Pose,
    icp: IcpOptions,
    n_frames: int,
    grid: Sequence[float] = GIRTH_GRID,
) -> GirthFit:
    """:func:`fit_girth` on the first ``n_frames`` frames of a frame source, their poses tracked
    from ``start`` with ``model`` itself (with the source's keypoints when it has them and
    ``icp.cues`` asks for them); frames without any match are left out."""
    from dataclasses import replace

    from twistcap.track.icp import NoCorrespondences, SilhouetteFitter

    kset = getattr(source, "keypoint_set", None)
    if kset is None and icp.cues != "silhouettes":
        icp = replace(icp, cues="silhouettes")
    fitter = SilhouetteFitter(model, rig, icp, kset)
    frames, pose = [], start
    try:
        for k in range(min(n_frames, len(source))):
            views = source.views(k)
            kp = source.keypoints(k) if kset is not None else None
            try:
                pose = fitter.fit([v.contour for v in views], pose, kp).pose
            except NoCorrespondences:
                continue  # nothing to fit in this frame
            frames.append((pose, views))
    finally:
        fitter.close()
    return fit_girth(model, rig, frames, grid)
