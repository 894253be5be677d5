"""The ICP loop of one frame (Section 3.1): render the model, match its outline to the image
contours in every camera, solve for the pose from the Plücker lines of the matched image points,
and repeat until the pose stops changing."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import CameraRig
from twistcap.silhouette.correspondences import ContourIndex, MatchOptions, match_outline
from twistcap.solve import ModelPoints, SolverOptions, lines_from_pixels, solve_pose
from twistcap.synth.raster import rasterize_projected

Array = NDArray[np.float64]


class NoCorrespondences(ValueError):
    """No camera gave a silhouette correspondence in a frame."""


@dataclass(frozen=True)
class IcpOptions:
    """Options of :class:`SilhouetteFitter`.

    ``max_rounds`` matching rounds per frame, each followed by ``solver.max_iterations`` solver
    iterations; the frame is done when a round moves no parameter by more than ``pose_tol``
    (radians or metres), or, after ``min_rounds``, when the mean match distance improved by less
    than ``residual_rtol`` (relative) over the last round.
    """

    max_rounds: int = 15
    # The model's outline may be rendered at a fraction of the images' resolution (the matched
    # pixels and the lines stay at full resolution), and back faces may be skipped. Both are
    # cheaper and both are off by default: at half resolution the gap between walking legs
    # closes (CMU 131_01 frames 60-100: worst joint 216 mm against 30 mm at full resolution);
    # culling is exact for a closed mesh, but skinning folds the mesh at the shoulders in fast arm
    # rotations and culled folds open holes (worst joint 268 mm against 86 mm). Measured
    # 2026-12-15.
    outline_scale: float = 1.0
    cull_back_faces: bool = False
    min_rounds: int = 3
    pose_tol: float = 2e-4
    residual_rtol: float = 0.01
    match: MatchOptions = field(default_factory=MatchOptions)
    solver: SolverOptions = field(
        default_factory=lambda: SolverOptions(
            step="levenberg-marquardt", max_iterations=3, joint_limits=True
        )
    )


@dataclass
class FrameFit:
    """The outcome of one frame: the pose, the number of matching rounds and solver iterations,
    the mean match distance in pixels and the correspondences per camera as matched at the start
    of the last round (i.e. at the pose before the last solve), and the last condition number of
    A."""

    pose: Pose
    rounds: int
    iterations: int
    residual_px: float
    correspondences: NDArray[np.int64]
    condition: float


class SilhouetteFitter:
    """Fits a body model to silhouette contours seen by a calibrated rig (state: the model's
    point set, built once)."""

    def __init__(self, model: BodyModel, rig: CameraRig, options: IcpOptions | None = None) -> None:
        self.model = model
        self.rig = rig
        self.options = options or IcpOptions()
        self.points = ModelPoints.from_mesh(model.mesh)
        s = self.options.outline_scale
        self.outline_cameras = tuple(c if s == 1.0 else c.scaled(s) for c in rig)
        # seconds spent per stage over the fitter's lifetime (for benchmarks and diagnostics)
        self.timings = {"render": 0.0, "outline_and_match": 0.0, "lines": 0.0, "solve": 0.0}

    def fit(self, contours: Sequence[ContourIndex | None], start: Pose) -> FrameFit:
        """Fit one frame from ``start``; ``contours[c]`` is camera ``c``'s image contour, or
        ``None`` for a camera that sits the frame out. Raises ``ValueError`` when no camera gives
        a correspondence."""
        if self.options.max_rounds < 1:
            raise ValueError("IcpOptions.max_rounds must be at least 1")
        if len(contours) != len(self.rig):
            raise ValueError(
                f"got contours for {len(contours)} cameras, the rig has {len(self.rig)}"
            )
        opt = self.options
        pose = start
        mesh = self.model.mesh
        total = 0
        residual = np.nan
        counts = np.zeros(len(self.rig), dtype=np.int64)
        cond = np.nan
        rounds = 0
        previous_residual = np.inf
        for rounds in range(1, opt.max_rounds + 1):
            verts = self.model.vertices(pose)
            vid, cam, pix, wts, dist = [], [], [], [], []
            for c, camera in enumerate(self.rig):
                if contours[c] is None:
                    counts[c] = 0
                    continue
                t0 = time.perf_counter()
                rcam = self.outline_cameras[c]
                px, depth = camera.project(verts)
                s = opt.outline_scale
                rpx = px if rcam is camera else s * (px + 0.5) - 0.5  # as Camera.scaled
                r = rasterize_projected(
                    rpx, depth, mesh.faces, (rcam.width, rcam.height), crop=True,
                    cull_back_faces=opt.cull_back_faces,
                )  # fmt: skip
                t1 = time.perf_counter()
                m = match_outline(
                    camera, verts, mesh.faces, contours[c], r, opt.match, rcam, px, rpx
                )
                self.timings["render"] += t1 - t0
                self.timings["outline_and_match"] += time.perf_counter() - t1
                vid.append(m.vertex)
                cam.append(np.full(m.vertex.size, c))
                pix.append(m.pixels)
                wts.append(m.weights)
                dist.append(m.distance_px)
                counts[c] = m.vertex.size
            if counts.sum() == 0:
                raise NoCorrespondences("no silhouette correspondences in any camera")
            residual = float(np.concatenate(dist).mean())
            t0 = time.perf_counter()
            lines = lines_from_pixels(
                self.rig, self.points, np.concatenate(vid), np.concatenate(cam),
                np.concatenate(pix), np.concatenate(wts),
            )  # fmt: skip
            t1 = time.perf_counter()
            res = solve_pose(self.model.skeleton, pose, lines, opt.solver)
            self.timings["lines"] += t1 - t0
            self.timings["solve"] += time.perf_counter() - t1
            total += res.iterations
            if res.conditions.size:
                cond = float(res.conditions[-1])
            moved = float(res.steps.sum())  # an upper bound on how far any parameter moved
            pose = res.pose
            if moved < opt.pose_tol:
                break
            stalled = previous_residual - residual < opt.residual_rtol * previous_residual
            if rounds >= opt.min_rounds and stalled:
                break
            previous_residual = residual
        return FrameFit(pose, rounds, total, residual, counts, cond)
