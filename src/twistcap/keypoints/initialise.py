"""The person's body and first pose from triangulated keypoints: subject fitting and automatic
initialisation.

Subject fitting (:func:`fit_subject`) scales the model to the person: an overall factor from the
torso's three dimensions -- shoulder to hip (both sides averaged), shoulder width and hip width,
each the median over the frames, as the geometric mean of their ratios to the model's -- and one
factor per limb segment (upper arm, forearm, thigh, shank: the medians of the distances between
the keypoints at either end, left and right averaged), relative to the overall one, applied by
:func:`twistcap.body.proportions.scaled_model`. Factors are clamped to ``[0.8, 1.25]`` (a note says
so), since a detector's systematic offsets would otherwise become a different body. With keypoints
at the joint centres every ratio is exact and the legs do not change the torso. A detector's
keypoints are not joint centres: on the lab recording MediaPipe's torso is 1.09 times the
model's from shoulder to hip, 1.06 across the shoulders and 0.87 across the hips (its shoulders
sit above and outside the joint, its hips inside); the three together say 1.00.

Automatic initialisation (:func:`initial_pose`) finds the pose of one frame: the root by a rigid
(Kabsch) alignment of the model's shoulder and hip centres to the triangulated ones, then the
joints by the pose solver itself, each mapped model point pulled onto its triangulated keypoint
(three lines through each point, so point-on-lines means point-on-point), once with all joints
at a time and once releasing them down the chain (each limb turned before the next one hangs off
it), keeping the better fit: each schedule has poses where it stops at a joint limit short of
the other's minimum (a test has one). The silhouette tracker then refines that pose in the first
frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.keypoints.sets import KeypointSet, keypoint_points
from twistcap.solve import SolverOptions, solve_pose
from twistcap.solve.constraints import LineConstraints

Array = NDArray[np.float64]

TORSO = ("LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg")
# limb segment -> (joint at its start, joint at its end)
LIMB_BONES = {
    "LeftArm": ("LeftArm", "LeftForeArm"),
    "LeftForeArm": ("LeftForeArm", "LeftHand"),
    "LeftUpLeg": ("LeftUpLeg", "LeftLeg"),
    "LeftLeg": ("LeftLeg", "LeftFoot"),
}
FACTOR_RANGE = (0.8, 1.25)


class InitialisationError(ValueError):
    """The keypoints do not fix the body or the pose; the message says what is missing."""


def joint_keypoints(kset: KeypointSet) -> dict[str, int]:
    """Model joint name -> index of the keypoint mapped to its centre."""
    return {t[1]: kset.names.index(k) for k, t in kset.targets.items() if t[0] == "joint"}


def _mirror(name: str) -> str:
    return name.replace("Left", "Right")


@dataclass(frozen=True)
class SubjectFit:
    """The scaled model and how it was scaled: ``overall`` and per-limb ``limbs`` factors (as
    :func:`twistcap.body.proportions.scaled_model` takes them), the measured lengths in metres
    (torso dimensions side-averaged; limbs per side), the largest number of frames that gave one
    torso dimension, and notes (clamped factors, missing limbs)."""

    model: BodyModel
    overall: float
    limbs: dict[str, float]
    measured_m: dict[str, float]
    frames_used: int
    notes: list[str] = field(default_factory=list)


def _median_distance(P: Array, a: int, b: int) -> tuple[float, int]:
    d = np.linalg.norm(P[:, a] - P[:, b], axis=1)
    d = d[np.isfinite(d)]
    return (float(np.median(d)), int(d.size)) if d.size else (np.nan, 0)


def fit_subject(model: BodyModel, kset: KeypointSet, points: Array) -> SubjectFit:
    """Scale ``model`` to the person whose keypoints ``points`` ``(N, K, 3)`` (world, NaN where
    not triangulated) were triangulated over ``N`` frames."""
    from twistcap.body.proportions import scaled_model

    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (len(kset), 3):
        raise InitialisationError(f"points must be (N, {len(kset)}, 3), got {P.shape}")
    jk = joint_keypoints(kset)
    sk = model.skeleton
    rest = sk.centres_rest

    def model_length(j0: str, j1: str) -> float:
        return float(np.linalg.norm(rest[sk.index(j1)] - rest[sk.index(j0)]))

    notes: list[str] = []
    measured: dict[str, float] = {}
    log_ratios = []
    frames = 0
    torso = {
        "torso length": [("LeftArm", "LeftUpLeg"), ("RightArm", "RightUpLeg")],
        "shoulder width": [("LeftArm", "RightArm")],
        "hip width": [("LeftUpLeg", "RightUpLeg")],
    }
    for what, pairs in torso.items():
        ratios = []
        for a, b in pairs:
            d, n = _median_distance(P, jk[a], jk[b])
            frames = max(frames, n)
            if n:
                ratios.append(d / model_length(a, b))
        if ratios:
            measured[what] = float(np.mean(ratios)) * np.mean([model_length(*p) for p in pairs])
            log_ratios.append(np.log(np.mean(ratios)))
    if len(log_ratios) < 3:
        raise InitialisationError(
            "cannot fit the subject: the shoulders and hips were not all seen in two views "
            f"(measured only {sorted(measured) or 'nothing'})"
        )
    raw = float(np.exp(np.mean(log_ratios)))
    overall = float(np.clip(raw, *FACTOR_RANGE))
    if overall != raw:
        notes.append(f"overall factor {raw:.3f} clamped to {overall:.3f}")
    limbs: dict[str, float] = {}
    for seg, (j0, j1) in LIMB_BONES.items():
        fs = []
        for s0, s1, name in ((j0, j1, seg), (_mirror(j0), _mirror(j1), _mirror(seg))):
            d, n = _median_distance(P, jk[s0], jk[s1])
            if n:
                measured[name] = d
                fs.append(d / model_length(s0, s1))
        if not fs:
            notes.append(f"no {seg.replace('Left', '').lower()} measured; factor 1 kept")
            continue
        f = float(np.mean(fs)) / overall
        fc = float(np.clip(f, *FACTOR_RANGE))
        if fc != f:
            notes.append(f"{seg} factor {f:.3f} clamped to {fc:.3f}")
        limbs[seg] = limbs[_mirror(seg)] = fc
    scaled = scaled_model(model, overall, limbs)
    return SubjectFit(scaled, overall, limbs, measured, frames, notes)


def _kabsch(A: Array, B: Array) -> Array:
    """The 4x4 rigid motion ``g`` minimising ``sum |g A_i - B_i|^2`` (rows are points)."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    g = np.eye(4)
    g[:3, :3] = R
    g[:3, 3] = cb - R @ ca
    return g


def point_targets(points_index: NDArray[np.int64], targets: Array, kpp_points) -> LineConstraints:
    """Constraints that pull model point ``points_index[i]`` onto ``targets[i]``: three lines
    through each target along the world axes."""
    n = np.tile(np.eye(3), (len(points_index), 1))
    X = np.repeat(targets, 3, axis=0)
    idx = np.repeat(points_index, 3)
    return LineConstraints(
        kpp_points, idx, n, np.cross(X, n), np.ones(idx.size), np.full(idx.size, -1)
    )


def initial_pose(model: BodyModel, kset: KeypointSet, points: Array) -> Pose:
    """The pose of ``model`` that puts its keypoints' model points on ``points`` ``(K, 3)``
    (world, NaN where not triangulated): rigid torso alignment, then the solver."""
    P = np.asarray(points, dtype=np.float64)
    if P.shape != (len(kset), 3):
        raise InitialisationError(f"points must be ({len(kset)}, 3), got {P.shape}")
    jk = joint_keypoints(kset)
    sk = model.skeleton
    torso = [j for j in TORSO if np.all(np.isfinite(P[jk[j]]))]
    if len(torso) < 3:
        raise InitialisationError(
            "cannot initialise: fewer than three of the shoulder and hip keypoints were seen in "
            f"two views (have {torso or 'none'}); give an initial pose file instead"
        )
    A = sk.centres_rest[[sk.index(j) for j in torso]]
    B = P[[jk[j] for j in torso]]
    pose = model.rest_pose()
    pose = Pose(_kabsch(A, B), pose.rotations, pose.angles)
    kpp = keypoint_points(model, kset)
    T = P[kpp.keypoint]
    ok = np.flatnonzero(np.all(np.isfinite(T), axis=1))
    if ok.size < 6:
        raise InitialisationError(
            f"cannot initialise: only {ok.size} keypoints were triangulated (need 6)"
        )
    lines = point_targets(ok, T[ok], kpp.points)
    best = None
    for schedule in ("all", "chain"):
        opt = SolverOptions(
            step="levenberg-marquardt", max_iterations=30, joint_limits=True, schedule=schedule
        )
        r = solve_pose(sk, pose, lines, opt)
        if best is None or r.errors[-1] < best.errors[-1]:
            best = r
    assert best is not None
    return best.pose
