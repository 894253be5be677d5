"""The synthetic studio as a frame source: a motion of a body model rendered as exact silhouettes
in every camera of a rig, with the named noises of :mod:`twistcap.synth.noise` applied to the
masks, and the ground truth of every frame.

The silhouettes are rendered when a frame is asked for, as crops with their contour search trees
(about 2 MB per frame with 8 cameras at 1000 x 1000), and the last :data:`VIEW_CACHE_FRAMES`
frames are kept (the tracker asks for a frame more than once: to fit it and to measure it; the
preparation goes over its first frames several times), so that a run's memory does not grow with
its length. Mask noise for frame ``k`` and camera ``c`` draws from a generator seeded by
``(seed, k, c)``, so a frame's views do not depend on the order in which frames are visited (a
resumed run sees the same silhouettes).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from twistcap.body.anatomy import anatomy_of
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import CameraRig
from twistcap.render.raster import rasterize
from twistcap.silhouette.views import CameraView, CroppedMask, observe
from twistcap.sources.truth import GroundTruth
from twistcap.synth.noise import NoiseSpec, blobs_and_holes, erode_dilate

Image = NDArray[np.uint8]

VIEW_CACHE_FRAMES = 12


class Surface(Protocol):
    """What the studio renders when it is not ``model`` itself (:mod:`twistcap.synth.surface`)."""

    faces: NDArray[np.int64]

    def vertices(self, k: int) -> NDArray[np.float64]: ...


class StudioSource:
    """Silhouettes of ``poses`` of ``model`` seen by ``rig`` (the true calibration), with the
    mask noises of ``noise`` (``mask_px``, ``blobs``, ``holes``). With ``surface``, that is what
    is rendered (its frames are the poses'), and ``model`` gives the truth only."""

    def __init__(
        self,
        model: BodyModel,
        rig: CameraRig,
        poses: Sequence[Pose],
        noise: NoiseSpec | None = None,
        surface: Surface | None = None,
    ) -> None:
        if len(poses) == 0:
            raise ValueError("the studio needs at least one pose")
        self.model = model
        self.rig = rig
        self.poses = list(poses)
        self.noise = noise or NoiseSpec()
        self.surface = surface
        self._views: OrderedDict[int, list[CameraView]] = OrderedDict()
        self._lock = threading.Lock()  # frames are read ahead in another thread

    def __len__(self) -> int:
        return len(self.poses)

    def render(self, k: int) -> list[CroppedMask]:
        """Frame ``k``'s exact silhouettes, before noise."""
        if self.surface is None:
            verts, faces = self.model.vertices(self.poses[k]), self.model.mesh.faces
        else:
            verts, faces = self.surface.vertices(k), self.surface.faces
        out = []
        for cam in self.rig:
            r = rasterize(cam, verts, faces, crop=True)
            out.append(CroppedMask(r.mask, r.origin, (cam.width, cam.height)))
        return out

    def hidden(self, k: int) -> list[CroppedMask | None]:
        """Frame ``k``'s pixels per camera where someone else hides the subject (none here)."""
        return [None] * len(self.rig)

    def _noisy(self, m: CroppedMask, k: int, c: int) -> CroppedMask:
        n = self.noise
        if n.mask_px == 0 and n.blobs == 0 and n.holes == 0:
            return m
        # work on the crop grown by what the noise can reach, clipped to the image
        W, H = m.image_size
        reach = abs(n.mask_px) + int(np.ceil(4 * n.blob_radius_px)) + 2
        if m.bits.size == 0:
            return m
        u0, v0 = max(0, m.origin[0] - reach), max(0, m.origin[1] - reach)
        h, w = m.bits.shape
        u1, v1 = min(W, m.origin[0] + w + reach), min(H, m.origin[1] + h + reach)
        win = np.zeros((v1 - v0, u1 - u0), dtype=bool)
        du, dv = m.origin[0] - u0, m.origin[1] - v0
        win[dv : dv + h, du : du + w] = m.bits
        if n.mask_px:
            win = erode_dilate(win, n.mask_px)
        if n.blobs or n.holes:
            rng = np.random.default_rng([n.seed, k, c])
            win = blobs_and_holes(win, rng, n.blobs, n.holes, n.blob_radius_px)
        return CroppedMask(win, (u0, v0), (W, H)).tight()

    def views(self, k: int) -> list[CameraView]:
        if not 0 <= k < len(self.poses):
            raise IndexError(f"frame {k} is outside the sequence (0..{len(self.poses) - 1})")
        with self._lock:
            if k in self._views:
                self._views.move_to_end(k)
                return self._views[k]
        hidden = self.hidden(k)
        views = [observe(self._noisy(m, k, c), hidden=h)
                 for c, (m, h) in enumerate(zip(self.render(k), hidden, strict=True))]  # fmt: skip
        with self._lock:
            self._views[k] = views
            while len(self._views) > VIEW_CACHE_FRAMES:
                self._views.popitem(last=False)
        return views

    def image(self, k: int, c: int) -> Image | None:
        return None

    def truth(self) -> GroundTruth:
        """Joint centres, segment rotations and anatomical angles of every frame (the rendered
        model's)."""
        N, J = len(self.poses), self.model.skeleton.n_joints
        centres, rotations = np.empty((N, J, 3)), np.empty((N, J, 3, 3))
        for k, pose in enumerate(self.poses):  # one kinematics at a time: a long run's memory
            kin = self.model.kinematics(pose)
            centres[k], rotations[k] = kin.centres_world, kin.G_world_segment[:, :3, :3]
        return GroundTruth(centres, rotations, anatomy_of(self.model).angles(self.poses)[0])


class SimulatedDetector:
    """A 2D keypoint detector for the studio: the projections of ``model``'s keypoint model
    points (:func:`twistcap.keypoints.sets.keypoint_points`, MediaPipe Pose's set) at each true
    pose, with Gaussian pixel noise of ``sigma_px`` and each detection dropped with probability
    ``dropout`` (confidence 0); kept ones have confidence ``confidence``. Noise for frame ``k``
    and camera ``c`` draws from a generator seeded by ``(seed, k, c)``.

    It is kinder than a real detector: its keypoints are the model's own points (a real
    detector's shoulders sit above the joint) and it never swaps left and right."""

    def __init__(
        self,
        model: BodyModel,
        rig: CameraRig,
        poses: Sequence[Pose],
        sigma_px: float = 5.0,
        dropout: float = 0.05,
        confidence: float = 0.9,
        seed: int = 0,
    ) -> None:
        from twistcap.keypoints.sets import MEDIAPIPE_POSE, keypoint_points

        if not sigma_px >= 0 or not 0 <= dropout < 1 or not 0 < confidence <= 1:
            raise ValueError(
                f"sigma_px must be >= 0, dropout in [0, 1) and confidence in (0, 1], got "
                f"{sigma_px}, {dropout}, {confidence}"
            )
        self.keypoint_set = MEDIAPIPE_POSE
        self.rig = rig
        self.poses = list(poses)
        self.model = model
        self.points = keypoint_points(model, MEDIAPIPE_POSE)
        self.sigma_px, self.dropout, self.confidence, self.seed = (
            sigma_px,
            dropout,
            confidence,
            seed,
        )

    def keypoints(self, k: int) -> NDArray[np.float64]:
        from twistcap.keypoints.sets import no_detection

        X = self.points.points.positions(self.model.kinematics(self.poses[k]))
        out = np.stack([no_detection(len(self.keypoint_set)) for _ in self.rig])
        for c, cam in enumerate(self.rig):
            rng = np.random.default_rng([self.seed, k, c, 7])
            px, depth = cam.project(X)
            px = px + rng.normal(0.0, self.sigma_px, px.shape) if self.sigma_px else px
            seen = (depth > 0) & (rng.random(len(X)) >= self.dropout) & cam.in_image(px, depth)
            idx = self.points.keypoint[seen]
            out[c, idx, :2] = px[seen]
            out[c, idx, 2] = self.confidence
        return out
