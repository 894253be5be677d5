"""The ICP loop of one frame (Section 3.1): render the model, match its outline to the image
contours in every camera, solve for the pose from the Plücker lines of the matched image points,
and repeat until the pose stops changing.

Detected 2D keypoints can join the same A Δ = b (``IcpOptions.cues``): each detection is the
Plücker line of its pixel, tied to the keypoint's model point (a joint centre or a vertex, see
:mod:`twistcap.keypoints.sets`), weighted by its confidence and a Huber weight on its
reprojection distance. With both cues the keypoints' weights are scaled so that they carry
``IcpOptions.keypoint_share`` of the total weight in every round: a few dozen keypoints against
thousands of contour matches would otherwise count for nothing, and the share keeps the balance
independent of the image resolution and the number of contour pixels."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from twistcap.body.kinematics import Kinematics
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.skinning import skin_vertices
from twistcap.camera import Camera, CameraRig
from twistcap.keypoints.sets import (
    KeypointSet,
    check_detections,
    keypoint_points,
    resolve_sides,
)
from twistcap.options import Checked, OptionError, option, runtime
from twistcap.render.raster import Raster, rasterize_projected
from twistcap.silhouette.correspondences import ContourIndex, Matches, match_outline
from twistcap.solve import (
    LineConstraints,
    ModelPoints,
    SolverOptions,
    lines_from_pixels,
    pixel_rays,
    pose_covariance,
    solve_pose,
)

Array = NDArray[np.float64]
# world rays (n, m) (K, 3) and, with tangent planes, their world tangents (K, 3)
Rays = tuple[Array, Array, Array | None]


def usable_cores() -> int:
    """The cores this process may run on (affinity and container limits), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class NoCorrespondences(ValueError):
    """No camera gave a silhouette correspondence in a frame."""


# A frame is done when a round moves no parameter by more than POSE_TOL (radians or metres), or,
# after MIN_ROUNDS, when the mean match distance improved by less than RESIDUAL_RTOL (relative).
MIN_ROUNDS = 3
POSE_TOL = 2e-4
RESIDUAL_RTOL = 0.01
# Each round takes three damped steps, the hinge joints held inside their limits.
SOLVER = SolverOptions(step="levenberg-marquardt", max_iterations=3, joint_limits=True)
# Back faces are skipped in the outline renders (about half the rasterising). Exact for a closed
# mesh; where skinning folds the mesh (shoulders in fast arm rotations) a culled fold leaves an
# edge that faces the wrong way, whose matches the normal check of the matches drops.
CULL_BACK_FACES = True
# Keypoints: detections below KEYPOINT_MIN_CONFIDENCE are left out; the others weigh
# confidence * min(1, KEYPOINT_HUBER_PX / distance). Chosen, not tuned: MediaPipe's landmarks lie
# 10-20 px from the triangulated points on 1920-pixel images (its shoulders sit above the joint),
# so 20 px is where a keypoint stops being trusted fully. A camera whose detections fit the model
# far better with left and right swapped (robust cost, distances capped at KEYPOINT_SWAP_CAP_PX,
# below MIRROR_RATIO of the unswapped one) is used swapped.
KEYPOINT_MIN_CONFIDENCE = 0.5
KEYPOINT_HUBER_PX = 20.0
KEYPOINT_SWAP_CAP_PX = 10.0 * KEYPOINT_HUBER_PX
MIRROR_RATIO = 0.5


@dataclass(frozen=True)
class IcpOptions(Checked):
    """How each frame is tracked (:class:`SilhouetteFitter`; the ``[tracking]`` section of a
    configuration): ``max_rounds`` matching rounds at most, each followed by three solver steps
    (see the constants above for when a frame is done)."""

    cues: Literal["auto", "silhouettes", "keypoints", "both"] = option(
        "auto",
        doc="what the pose is fitted to: 'silhouettes', 'keypoints', or 'both' in the same "
        "A Δ = b; 'auto': both when the input has keypoints, else silhouettes",
        why="keypoints hold limbs the silhouettes lose; silhouettes alone when the detector is "
        "poor",
    )
    keypoint_share: float = option(
        0.25,
        doc="with both cues, the share of the total weight the keypoints carry (within "
        f"{KEYPOINT_HUBER_PX:g} px of the model; farther ones weigh less), in (0, 1)",
        why="how far you trust your keypoint detector against the silhouettes",
    )
    max_rounds: int = option(
        15,
        doc="matching rounds per frame at most",
        why="speed against accuracy in fast motion",
    )
    outline_scale: float = option(
        1.0,
        doc="render the model's outline at this fraction of the images' resolution (the "
        "matches and lines stay at full resolution), in (0, 1]",
        why="speed on large images, at the cost of narrow gaps (between walking legs) closing",
    )
    tangent_planes: bool = option(
        True,
        doc="each contour match holds its model point to the plane through the camera centre "
        "and the contour's tangent line, so that it may slide along the contour; false: to the "
        "ray through the matched pixel",
        why="paper: false reproduces the paper's point-to-ray constraints",
    )
    recover_limbs: bool = option(
        True,
        doc="after each frame's fit, refit an arm or leg the limb check declares lost from "
        "restarts of its chain (its last good pose, twists about the bone, the mirrored other "
        "limb, a straightened elbow or knee, turns of the root), keeping a restart that "
        "explains the silhouettes better",
        why="off to see the plain tracker, or for speed when no limb is ever lost",
    )
    # The image contours are moved this many pixels into their silhouettes before matching
    # (ContourIndex.moved_inward; negative: outward): the preparation measures it.
    contour_offset_px: float = runtime(0.0)
    # Threads that render and match the cameras of a round in parallel (0: one per core, 1: in
    # turn). The result does not depend on it.
    threads: int = runtime(0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.keypoint_share < 1:
            raise OptionError("keypoint_share", f"must lie in (0, 1), got {self.keypoint_share}")
        if self.max_rounds < 1:
            raise OptionError("max_rounds", f"must be at least 1, got {self.max_rounds}")
        if not 0 < self.outline_scale <= 1:
            raise OptionError("outline_scale", f"must lie in (0, 1], got {self.outline_scale}")
        if self.threads < 0:
            raise OptionError("threads", f"must be >= 0 (0: one per core), got {self.threads}")
        if not np.isfinite(self.contour_offset_px):
            raise OptionError(
                "contour_offset_px",
                f"must be finite, got {self.contour_offset_px}",
            )


@dataclass
class FrameFit:
    """The outcome of one frame: the pose, the number of matching rounds and solver iterations,
    the mean match distance in pixels and the correspondences per camera as matched at the start
    of the last round (i.e. at the pose before the last solve), the last condition number of
    A, and the pose's covariance ``(P, P)`` in the solver's update parameters from the last
    round's constraints at the final pose (``None`` without a fit)."""

    pose: Pose
    rounds: int
    iterations: int
    residual_px: float
    correspondences: NDArray[np.int64]
    condition: float
    covariance: Array | None = None


class SilhouetteFitter:
    """Fits a body model to silhouette contours seen by a calibrated rig (state: the model's
    point set, built once)."""

    def __init__(
        self,
        model: BodyModel,
        rig: CameraRig,
        options: IcpOptions | None = None,
        keypoint_set: KeypointSet | None = None,
    ) -> None:
        self.model = model
        self.options = options or IcpOptions()
        self.rig = rig  # also sets outline_cameras
        self.points = ModelPoints.from_mesh(model.mesh)
        self.keypoint_set = keypoint_set
        self.last_mirrored = np.zeros(len(rig), bool)  # cameras used with left/right swapped
        self._pool: ThreadPoolExecutor | None = None
        self.keypoint_points = (
            None if keypoint_set is None else keypoint_points(model, keypoint_set)
        )
        cues = self.options.cues
        if cues == "auto":
            cues = "both" if keypoint_set is not None else "silhouettes"
        elif cues != "silhouettes" and keypoint_set is None:
            raise ValueError(f"cues = {cues!r} needs a keypoint set")
        self.cues = cues  # what this fitter fits to
        if self.keypoint_points is not None:  # mesh vertices first, then the keypoints' points
            kp = self.keypoint_points.points
            self.points = ModelPoints(
                np.vstack([self.points.points_rest, kp.points_rest]),
                np.vstack([self.points.segments, kp.segments]),
                np.vstack([self.points.weights, kp.weights]),
            )
        # per camera: (contour, camera, tangent planes?, rays of every contour pixel), see
        # _contour_rays
        self._rays: dict[int, tuple[ContourIndex, Camera, bool, Rays]] = {}
        # the last contours moved by the offset: (their ids, them, the moved ones), see _moved
        self._moved_memo: (
            tuple[tuple[int, ...], list[ContourIndex | None], list[ContourIndex | None]] | None
        ) = None
        # seconds spent per stage over the fitter's lifetime (for benchmarks and diagnostics)
        self.timings = {"render": 0.0, "outline_and_match": 0.0, "lines": 0.0, "solve": 0.0,
                        "covariance": 0.0}  # fmt: skip

    def _keypoint_matches(
        self, kin: Kinematics, detections: NDArray[np.float64]
    ) -> tuple[list[NDArray], NDArray[np.int64]]:
        """Keypoint correspondences at the pose of ``kin``: point ids, cameras, pixels, weights,
        distances (px), confidences, and the count per camera."""
        kpp = self.keypoint_points
        assert kpp is not None
        used, d, self.last_mirrored = resolve_sides(
            self.rig, kpp, self.keypoint_set, kin, detections, KEYPOINT_MIN_CONFIDENCE,
            KEYPOINT_SWAP_CAP_PX, MIRROR_RATIO,
        )  # fmt: skip
        det = used[:, kpp.keypoint]
        c_idx, m_idx = np.nonzero(np.isfinite(d))
        dist = d[c_idx, m_idx]
        w = det[c_idx, m_idx, 2] * np.minimum(1.0, KEYPOINT_HUBER_PX / np.maximum(dist, 1e-9))
        ids = self.model.mesh.n_vertices + m_idx
        counts = np.bincount(c_idx, minlength=len(self.rig)).astype(np.int64)
        return [ids, c_idx, det[c_idx, m_idx, :2], w, dist, det[c_idx, m_idx, 2]], counts

    def _thread_pool(self, jobs: int) -> ThreadPoolExecutor | None:
        """The pool that matches cameras in parallel, or ``None`` to match them in turn."""
        n = self.options.threads or usable_cores()
        if n <= 1 or jobs <= 1:
            return None
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=n)
        return self._pool

    @property
    def rig(self) -> CameraRig:
        """The cameras; assigning new ones also renews the cameras the outline is rendered
        with."""
        return self._rig

    @rig.setter
    def rig(self, rig: CameraRig) -> None:
        self._rig = rig
        s = self.options.outline_scale
        self.outline_cameras = tuple(c if s == 1.0 else c.scaled(s) for c in rig)

    def _contour_rays(self, c: int, contour: ContourIndex) -> Rays:
        """The world rays ``(n, m)`` of every pixel of camera ``c``'s ``contour`` and, with
        tangent planes, their world tangents: made once per contour and camera, since the
        contour is the frame's and stays the same over its matching rounds."""
        camera = self.rig[c]
        planes = self.options.tangent_planes
        cached = self._rays.get(c)
        if (
            cached is not None
            and cached[0] is contour
            and cached[1] is camera
            and cached[2] == planes
        ):
            return cached[3]
        tangents = contour.tangents_or_zeros() if planes else None
        rays = pixel_rays(camera, contour.pixels, tangents)
        self._rays[c] = (contour, camera, planes, rays)
        return rays

    def matches_in(self, c: int, vertices: Array, contour: ContourIndex) -> Matches:
        """Camera ``c``'s matches of the model posed at ``vertices`` ``(V, 3)`` to ``contour`` (as
        given: not moved by ``contour_offset_px``), rendered and matched as a round does."""
        px, rpx, r = self._outline_render(c, vertices)
        return match_outline(
            self.rig[c], vertices, self.model.mesh.faces, contour, r, self.outline_cameras[c],
            px, rpx,
        )  # fmt: skip

    def _outline_render(self, c: int, vertices: Array) -> tuple[Array, Array, Raster]:
        """Camera ``c``'s render of the model posed at ``vertices`` ``(V, 3)`` for its outline:
        the vertices' pixels ``(V, 2)`` at full and at outline resolution, and the raster."""
        opt = self.options
        camera, rcam = self.rig[c], self.outline_cameras[c]
        px, depth = camera.project(vertices)
        s = opt.outline_scale
        rpx = px if rcam is camera else s * (px + 0.5) - 0.5  # as Camera.scaled
        r = rasterize_projected(
            rpx, depth, self.model.mesh.faces, (rcam.width, rcam.height), crop=True,
            cull_back_faces=CULL_BACK_FACES,
        )  # fmt: skip
        return px, rpx, r

    def _match_camera(
        self, job: tuple[int, Array, ContourIndex]
    ) -> tuple[Matches, Rays, float, float, float]:
        """Render camera ``c`` at the posed ``vertices`` and match its outline to ``contour``;
        returns the matches, the rays of their pixels, and the seconds spent rendering, matching
        and on the rays (runs in a thread: the rasteriser and the nearest-point queries release the
        GIL)."""
        c, verts, contour = job
        t0 = time.perf_counter()
        px, rpx, r = self._outline_render(c, verts)
        t1 = time.perf_counter()
        m = match_outline(self.rig[c], verts, self.model.mesh.faces, contour, r,
                          self.outline_cameras[c], px, rpx)  # fmt: skip
        t2 = time.perf_counter()
        n, mo, t = self._contour_rays(c, contour)
        rows = m.contour_row
        rays = (n[rows], mo[rows], None if t is None else t[rows])
        return m, rays, t1 - t0, t2 - t1, time.perf_counter() - t2

    def close(self) -> None:
        """Stop the fitter's threads (they also stop when the fitter is collected)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def constraints_at(
        self,
        contours: Sequence[ContourIndex | None],
        pose: Pose,
        keypoints: NDArray[np.float64] | None = None,
    ) -> LineConstraints:
        """The constraints one matching round makes at ``pose`` (what :meth:`fit` solves;
        arguments as there). Raises ``ValueError`` when no camera gives a correspondence."""
        keypoints = self._checked(contours, keypoints)
        return self._round_constraints(self._moved(contours), pose, keypoints)[0]

    def _checked(
        self, contours: Sequence[ContourIndex | None], keypoints: NDArray[np.float64] | None
    ) -> NDArray[np.float64] | None:
        """The keypoints checked against the fitter's set; one contour (or ``None``) per
        camera, or ``ValueError``."""
        if keypoints is not None and self.keypoint_set is not None:
            keypoints = check_detections(keypoints, len(self.rig), self.keypoint_set, "keypoints")
        if len(contours) != len(self.rig):
            raise ValueError(
                f"got contours for {len(contours)} cameras, the rig has {len(self.rig)}"
            )
        return keypoints

    def _moved(self, contours: Sequence[ContourIndex | None]) -> list[ContourIndex | None]:
        """The contours moved by ``IcpOptions.contour_offset_px``; the last frame's are kept, so
        that fitting the same contours again (restarts, the camera refinement) reuses them and
        their rays."""
        o = self.options.contour_offset_px
        if o == 0.0:
            return list(contours)
        key = tuple(id(c) for c in contours)
        memo = self._moved_memo
        if (
            memo is not None
            and memo[0] == key
            and all(a is b for a, b in zip(memo[1], contours, strict=True))
        ):
            return list(memo[2])
        moved = [c if c is None else c.moved_inward(o) for c in contours]
        self._moved_memo = (key, list(contours), moved)
        return list(moved)

    def _round_constraints(
        self,
        contours: Sequence[ContourIndex | None],
        pose: Pose,
        keypoints: NDArray[np.float64] | None,
    ) -> tuple[LineConstraints, float, NDArray[np.int64]]:
        """One round's matching at ``pose``: the constraints, the mean match distance (px) and
        the correspondences per camera."""
        opt = self.options
        use_sil = self.cues != "keypoints"
        use_kp = self.cues != "silhouettes" and keypoints is not None
        kin = self.model.kinematics(pose)  # once per round, for the mesh and the keypoints
        verts = skin_vertices(kin, self.model.mesh)
        vid, cam, wts, dist, ns, ms, ts = [], [], [], [], [], [], []
        active = [c for c in range(len(self.rig)) if use_sil and contours[c] is not None]
        counts = np.zeros(len(self.rig), dtype=np.int64)
        jobs = [(c, verts, contours[c]) for c in active]
        pool = self._thread_pool(len(jobs))
        results = list(pool.map(self._match_camera, jobs)) if pool else [
            self._match_camera(j) for j in jobs
        ]  # fmt: skip
        for c, (m, (n, mo, t), t_render, t_match, t_lines) in zip(active, results, strict=True):
            self.timings["render"] += t_render
            self.timings["outline_and_match"] += t_match
            self.timings["lines"] += t_lines
            vid.append(m.vertex)
            cam.append(np.full(m.vertex.size, c, dtype=np.int64))
            wts.append(m.weights)
            dist.append(m.distance_px)
            ns.append(n)
            ms.append(mo)
            ts.append(t)
            counts[c] = m.vertex.size
        n_sil = int(counts.sum())
        if use_kp:
            (kid, kc, kpix, kw, kdist, kconf), kcounts = self._keypoint_matches(kin, keypoints)
            if n_sil and kconf.sum() > 0:
                # keypoints that all fit (Huber weight 1) carry `share` of the total weight;
                # the Huber weights of those that do not lower it
                share = opt.keypoint_share
                kw = kw * (share / (1 - share)) * np.concatenate(wts).sum() / kconf.sum()
            t0 = time.perf_counter()
            if kid.size:
                kl = lines_from_pixels(self.rig, self.points, kid, kc, kpix, kw)
                ns.append(kl.n)
                ms.append(kl.m)
            self.timings["lines"] += time.perf_counter() - t0
            vid.append(kid)
            cam.append(kc.astype(np.int64))
            wts.append(kw)
            ts.append(np.zeros((kid.size, 3)))  # a keypoint is held to its ray
            counts = counts + kcounts
            if not n_sil:
                dist.append(kdist)
        if counts.sum() == 0:
            what = {"silhouettes": "silhouette", "keypoints": "keypoint"}.get(self.cues, "")
            raise NoCorrespondences(f"no {what} correspondences in any camera".replace("  ", " "))
        residual = float(np.concatenate(dist).mean())
        t0 = time.perf_counter()
        lines = LineConstraints(
            self.points, np.concatenate(vid), np.concatenate(ns), np.concatenate(ms),
            np.concatenate(wts), np.concatenate(cam),
            np.concatenate(ts) if opt.tangent_planes else None,
        )  # fmt: skip
        self.timings["lines"] += time.perf_counter() - t0
        return lines, residual, counts

    def fit(
        self,
        contours: Sequence[ContourIndex | None],
        start: Pose,
        keypoints: NDArray[np.float64] | None = None,
    ) -> FrameFit:
        """Fit one frame from ``start``; ``contours[c]`` is camera ``c``'s image contour, or
        ``None`` for a camera that sits the frame out; ``keypoints`` ``(C, K, 3)`` are the
        detections of the fitter's keypoint set (used when ``cues`` asks for them). Raises
        ``ValueError`` when no camera gives a correspondence."""
        keypoints = self._checked(contours, keypoints)
        contours = self._moved(contours)
        opt = self.options
        pose = start
        total = 0
        residual = np.nan
        counts = np.zeros(len(self.rig), dtype=np.int64)
        cond = np.nan
        rounds = 0
        previous_residual = np.inf
        for rounds in range(1, opt.max_rounds + 1):
            lines, residual, counts = self._round_constraints(contours, pose, keypoints)
            t1 = time.perf_counter()
            res = solve_pose(self.model.skeleton, pose, lines, SOLVER)
            self.timings["solve"] += time.perf_counter() - t1
            total += res.iterations
            if res.conditions.size:
                cond = float(res.conditions[-1])
            moved = float(res.steps.sum())  # an upper bound on how far any parameter moved
            pose = res.pose
            if moved < POSE_TOL:
                break
            stalled = previous_residual - residual < RESIDUAL_RTOL * previous_residual
            if rounds >= MIN_ROUNDS and stalled:
                break
            previous_residual = residual
        t1 = time.perf_counter()
        cov = pose_covariance(self.model.skeleton, pose, lines)
        self.timings["covariance"] += time.perf_counter() - t1
        return FrameFit(pose, rounds, total, residual, counts, cond, cov)
