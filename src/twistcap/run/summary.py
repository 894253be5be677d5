"""A run's figures from its frame records, and the test of a lost frame."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from twistcap.body.angle_sigma import SIGMA_CAP_DEG
from twistcap.run.record import FrameRecord
from twistcap.track import subject_views
from twistcap.track.icp import FrameFit

# A frame is lost when its mean match distance exceeds this share of the largest camera's image
# diagonal, or it has fewer than LOST_FRACTION of the first frame's correspondences.
LOST_PX_PER_DIAGONAL = 0.01
LOST_FRACTION = 0.25
# A camera whose keypoints triangulate this many times worse than the other cameras' (median
# reprojection over the run) is named: the lab recording's four cameras lie within 1.2 times of
# each other, a camera on someone else or badly calibrated far beyond.
FAR_TRIANGULATION_RATIO = 3.0
FAR_MIN_OTHERS = 2  # cameras to take the median of


def reference_count(records: Sequence[FrameRecord]) -> int | None:
    """The correspondences of the first frame that had any (the lost test compares with it)."""
    for r in records:
        if r.correspondences.sum() > 0:
            return int(r.correspondences.sum())
    return None


def is_lost(fit: FrameFit, reference: int | None, lost_px: float) -> bool:
    """Lost: a fitted frame (not one without views) that fails the lost test."""
    if fit.rounds == 0 or reference is None:
        return False
    return lost_reason(fit, reference, lost_px) is not None


def lost_reason(fit: FrameFit, reference_count: int, lost_px: float) -> str | None:
    """Why ``fit`` has lost the person, or ``None``: its mean match distance is above
    ``lost_px``, or it has fewer than ``LOST_FRACTION`` of ``reference_count`` correspondences
    (those of the first frame)."""
    if not fit.residual_px <= lost_px:
        return f"mean match distance {fit.residual_px:.1f} px > {lost_px} px"
    count = int(fit.correspondences.sum())
    if count < LOST_FRACTION * reference_count:
        return f"{count} correspondences, the first frame had {reference_count}"
    return None


def summarise(
    records: Sequence[FrameRecord],
    joint_names: Sequence[str],
    camera_names: Sequence[str],
    lost_px: float,
    reference: int | None,
    angle_names: Sequence[str] = (),
) -> dict[str, Any]:
    """The run's figures from its frame records (see ``summary.json`` in docs/run-folder.md)."""
    if not records:
        return {"frames": 0}
    iters = np.array([r.iterations for r in records])
    rounds = np.array([r.rounds for r in records])
    res = np.array([r.residual_px for r in records])
    fits = [FrameFit(r.pose, r.rounds, r.iterations, r.residual_px, r.correspondences, 0.0)
            for r in records]  # fmt: skip
    lost = [r.frame for r, f in zip(records, fits, strict=True) if is_lost(f, reference, lost_px)]
    out: dict[str, Any] = {
        "frames": len(records),
        "mean_iterations": float(iters.mean()),
        "mean_rounds": float(rounds.mean()),
        "mean_residual_px": _mean(res),
        "lost_frames": lost,
        "frames_without_views": [r.frame for r in records if r.rounds == 0],
        "iou": _per_camera(np.array([r.iou for r in records]), camera_names, "mean", "min"),
        **_loss_figures(records),
    }
    if records[0].keypoint_px is not None:
        out.update(_keypoint_figures(records, camera_names))
    out.update(_view_figures(records, camera_names, out))
    if records[0].joint_error_mm is not None:
        out.update(_truth_figures(records, joint_names))
    if records[0].angle_error is not None:
        out.update(_angle_figures(records, angle_names))
    return out


def _loss_figures(records: Sequence[FrameRecord]) -> dict[str, Any]:
    """The limbs the limb check declared lost: the frames with any, and per limb how many
    frames and the longest run of consecutive ones."""
    lost = [set(r.lost_limbs.split()) for r in records]
    limbs = sorted(set().union(*lost))
    return {
        "frames_with_a_limb_lost": [r.frame for r, s in zip(records, lost, strict=True) if s],
        "limbs_lost": {
            n: {"frames": sum(n in s for s in lost),
                "longest_run": longest_run(np.array([n in s for s in lost]))}
            for n in limbs
        },
    }  # fmt: skip


def _mean(x: np.ndarray) -> float | None:
    return float(np.nanmean(x)) if np.isfinite(x).any() else None


def _per_camera(
    X: np.ndarray, camera_names: Sequence[str], *stats: str, per: str = "mean"
) -> dict[str, Any]:
    """``stats`` (mean, median, min, max) over the finite entries of ``X`` ``(N, C)``, and
    ``per_camera_<per>``: the same statistic per camera (``None`` where a camera has none)."""
    ok = np.isfinite(X)
    fn = {"mean": np.mean, "median": np.median, "min": np.min, "max": np.max}
    out: dict[str, Any] = {s: float(fn[s](X[ok])) if ok.any() else None for s in stats}
    out[f"per_camera_{per}"] = {
        c: float(fn[per](X[ok[:, i], i])) if ok[:, i].any() else None
        for i, c in enumerate(camera_names)
    }
    return out


def _keypoint_figures(records: Sequence[FrameRecord], camera_names: Sequence[str]) -> dict:
    """The keypoints' distances to the model, the views used swapped, and the triangulation
    check."""
    C = len(camera_names)
    K = np.array([r.keypoint_px for r in records])  # (N, C)
    S = np.array([r.keypoint_swapped for r in records])  # (N, C)
    T = np.array([np.full(C, np.nan) if r.triangulation_px is None else r.triangulation_px
                  for r in records])  # fmt: skip
    return {
        "keypoint_views_swapped": {
            c: [int(records[i].frame) for i in np.flatnonzero(S[:, j])]
            for j, c in enumerate(camera_names)
            if S[:, j].any()
        },
        "triangulation_px": _per_camera(T, camera_names, "median", per="median"),
        "keypoint_px": _per_camera(K, camera_names, "mean", "median", "max"),
    }


def _view_figures(
    records: Sequence[FrameRecord], camera_names: Sequence[str], figures: dict[str, Any]
) -> dict[str, Any]:
    """The frames in which each camera's silhouette was someone else's (it sat them out, its
    note says so), and the cameras whose run figures (``figures``' per-camera IoU and
    triangulation) are far from the other cameras': IoU under ``SOMEONE_ELSE_RATIO`` times
    their median, or a triangulation ``FAR_TRIANGULATION_RATIO`` times worse."""
    notes = [(r.frame, json.loads(r.notes)) for r in records if r.notes]  # parsed once
    out_of = {c: [f for f, n in notes if n.get(c, "").startswith(subject_views.NOT_THE_SUBJECT)]
              for c in camera_names}  # fmt: skip
    ratio = subject_views.SOMEONE_ELSE_RATIO
    far: dict[str, str] = {}
    iou = figures["iou"]["per_camera_mean"]
    tri = (figures.get("triangulation_px") or {}).get("per_camera_median") or {}
    for c in camera_names:
        others = [v for o, v in iou.items() if o != c and v is not None]
        if iou[c] is not None and len(others) >= FAR_MIN_OTHERS:
            if iou[c] < ratio * float(np.median(others)):
                far[c] = f"IoU {iou[c]:.2f}, the other cameras {float(np.median(others)):.2f}"
        others = [v for o, v in tri.items() if o != c and v is not None]
        if tri.get(c) is not None and len(others) >= FAR_MIN_OTHERS:
            if tri[c] > FAR_TRIANGULATION_RATIO * float(np.median(others)):
                why = f"triangulation {tri[c]:.1f} px, the other cameras {np.median(others):.1f}"
                far[c] = f"{far[c]}; {why}" if c in far else why
    return {
        "views_not_the_subject": {c: frames for c, frames in out_of.items() if frames},
        "cameras_far_from_the_others": far,
    }


def longest_run(flags: np.ndarray) -> int:
    """The length of the longest run of consecutive ``True`` in ``flags`` (0 if none)."""
    padded = np.r_[False, np.asarray(flags, dtype=bool), False]
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return int((edges[1::2] - edges[::2]).max()) if edges.size else 0


def _truth_figures(records: Sequence[FrameRecord], joint_names: Sequence[str]) -> dict:
    """Joint position and segment rotation errors against the ground truth."""
    E = np.array([r.joint_error_mm for r in records])  # (N, J)
    R = np.array([r.rotation_error_deg for r in records])
    worst = E.max(axis=1)
    k, j = np.unravel_index(int(np.argmax(E)), E.shape)
    return {
        "mpjpe_mm": float(E.mean()),
        "p99_joint_error_mm": float(np.percentile(E, 99)),
        "max_joint_error_mm": float(E.max()),
        "worst": {"frame": int(records[k].frame), "joint": joint_names[j]},
        "frames_over_50mm": [int(records[i].frame) for i in np.flatnonzero(worst > 50)],
        "frames_over_100mm": [int(records[i].frame) for i in np.flatnonzero(worst > 100)],
        "longest_run_over_100mm": longest_run(worst > 100),
        "per_joint_mpjpe_mm": {n: float(E[:, i].mean()) for i, n in enumerate(joint_names)},
        "mean_rotation_error_deg": float(R.mean()),
        "per_joint_rotation_error_deg": {
            n: float(R[:, i].mean()) for i, n in enumerate(joint_names)
        },
    }


def _angle_figures(records: Sequence[FrameRecord], angle_names: Sequence[str]) -> dict:
    """Per anatomical angle: the RMSE against the truth (degrees; metres for translations) and
    the fraction of (frame, angle) whose error is within two of its sigmas, over the angles a
    frame determined (a sigma at the cap says it did not)."""
    E = np.array([r.angle_error for r in records])  # (N, A)
    S = np.array([r.angle_sigma for r in records])
    determined = S[:, 3:] < SIGMA_CAP_DEG
    within = (np.abs(E[:, 3:]) <= 2 * S[:, 3:])[determined]
    return {
        "angle_rmse": {n: float(np.sqrt(np.mean(E[:, i] ** 2))) for i, n in enumerate(angle_names)},
        "angle_within_2sigma": float(within.mean()) if within.size else None,
        "angle_median_sigma": {n: float(np.median(S[:, i])) for i, n in enumerate(angle_names)},
    }
