"""Recovering a lost limb: a search over a few restarts of the frame's ICP.

ICP is a local method. When an arm or a leg falls behind the person (a silhouette that no longer
separates it from the body, a blob that holds a foot), the matches near it stop pulling it back
and the limb stays where the image has no person. After a frame's fit, the limb check
(:mod:`twistcap.track.limb_check`: a limb outside the silhouettes, or silhouette the model
leaves uncovered) names the limbs it declares lost; each is suspect, and the frame is fitted
again from restarts that change only that limb's chain (:mod:`twistcap.track.restarts`: its
last good pose, twists about the bone, the mirrored other limb, a straightened elbow or knee,
turns of the root). A restart replaces the fit when its silhouette IoU, averaged over the
cameras, is higher by more than ``MIN_GAIN``.

The IoU is the observation, so the choice needs no ground truth; a restart only wins where it
explains more of the silhouettes than the fit it replaces.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.body.pose import Pose
from twistcap.silhouette.views import CameraView
from twistcap.track.icp import FrameFit, NoCorrespondences, SilhouetteFitter
from twistcap.track.limb_check import LimbCheck, check_limbs
from twistcap.track.limbs import LIMB_ROOTS, limbs_of
from twistcap.track.restarts import limb_starts

Array = NDArray[np.float64]

# Chosen before measuring, not tuned: one percentage point of IoU is about the change that one
# misplaced forearm makes in the studio's views.
MIN_GAIN = 0.01
# A limb that stays declared lost is restarted in the 1st, 2nd, 4th, 8th and 16th frame of its
# run of declared frames, then every 16th: a loss the restarts cannot end (or a declaration
# the images keep making, as on a real recording) costs a few fits, not some twenty a frame.
RETRY_EVERY_AT_MOST = 16


def restart_due(frames_declared: int) -> bool:
    """Whether a limb declared lost in the ``frames_declared`` frames just before this one (a
    consecutive run) is restarted in this frame."""
    n = frames_declared
    if n < RETRY_EVERY_AT_MOST:
        return n & (n + 1) == 0  # n + 1 a power of two: 0, 1, 3, 7, 15
    return (n + 1) % RETRY_EVERY_AT_MOST == 0


def _mean_iou(ious: Array) -> float:
    seen = np.isfinite(ious)
    return float(ious[seen].mean()) if seen.any() else float("nan")


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_limbs` did in a frame: the limbs found suspect, the one restarted
    (``""``: none replaced the fit) and the kind of its winning start, the mean IoU before and
    after, the restarts fitted, and the limb check of the fit kept (so that the caller need not
    render it again)."""

    suspects: tuple[str, ...]
    replaced_by: str
    start: str
    iou_before: float
    iou_after: float
    restarts: int
    check: LimbCheck


def recover_limbs(
    fitter: SilhouetteFitter,
    views: Sequence[CameraView],
    fit: FrameFit,
    keypoints: NDArray[np.float64] | None = None,
    last_good: Mapping[str, Pose] | None = None,
    declared_before: Mapping[str, int] | None = None,
) -> tuple[FrameFit, Recovery]:
    """Check ``fit`` (the frame's fit from ``views``) for lost limbs and, for each suspect one
    whose restart is due (:func:`restart_due` of ``declared_before``, each limb's run of frames
    declared lost just before this one; none: every suspect), refit from restarts
    (:func:`twistcap.track.restarts.limb_starts`; ``last_good`` holds each limb's last pose not
    declared lost); returns the fit to keep and a record.

    Every suspect limb's restarts start from ``fit``, and the best restart of all is kept (at
    most one limb is replaced per frame). Raises ``ValueError`` when the model has none of
    ``LIMB_ROOTS``."""
    model, rig = fitter.model, fitter.rig
    limbs = limbs_of(model)
    if not limbs:
        raise ValueError(
            f"limb recovery: the model has none of the limbs {list(LIMB_ROOTS)} (joints "
            "named like the default human's, or <name>.r1..r3 in a three-revolute variant)"
        )
    check = check_limbs(model, rig, fit.pose, views, limbs)
    iou0 = _mean_iou(check.iou)
    suspects = [limb for limb in limbs if limb.name in check.lost]
    best, best_iou, best_name, best_kind, restarts = fit, iou0, "", "", 0
    best_check = check
    mirrored = fitter.last_mirrored.copy()  # the keypoint sides of the fit that is kept
    contours = [v.contour for v in views]
    kin = model.kinematics(fit.pose) if suspects else None  # the starts' frame, when needed
    before = declared_before or {}
    for limb in suspects:
        if not restart_due(before.get(limb.name, 0)):
            continue
        good = None if last_good is None else last_good.get(limb.name)
        assert kin is not None
        starts = limb_starts(model.skeleton, kin, fit.pose, limb, limbs, good, check.lost)
        for kind, start in starts:
            restarts += 1
            try:
                trial = fitter.fit(contours, start, keypoints)
            except NoCorrespondences:  # the restart matched nothing: not a candidate
                continue
            trial_check = check_limbs(model, rig, trial.pose, views, limbs)
            score = _mean_iou(trial_check.iou)
            if score > best_iou + MIN_GAIN:
                best, best_iou, best_name, best_kind = trial, score, limb.name, kind
                best_check = trial_check
                mirrored = fitter.last_mirrored.copy()
    fitter.last_mirrored = mirrored
    return best, Recovery(
        tuple(limb.name for limb in suspects),
        best_name,
        best_kind,
        iou0,
        best_iou,
        restarts,
        best_check,
    )
