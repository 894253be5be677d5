"""A run's figures from its frame records, and the test of a lost frame."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from twistcap.body.angle_sigma import SIGMA_CAP_DEG
from twistcap.run.table import FrameTable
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


def reference_count(t: FrameTable) -> int | None:
    """The correspondences of the first frame that had any (the lost test compares with it)."""
    if not t:
        return None
    counts = t.column("correspondences").sum(axis=1)
    return int(counts[np.argmax(counts > 0)]) if (counts > 0).any() else None


def is_lost(fit: FrameFit, reference: int | None, lost_px: float) -> bool:
    """Lost: a fitted frame (not one without views) that fails the lost test."""
    return _is_lost(fit.rounds, fit.residual_px, fit.correspondences, reference, lost_px)


def _is_lost(rounds: int, residual_px: float, correspondences: np.ndarray,
             reference: int | None, lost_px: float) -> bool:  # fmt: skip
    if rounds == 0 or reference is None:
        return False
    return _lost_reason(residual_px, correspondences, reference, lost_px) is not None


def lost_reason(fit: FrameFit, reference_count: int, lost_px: float) -> str | None:
    """Why ``fit`` has lost the person, or ``None``: its mean match distance is above
    ``lost_px``, or it has fewer than ``LOST_FRACTION`` of ``reference_count`` correspondences
    (those of the first frame)."""
    return _lost_reason(fit.residual_px, fit.correspondences, reference_count, lost_px)


def _lost_reason(residual_px: float, correspondences: np.ndarray, reference_count: int,
                 lost_px: float) -> str | None:  # fmt: skip
    if not residual_px <= lost_px:
        return f"mean match distance {residual_px:.1f} px > {lost_px} px"
    count = int(correspondences.sum())
    if count < LOST_FRACTION * reference_count:
        return f"{count} correspondences, the first frame had {reference_count}"
    return None


def summarise(
    t: FrameTable,
    joint_names: Sequence[str],
    camera_names: Sequence[str],
    lost_px: float,
    reference: int | None,
    angle_names: Sequence[str] = (),
) -> dict[str, Any]:
    """The run's figures from its frame records (see ``summary.json`` in docs/run-folder.md)."""
    if not t:
        return {"frames": 0}
    frame, rounds, res = t.column("frame"), t.column("rounds"), t.column("residual_px")
    iters, counts = t.column("iterations"), t.column("correspondences")
    lost = [
        int(frame[k])
        for k in range(len(t))
        if _is_lost(int(rounds[k]), float(res[k]), counts[k], reference, lost_px)
    ]
    out: dict[str, Any] = {
        "frames": len(t),
        "mean_iterations": float(iters.mean()),
        "mean_rounds": float(rounds.mean()),
        "mean_residual_px": _mean(res),
        "lost_frames": lost,
        "frames_without_views": [int(f) for f in frame[rounds == 0]],
        "iou": _per_camera(t.column("iou"), camera_names, "mean", "min"),
        **_loss_figures(t),
    }
    first = t[0]
    if first.keypoint_px is not None:
        out.update(_keypoint_figures(t, camera_names))
    out.update(_view_figures(t, camera_names, out))
    if first.joint_error_mm is not None:
        out.update(_truth_figures(t, joint_names))
    if first.angle_error is not None:
        out.update(_angle_figures(t, angle_names))
    return out


def _loss_figures(t: FrameTable) -> dict[str, Any]:
    """The limbs the limb check declared lost: the frames with any, and per limb how many
    frames and the longest run of consecutive ones."""
    lost = [set(str(names).split()) for names in t.column("lost_limbs")]
    limbs = sorted(set().union(*lost))
    frames = t.column("frame")
    return {
        "frames_with_a_limb_lost": [int(f) for f, s in zip(frames, lost, strict=True) if s],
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


def _keypoint_figures(t: FrameTable, camera_names: Sequence[str]) -> dict:
    """The keypoints' distances to the model, the views used swapped, and the triangulation
    check."""
    C = len(camera_names)
    K = t.filled("keypoint_px", np.full(C, np.nan))  # (N, C)
    S = t.filled("keypoint_swapped", np.zeros(C, bool))  # (N, C)
    T = t.filled("triangulation_px", np.full(C, np.nan))
    frames = t.column("frame")
    return {
        "keypoint_views_swapped": {
            c: [int(frames[i]) for i in np.flatnonzero(S[:, j])]
            for j, c in enumerate(camera_names)
            if S[:, j].any()
        },
        "triangulation_px": _per_camera(T, camera_names, "median", per="median"),
        "keypoint_px": _per_camera(K, camera_names, "mean", "median", "max"),
    }


def _view_figures(
    t: FrameTable, camera_names: Sequence[str], figures: dict[str, Any]
) -> dict[str, Any]:
    """The frames in which each camera's silhouette was someone else's (it sat them out, its
    note says so), and the cameras whose run figures (``figures``' per-camera IoU and
    triangulation) are far from the other cameras': IoU under ``SOMEONE_ELSE_RATIO`` times
    their median, or a triangulation ``FAR_TRIANGULATION_RATIO`` times worse."""
    notes = [(int(f), json.loads(str(n)))  # parsed once
             for f, n in zip(t.column("frame"), t.column("notes"), strict=True) if n]  # fmt: skip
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


def _truth_figures(t: FrameTable, joint_names: Sequence[str]) -> dict:
    """Joint position and segment rotation errors against the ground truth."""
    E, R = t.column("joint_error_mm"), t.column("rotation_error_deg")  # (N, J)
    frames = t.column("frame")
    worst = E.max(axis=1)
    k, j = np.unravel_index(int(np.argmax(E)), E.shape)
    return {
        "mpjpe_mm": float(E.mean()),
        "p99_joint_error_mm": float(np.percentile(E, 99)),
        "max_joint_error_mm": float(E.max()),
        "worst": {"frame": int(frames[k]), "joint": joint_names[j]},
        "frames_over_50mm": [int(f) for f in frames[worst > 50]],
        "frames_over_100mm": [int(f) for f in frames[worst > 100]],
        "longest_run_over_100mm": longest_run(worst > 100),
        "per_joint_mpjpe_mm": {n: float(E[:, i].mean()) for i, n in enumerate(joint_names)},
        "mean_rotation_error_deg": float(R.mean()),
        "per_joint_rotation_error_deg": {
            n: float(R[:, i].mean()) for i, n in enumerate(joint_names)
        },
    }


def _angle_figures(t: FrameTable, angle_names: Sequence[str]) -> dict:
    """Per anatomical angle: the RMSE against the truth (degrees; metres for translations) and
    the fraction of (frame, angle) whose error is within two of its sigmas, over the angles a
    frame determined (a sigma at the cap says it did not)."""
    E, S = t.column("angle_error"), t.column("angle_sigma")  # (N, A)
    determined = S[:, 3:] < SIGMA_CAP_DEG
    within = (np.abs(E[:, 3:]) <= 2 * S[:, 3:])[determined]
    return {
        "angle_rmse": {n: float(np.sqrt(np.mean(E[:, i] ** 2))) for i, n in enumerate(angle_names)},
        "angle_within_2sigma": float(within.mean()) if within.size else None,
        "angle_median_sigma": {n: float(np.median(S[:, i])) for i, n in enumerate(angle_names)},
    }
