"""The studio with a second person in the scene, seen by a one-person segmentation.

Both bodies are rendered together, so each hides the other where it is nearer the camera. A
segmentation that sees one person per image (MediaPipe's) gives each camera the silhouette of
one of them; here it is the one with more pixels in that view, the most prominent person, as
such a detector tends to keep. When the second person walks between a camera and the subject,
that camera's silhouette is hers. ``shows_other`` says, per frame and camera, whose silhouette
the studio gave: the ground truth of which views are someone else's.

With ``chosen=True`` the segmentation is told who the subject is, as a run that chooses its
subject and paints the others over before segmenting: every camera's silhouette is the
subject's visible part, and the second person's pixels are the view's hidden region.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap import lie
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.poses import walk_pose
from twistcap.camera import CameraRig
from twistcap.render.raster import rasterize
from twistcap.silhouette.views import CroppedMask
from twistcap.sources.studio import StudioSource

WALK_M_PER_FRAME = 1.4 / 60.0  # a walking pace at the studio's 60 frames/s


class TwoPeopleStudio(StudioSource):
    """The studio's frames of ``model`` at ``poses`` (the subject, whose truth :meth:`truth`
    gives) with ``other`` at ``other_poses`` in the same scene (see the module docstring)."""

    def __init__(
        self,
        model: BodyModel,
        rig: CameraRig,
        poses: Sequence[Pose],
        other: BodyModel,
        other_poses: Sequence[Pose],
        chosen: bool = False,
    ) -> None:
        if len(other_poses) != len(poses):
            raise ValueError(f"{len(other_poses)} poses of the second person for {len(poses)} "
                             "frames of the subject")  # fmt: skip
        super().__init__(model, rig, poses)
        self.other, self.other_poses = other, list(other_poses)
        self.chosen = chosen
        self._memo: tuple[int, Any] | None = None

    def _rendered(
        self, k: int
    ) -> tuple[list[CroppedMask], NDArray[np.bool_], list[CroppedMask | None]]:
        memo = self._memo  # views() asks for the masks and the hidden regions of one frame
        if memo is not None and memo[0] == k:
            return memo[1]
        subject_v = self.model.vertices(self.poses[k])
        verts = np.vstack([subject_v, self.other.vertices(self.other_poses[k])])
        faces = np.vstack([self.model.mesh.faces, self.other.mesh.faces + len(subject_v)])
        n_subject = len(self.model.mesh.faces)
        masks, other_shown, hidden = [], [], []
        for cam in self.rig:
            r = rasterize(cam, verts, faces, crop=True)
            subject = (r.face >= 0) & (r.face < n_subject)
            other = r.face >= n_subject
            pick = bool(other.sum() > subject.sum()) and not self.chosen
            size = (cam.width, cam.height)
            masks.append(CroppedMask(other if pick else subject, r.origin, size).tight())
            other_shown.append(pick)
            hidden.append(CroppedMask(other, r.origin, size).tight() if self.chosen else None)
        out = (masks, np.array(other_shown), hidden)
        self._memo = (k, out)
        return out

    def render(self, k: int) -> list[CroppedMask]:
        return self._rendered(k)[0]

    def hidden(self, k: int) -> list[CroppedMask | None]:
        return self._rendered(k)[2]

    def shows_other(self) -> NDArray[np.bool_]:
        """``(N, C)`` whether frame k's silhouette in camera c is the second person's."""
        return np.array([self._rendered(k)[1] for k in range(len(self))])


def passer_by(model: BodyModel, frames: int, start_xy_m: Sequence[float],
              end_xy_m: Sequence[float]) -> list[Pose]:  # fmt: skip
    """``frames`` poses of ``model`` mid-stride, moving in a straight line from ``start_xy_m``
    to ``end_xy_m`` on the floor and facing the way it goes."""
    start, end = np.asarray(start_xy_m, float), np.asarray(end_xy_m, float)
    heading = np.arctan2(*(end - start)[::-1])
    base = walk_pose(model)
    turn = lie.so3_exp([0.0, 0.0, heading + np.pi / 2])  # the rest pose faces -y
    out = []
    for t in np.linspace(0.0, 1.0, frames):
        root = base.root.copy()
        root[:3, :3] = turn @ root[:3, :3]
        root[:2, 3] = start + t * (end - start)
        out.append(Pose(root, base.rotations, base.angles))
    return out


def passer_by_scene(model: BodyModel, frames: int) -> tuple[list[Pose], BodyModel, list[Pose]]:
    """The studio's two-person scene: ``model`` doing the fast arm rotations on the spot, and
    a second person, shorter (0.85), longer-limbed (1.05) and thicker (1.2), walking across the
    studio at 1.4 m/s (60 frames/s), 1.3 m in front of the subject on the side of the ring's
    first camera, and passing it at the middle frame: the subject's poses, the second
    person's body and poses."""
    from twistcap.body.proportions import scaled_model, thickened_model
    from twistcap.synth.motions import fast_arm_rotations

    other = thickened_model(scaled_model(model, 0.85, 1.05), 1.2)
    half_m = 0.5 * frames * WALK_M_PER_FRAME
    walk = passer_by(other, frames, (-half_m, -1.3), (half_m, -1.3))
    return fast_arm_rotations(model, frames), other, walk


def view_counts(
    shown: NDArray[np.bool_], sat_out: dict[str, dict[str, str]], cameras: Sequence[str]
) -> tuple[int, int]:
    """From a run of a :class:`TwoPeopleStudio` (``shown``: :meth:`~TwoPeopleStudio.shows_other`,
    ``sat_out``: the summary's ``cameras_sat_out``): the views of the second person the fit
    used, and the subject's views that sat out."""
    out = np.zeros(shown.shape, dtype=bool)
    for frame, notes in sat_out.items():
        for cam in notes:
            if cam in cameras:
                out[int(frame), list(cameras).index(cam)] = True
    return int((shown & ~out).sum()), int((~shown & out).sum())
