"""How far the segmentation grows or shrinks the silhouettes, measured from the first frames.

A background subtraction with a loose threshold, a shadow or a morphological closing grows every
silhouette by a pixel or two; a tight threshold shrinks it. The model cannot follow: it keeps its
girth, so a grown silhouette leaves its outline inside the contour everywhere, the limbs' inner
contours vanish where the gap to the body closes, and a shrunk one pulls the model thin. Such a
bias is one number for the whole recording (in pixels, nearly the same on every body part and in
every camera), so it is measured once and the contours are moved back by it
(:meth:`twistcap.silhouette.correspondences.ContourIndex.moved_inward`, through
``IcpOptions.contour_offset_px``).

The measure: the first frames are tracked; at each fitted pose every contour match (as the
tracker makes it, in every camera, forward and backward) gives the signed distance from the
model's outline point to its image contour pixel along the contour's inward normal; the median
of those is how far the contours lie inside (positive) or outside (negative) the model's outline
(why the backward matches are in it: :func:`signed_distances`). The offset is moved by
that much (the contours moved in by ``o`` add ``o`` to every distance) and the frames are
tracked again, until a round moves it by less than ``tol_px`` (then it has settled).

An offset that keeps moving, or goes beyond ``LIMIT_PX``, is not a segmentation's bias: views
that disagree (a wrong calibration) or silhouettes that hold more than the body leave every
round with contours outside the model, whatever the offset. The fit then gives 0 (the contours
as segmented) and says it did not settle; the callers may refine the cameras and fit again.
A body of the wrong girth reads as an offset too, which is the correction the matches need, but
not a fit of the body (see :mod:`twistcap.track.subject`). The tolerance, the rounds and the
limit were fixed after one probe of this fit on the studio's first frames, not tuned.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import CameraRig
from twistcap.silhouette.correspondences import ContourIndex
from twistcap.silhouette.views import CameraView
from twistcap.sources.base import FrameSource

if TYPE_CHECKING:
    from twistcap.track.icp import IcpOptions

MAX_ROUNDS = 6  # track-and-measure rounds
TOL_PX = 0.1  # a round that moves the offset by less than this has settled it
LIMIT_PX = 6.0  # a larger offset is not a segmentation bias


@dataclass(frozen=True)
class ContourOffsetFit:
    """The offset after each round (px, positive: the contours are moved into their
    silhouettes), whether it settled (a round moved it by less than the tolerance, within
    ``LIMIT_PX``), the frames used and the matches measured in the last round. ``offset_px`` is
    the last round's offset when it settled and 0 when not: views that disagree (a wrong
    calibration) keep moving it, since no offset makes their contours agree with one body."""

    rounds_px: tuple[float, ...]
    settled: bool
    frames: int
    matches: int

    @property
    def offset_px(self) -> float:
        return self.rounds_px[-1] if self.settled and self.rounds_px else 0.0

    def summary(self) -> dict[str, Any]:
        """What a run's settings record of the fit."""
        return {"offset_px": self.offset_px, "settled": self.settled,
                "rounds_px": list(self.rounds_px), "frames": self.frames,
                "matches": self.matches}  # fmt: skip

    def message(self, refine_hint: str = "") -> str:
        """One line for the terminal (``refine_hint``: how the user turns the camera
        refinement on, if it is not)."""
        n = len(self.rounds_px)
        if not self.matches:
            return (
                f"no contour match in {self.frames} tracked frame(s) to measure the contour "
                "offset from: the contours are used as segmented"
            )
        if self.settled:
            way = "in" if self.offset_px >= 0 else "out"
            return f"contour offset {self.offset_px:+.2f} px (the contours moved {way}; {n} rounds)"
        seen = ", ".join(f"{x:+.2f}" for x in self.rounds_px)
        hint = f": {refine_hint}" if refine_hint else ""
        return (
            f"the contour offset did not settle ({seen} px over {n} rounds): the contours are "
            f"used as segmented; views that disagree do this (a wrong calibration{hint}), and so "
            "do silhouettes that hold more than the body (shadows, loose clothes, objects)"
        )


def signed_distances(
    model: BodyModel,
    rig: CameraRig,
    frames: Sequence[tuple[Pose, Sequence[CameraView]]],
    icp: IcpOptions,
    at: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """``(K,)`` over every contour match of ``frames`` (pose, views) (at the model's vertices
    ``at`` only, when given: ``(V,)``), rendered and matched as
    the tracker does with ``icp`` (its offset applied to the contours, its outline scale,
    culling and match options): the distance in pixels from the model's outline point to its
    image contour pixel along the contour's inward normal (positive: the contour lies inside
    the model's outline). Matches at contour pixels without a tangent are left out.

    The backward matches start from contour pixels outside the model, so their distances are
    negative by selection, and they pull the median outward where the silhouettes hold more than
    the body (blobs). They are kept because they are what tells views that disagree: through a
    calibration a fraction of a degree off, the offset from all matches keeps growing and does
    not settle, while the forward matches alone settle near zero and would hide it
    (tests/test_contour_offset.py checks the first)."""
    from twistcap.track.icp import SilhouetteFitter

    fitter = SilhouetteFitter(model, rig, replace(icp, threads=1, cues="silhouettes"))
    out = []
    for pose, views in frames:
        verts = model.vertices(pose)
        for c, view in enumerate(views):
            if view.contour is None:
                continue
            contour: ContourIndex = view.contour.moved_inward(icp.contour_offset_px)
            m = fitter.matches_in(c, verts, contour)
            t = m.tangents
            has = np.any(t != 0.0, axis=1)
            if at is not None:
                has &= at[m.vertex]
            if not has.any():
                continue
            px, _ = rig[c].project(verts[m.vertex[has]])
            inward = np.stack([t[has, 1], -t[has, 0]], axis=1)
            out.append(np.sum((m.pixels[has] - px) * inward, axis=1))
    fitter.close()
    return np.concatenate(out) if out else np.zeros(0)


def fit_contour_offset_to_source(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    start: Pose,
    icp: IcpOptions,
    n_frames: int,
    max_rounds: int = MAX_ROUNDS,
    tol_px: float = TOL_PX,
    at: NDArray[np.bool_] | None = None,
) -> ContourOffsetFit:
    """The contour offset that leaves the matches of the first ``n_frames`` frames of
    ``source`` (tracked from ``start`` with ``model``) unbiased, starting from
    ``icp.contour_offset_px`` (see the module docstring and :class:`ContourOffsetFit`; not
    settled, and no offset, when no frame gives a match). With ``at`` ``(V,)``, only the
    matches at those vertices are measured (:func:`signed_distances`)."""
    from twistcap.track.subject import tracked_frames

    if max_rounds < 1:
        raise ValueError(f"the contour offset fit needs at least one round, got {max_rounds}")
    offset = float(icp.contour_offset_px)
    history: list[float] = []
    settled = False
    n_frames_used = n_matches = 0
    for _ in range(max_rounds):
        opts = replace(icp, contour_offset_px=offset)
        frames = tracked_frames(model, rig, source, start, opts, n_frames)
        s = signed_distances(model, rig, frames, opts, at)
        if s.size == 0:  # nothing to measure: the contours as segmented
            return ContourOffsetFit(tuple(history), False, len(frames), 0)
        step = -float(np.median(s))  # moving the contours in by o adds o to every distance
        offset += step
        history.append(round(offset, 4))
        n_frames_used, n_matches = len(frames), int(s.size)
        if abs(offset) > LIMIT_PX:
            break
        if abs(step) < tol_px:
            settled = True
            break
    return ContourOffsetFit(tuple(history), settled, n_frames_used, n_matches)
