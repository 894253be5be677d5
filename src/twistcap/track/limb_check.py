"""Whether a limb is lost, from the images alone: after a frame's fit, one render per camera of
the fitted body (with each pixel's face, hence its segment) against the observed silhouette.

Two things show a lost limb, and both are measured:

* a limb the images do not hold: the share of its rendered pixels outside the silhouettes,
  summed over the cameras; above :data:`OUTSIDE_SHARE` the limb is declared lost;
* an image the model does not explain: per camera, the share of the silhouette that no part of
  the model covers and that lies farther than :data:`FAR_M` from it (at the body's depth), after
  an opening of :data:`OPENING_PX` (specks). A band along the outline is segmentation error,
  hair or clothing, not a limb: a real person's silhouette holds more than the model everywhere,
  while a lost limb's lies farther from where the model put it. Above :data:`UNEXPLAINED_SHARE`
  in a camera, the uncovered region is given to the limb whose root joint (shoulder or hip)
  projects nearest to any of its pixels (a missing limb's region begins at its root); a limb
  given the regions of :data:`MIN_CAMERAS` cameras or more is declared lost (an arm the model
  folded in front of the body while the images show it out to the side).

The shares were chosen before measuring any loss, from the default human in the studio: a
quarter of a limb outside the silhouettes is far more than the 1-2 px of a well-tracked outline,
and one forearm with its hand covers 3.6 to 9.5 % of the body's silhouette in the studio's
cameras at rest, and 3 % is below the least of those. :data:`FAR_M` comes from the example
recording: there the hair, the clothes and the model's thinner neck and shoulders leave a band
of uncovered silhouette along the whole outline of well-tracked frames, enough for the share
alone to declare an arm lost, and the band lies within a few centimetres of the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.skinning import skin_vertices
from twistcap.camera import Camera, CameraRig
from twistcap.render.raster import rasterize
from twistcap.silhouette.views import CameraView, CroppedMask, distance_to_zeros, iou
from twistcap.track.limbs import Limb

Array = NDArray[np.float64]

OUTSIDE_SHARE = 0.25
UNEXPLAINED_SHARE = 0.03
FAR_M = 0.03  # uncovered silhouette nearer the model than this is its outline's, not a limb
OPENING_PX = 3
MIN_CAMERAS = 2
MAX_PIXELS = 4000  # of an uncovered region, sampled to find the limb nearest to it
_OPENING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * OPENING_PX + 1, 2 * OPENING_PX + 1))


@dataclass(frozen=True)
class LimbCheck:
    """One frame's check: ``iou`` ``(C,)`` per camera (NaN without a silhouette),
    ``outside_share`` ``(L,)`` per limb, ``unexplained_share`` ``(C,)`` per camera (NaN without
    a silhouette), the limbs declared ``lost``, and ``model_px`` the body's rendered mask in
    every camera (those that sat the frame out too: the next frame's view check compares
    with it)."""

    iou: Array
    outside_share: Array
    unexplained_share: Array
    lost: tuple[str, ...]
    model_px: tuple[CroppedMask, ...]


def _uncovered(mask: CroppedMask, model_px: CroppedMask,
               far_px: float) -> tuple[float, Array | None]:  # fmt: skip
    """The share of ``mask`` that no model pixel covers and that lies farther than ``far_px``
    from every model pixel (after the opening), and those pixels ``(P, 2)`` (``None`` when
    there are none)."""
    bits = mask.bits
    if bits.size == 0 or not bits.any():
        return 0.0, None
    far_px = min(far_px, float(np.hypot(*bits.shape)))  # a body at or behind the camera
    m = int(np.ceil(far_px)) + 1  # model pixels this far outside the mask's box count too
    (x0, y0), (h, w) = mask.origin, bits.shape
    covered = model_px.region((x0 - m, y0 - m), (h + 2 * m, w + 2 * m))
    far = distance_to_zeros(~covered)[m : m + h, m : m + w] > far_px
    opened = cv2.morphologyEx((bits & far).astype(np.uint8), cv2.MORPH_OPEN, _OPENING)
    ys, xs = np.nonzero(opened)
    if xs.size == 0:
        return 0.0, None
    pixels = np.c_[xs + x0, ys + y0].astype(np.float64)
    return float(xs.size / bits.sum()), pixels


def _px_per_m(cam: Camera, point_world: Array) -> float:
    """Pixels per metre at ``point_world``'s depth in ``cam`` (the focal length over depth)."""
    depth = float((cam.R_cam_world @ point_world + cam.t_cam_world)[2])
    return float(cam.K[0, 0]) / max(depth, 1e-6)


def _nearest_root(roots_px: Array, uncovered_px: Array) -> int:
    """The limb whose root joint's projection comes nearest to any uncovered pixel: a missing
    limb's region begins at its shoulder or hip."""
    step = max(1, len(uncovered_px) // MAX_PIXELS)  # a sample is enough for the nearest
    sample = uncovered_px[::step]
    d = np.linalg.norm(sample[None, :, :] - roots_px[:, None, :], axis=2).min(axis=1)
    return int(np.argmin(d))


def check_limbs(model: BodyModel, rig: CameraRig, pose: Pose, views: Sequence[CameraView],
                limbs: Sequence[Limb], posed: tuple[Any, Array] | None = None) -> LimbCheck:  # fmt: skip
    """Render ``pose`` in every camera and check each limb against ``views`` (see the module
    docstring); ``posed`` is the pose's kinematics and skinned vertices when the caller has
    them."""
    faces = model.mesh.faces
    face_segment = model.mesh.dominant_segment[faces[:, 0]]
    if posed is None:
        kin = model.kinematics(pose)
        posed = (kin, skin_vertices(kin, model.mesh))
    kin, verts = posed
    roots = np.array([kin.centres_world[np.flatnonzero(limb.segments)[0]] for limb in limbs])
    C, L = len(rig), len(limbs)
    ious, unexplained = np.full(C, np.nan), np.full(C, np.nan)
    outside, total, votes = np.zeros(L), np.zeros(L), np.zeros(L, np.int64)
    rendered = []
    for c, (cam, view) in enumerate(zip(rig, views, strict=True)):
        mask = view.mask
        size = (cam.width, cam.height) if mask is None else mask.image_size
        r = rasterize(cam, verts, faces, crop=True)
        model_px = CroppedMask(r.face >= 0, r.origin, size)
        rendered.append(model_px)
        if view.contour is None or mask is None:
            continue
        seen_px = view.seen(model_px)  # what another person hides, no image can deny
        ious[c] = iou(seen_px, view.seen(mask))
        seen = seen_px.bits[model_px.bits]
        seg = face_segment[r.face[model_px.bits]][seen]
        off = ~mask.region(r.origin, r.face.shape)[model_px.bits][seen]
        for i, limb in enumerate(limbs):
            on_limb = limb.segments[seg]
            total[i] += on_limb.sum()
            outside[i] += (on_limb & off).sum()
        far_px = FAR_M * _px_per_m(cam, kin.centres_world[0])
        unexplained[c], uncovered = _uncovered(mask, model_px, far_px)
        if L and uncovered is not None and unexplained[c] > UNEXPLAINED_SHARE:
            votes[_nearest_root(cam.project(roots)[0], uncovered)] += 1
    share = np.divide(outside, total, out=np.zeros_like(outside), where=total > 0)
    lost = tuple(limb.name for i, limb in enumerate(limbs)
                 if share[i] > OUTSIDE_SHARE or votes[i] >= MIN_CAMERAS)  # fmt: skip
    return LimbCheck(ious, share, unexplained, lost, tuple(rendered))
