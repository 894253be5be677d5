"""Subject fitting from the silhouettes: how thick the person is, and how tall and long-limbed.

Keypoints give lengths (:func:`twistcap.keypoints.initialise.fit_subject`) but not girth: a
muscular or heavy person's silhouette is wider than the default human's at any pose. Here the
girth factor of :func:`twistcap.body.proportions.thickened_model` is chosen by the silhouettes of
the first frames: the pose of each frame is fitted once with the unthickened model, then every
factor of a grid is scored by the mean silhouette IoU over those frames and cameras at those
poses, and the best one is kept (the grid's step is the resolution; a factor at the grid's end
is reported as such, since the best may lie beyond it).

Lengths (:func:`fit_lengths_to_source`) cannot be scored that way: poses fitted with a body of
the wrong size bend to make up for it, and at those poses the right size scores barely better
(about one 1 % step per refit). So every candidate size, an overall scale and a limb-length
factor (:func:`twistcap.body.proportions.scaled_model`), is tracked over the first frames itself
and scored by the mean IoU it reaches, on a coarse grid and then on a finer one around the best
(the two factors trade off against each other, so they are searched together).

What makes a silhouette wider than the body is not the size, and a candidate must not be scored
as if it were: the segmentation's grow (a pixel offset of the whole outline) and the clothing
and flesh (a thickness of the limbs and torso, which leaves the head and hands bare). The
contour offset measured on all matches mixes the two; scored at it, a clothed person's
silhouettes ask for a smaller body with longer limbs, whose smaller head and hands make up for
the grow that the bare head and hands do not have. So the candidates are scored at the grow
measured on the head alone (:func:`head_grow_px`) and at the girth that suits them
(:func:`best_girth`). Both are measured with the input body, and over the fine grid every
candidate has its own girth. A head of another size than the person's reads as a grow too,
which holds the fit back towards the input body's size, as the contour offset of all matches
did; measuring the grow again with the coarse grid's best body changed no fitted factor on the
cases of tests/test_keypoints.py and tests/test_lengths_fit.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.proportions import head_vertices, scaled_model, thickened_model
from twistcap.camera import CameraRig
from twistcap.render.raster import rasterize
from twistcap.silhouette.views import CameraView, CroppedMask, grown_iou
from twistcap.sources.base import FrameSource, source_keypoints

if TYPE_CHECKING:
    from twistcap.track.icp import IcpOptions

GIRTH_GRID = tuple(np.round(np.arange(0.8, 1.501, 0.05), 2))
LENGTH_GRID = (0.90, 0.95, 1.0, 1.05, 1.10)  # overall scale and limb factor, the coarse grid
LENGTH_FINE_STEP = 0.02  # then the best's neighbours at this step


@dataclass(frozen=True)
class GirthFit:
    """The thickened model, its factor, and the mean IoU of every factor tried."""

    model: BodyModel
    girth: float
    scores: dict[float, float]
    at_grid_end: bool


def mean_iou(
    model: BodyModel,
    rig: CameraRig,
    frames: Sequence[tuple[Pose, Sequence[CameraView]]],
    grow_px: float = 0.0,
) -> float:
    """Mean silhouette IoU of ``model`` over the frames' poses and the cameras that see them,
    the model's silhouettes grown by ``grow_px`` (shrunk if negative; a fraction blends the two
    whole radii, :func:`twistcap.silhouette.views.grown_iou`): the contour offset the
    segmentation is known to have (:mod:`twistcap.track.contour_offset`), so that a grown or
    shrunk segmentation does not ask for a larger or smaller body."""
    scores = []
    for pose, views in frames:
        verts = model.vertices(pose)
        for cam, view in zip(rig, views, strict=True):
            if view.mask is None or view.contour is None:
                continue
            r = rasterize(cam, verts, model.mesh.faces, crop=True)
            rendered = CroppedMask(r.mask, r.origin, (cam.width, cam.height))
            scores.append(grown_iou(rendered, view.mask, grow_px, view.hidden))
    if not scores:
        raise ValueError("no camera view with a silhouette to fit the body to")
    return float(np.mean(scores))


def fit_girth(
    model: BodyModel,
    rig: CameraRig,
    frames: Sequence[tuple[Pose, Sequence[CameraView]]],
    grid: Sequence[float] = GIRTH_GRID,
    grow_px: float = 0.0,
) -> GirthFit:
    """The girth factor of ``grid`` whose thickened model overlaps the silhouettes of ``frames``
    (pose, views) best, its silhouettes grown by ``grow_px`` (see :func:`mean_iou`)."""
    scores: dict[float, float] = {}
    for g in grid:
        scores[float(g)] = mean_iou(thickened_model(model, float(g)), rig, frames, grow_px)
    best = max(scores, key=lambda g: scores[g])
    values: NDArray[np.float64] = np.asarray(list(scores))
    at_end = best in (float(values.min()), float(values.max()))
    return GirthFit(thickened_model(model, best), best, scores, at_end)


def best_girth(
    model: BodyModel,
    rig: CameraRig,
    frames: Sequence[tuple[Pose, Sequence[CameraView]]],
    grow_px: float = 0.0,
    start: float = 1.0,
) -> tuple[float, float]:
    """The girth factor of :data:`GIRTH_GRID` whose thickened model overlaps the silhouettes of
    ``frames`` best (:func:`mean_iou` with ``grow_px``), and that IoU: :func:`fit_girth`'s
    factor found by walking from the grid's factor nearest ``start`` to the better neighbour
    until neither is better (the IoU has one peak in the girth), in a few scores."""
    values = [float(g) for g in GIRTH_GRID]
    scores: dict[int, float] = {}

    def score(i: int) -> float:
        if i not in scores:
            scores[i] = mean_iou(thickened_model(model, values[i]), rig, frames, grow_px)
        return scores[i]

    i = int(np.argmin([abs(g - start) for g in values]))
    while True:
        better = [j for j in (i - 1, i + 1) if 0 <= j < len(values) and score(j) > score(i)]
        if not better:
            return values[i], score(i)
        i = max(better, key=score)


def head_grow_px(
    model: BodyModel, rig: CameraRig, source: FrameSource, start: Pose, icp: IcpOptions,
    n_frames: int,
) -> float:  # fmt: skip
    """The segmentation's own grow of the silhouettes (px): the contour offset of the first
    ``n_frames`` frames measured on the head's matches only (:func:`head_vertices`), which no
    clothes cover; 0 when it does not settle (see :mod:`twistcap.track.contour_offset`)."""
    from twistcap.track.contour_offset import fit_contour_offset_to_source

    fit = fit_contour_offset_to_source(model, rig, source, start,
                                       replace(icp, contour_offset_px=0.0), n_frames,
                                       at=head_vertices(model))  # fmt: skip
    return fit.offset_px


def fit_girth_to_source(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    start: Pose,
    icp: IcpOptions,
    n_frames: int,
    grid: Sequence[float] = GIRTH_GRID,
    grow_px: float | None = None,
) -> GirthFit:
    """:func:`fit_girth` on the first ``n_frames`` frames of a frame source, their poses tracked
    from ``start`` with ``model`` itself (with the source's keypoints when it has them and
    ``icp.cues`` asks for them); frames without any match are left out. The silhouettes are
    compared with the model's grown by the segmentation's grow ``grow_px``, by default the
    head's (:func:`head_grow_px`), not by ``icp.contour_offset_px``: that offset holds the
    clothes' thickness, which is the girth's to take."""
    frames = tracked_frames(model, rig, source, start, icp, n_frames)
    if grow_px is None:
        grow_px = head_grow_px(model, rig, source, start, icp, n_frames)
    return fit_girth(model, rig, frames, grid, grow_px)


def tracked_frames(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    start: Pose,
    icp: IcpOptions,
    n_frames: int,
) -> list[tuple[Pose, Sequence[CameraView]]]:
    """The first ``n_frames`` frames of a frame source with their poses tracked from ``start``
    with ``model`` (with the source's keypoints when it has them and ``icp.cues`` asks for
    them); frames without any match are left out."""
    return [(p, v) for _, p, v in track_first_frames(model, rig, source, start, icp, n_frames)]


def track_first_frames(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    start: Pose,
    icp: IcpOptions,
    n_frames: int,
) -> list[tuple[int, Pose, Sequence[CameraView]]]:
    """As :func:`tracked_frames`, each fitted frame with its index in the source."""
    from twistcap.track.icp import NoCorrespondences, SilhouetteFitter

    kset = getattr(source, "keypoint_set", None)
    fitter = SilhouetteFitter(model, rig, icp, kset)
    frames, pose = [], start
    try:
        for k in range(min(n_frames, len(source))):
            views = source.views(k)
            kp = source_keypoints(source, k, len(rig))
            try:
                pose = fitter.fit([v.contour for v in views], pose, kp).pose
            except NoCorrespondences:
                continue  # nothing to fit in this frame
            frames.append((k, pose, views))
    finally:
        fitter.close()
    return frames


@dataclass(frozen=True)
class LengthFit:
    """The rescaled model, its overall scale and limb factor (relative to the input model), the
    mean IoU of every candidate tried (``(overall, limbs)``), whether a factor lies at or
    beyond the coarse grid's ends (the fine step may go one step past them; the truth may lie
    farther), and what the candidates were scored at: the best's girth (the model keeps its
    own) and the head's grow (see the module docstring)."""

    model: BodyModel
    overall: float
    limbs: float
    scores: dict[tuple[float, float], float]
    at_grid_end: bool
    girth: float = 1.0
    grow_px: float = 0.0


def fit_lengths_to_source(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    start: Pose,
    icp: IcpOptions,
    n_frames: int,
    grid: Sequence[float] = LENGTH_GRID,
    fine_step: float = LENGTH_FINE_STEP,
    grow_px: float | None = None,
) -> LengthFit:
    """The ``(overall, limbs)`` factors whose model, tracked over the first ``n_frames`` frames
    of ``source`` from ``start``, overlaps their silhouettes best: every pair of ``grid``, then
    the best pair's neighbours ``fine_step`` away. Costs ``(len(grid)^2 + 9) n_frames`` frame
    fits (the input body's are candidate 1, 1's) and the head grow's rounds (see
    :func:`head_grow_px`). Every candidate starts from ``start`` as it is: a limb factor moves
    the feet (scaled_model keeps the pelvis), and the fit makes up for it.
    Candidates are tracked with ``icp``'s contour offset and scored at the segmentation's grow
    ``grow_px`` (by default the head's) and a girth (see the module docstring), over the frames
    they could fit; ``ValueError`` when none could."""
    values = sorted(float(g) for g in grid)
    if not values or any(not g > 0 for g in values) or not fine_step > 0:
        raise ValueError(
            f"the length grid must hold positive factors and the fine step be positive, got "
            f"{list(grid)} and {fine_step}"
        )
    scene = (rig, source, start, icp, n_frames)
    grow = head_grow_px(model, *scene) if grow_px is None else grow_px
    first = tracked_frames(model, *scene)
    g0 = best_girth(model, rig, first, grow)[0] if first else 1.0

    def candidate(key: tuple[float, float], walk: bool) -> tuple[float, float]:
        m = scaled_model(model, *key)
        frames = first if key == (1.0, 1.0) else tracked_frames(m, *scene)  # 1, 1: the input
        return _candidate(m, rig, frames, grow, g0, walk)

    scores = {(o, f): candidate((o, f), walk=False)[1] for o in values for f in values}
    coarse = max(scores, key=lambda k: scores[k])
    if not np.isfinite(scores[coarse]):
        raise ValueError(
            f"no frame of the first {n_frames} could be fitted with any candidate size"
        )
    neighbours = [
        (round(coarse[0] + i * fine_step, 6), round(coarse[1] + j * fine_step, 6))
        for i in (-1, 0, 1) for j in (-1, 0, 1)
        if coarse[0] + i * fine_step > 0 and coarse[1] + j * fine_step > 0
    ]  # fmt: skip
    fine = {key: candidate(key, walk=True) for key in neighbours}
    best = max(fine, key=lambda k: fine[k][1])
    scores.update({k: v[1] for k, v in fine.items()})
    lo, hi = values[0] + 1e-9, values[-1] - 1e-9
    return LengthFit(
        scaled_model(model, best[0], best[1]), best[0], best[1], scores,
        any(not lo < x < hi for x in best), fine[best][0], grow,
    )  # fmt: skip


def _candidate(
    model: BodyModel,
    rig: CameraRig,
    frames: Sequence[tuple[Pose, Sequence[CameraView]]],
    grow_px: float,
    girth: float,
    walk: bool,
) -> tuple[float, float]:
    """A candidate body's girth and mean IoU over the frames tracked with it, at ``grow_px``:
    at ``girth`` or, with ``walk``, at the best girth walked from it (:func:`best_girth`);
    -inf when no frame could be fitted."""
    if not frames:
        return girth, float("-inf")
    if walk:
        return best_girth(model, rig, frames, grow_px, girth)
    return girth, mean_iou(thickened_model(model, girth), rig, frames, grow_px)
