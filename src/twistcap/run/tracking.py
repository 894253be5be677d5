"""A tracking run, from per-frame camera views to a run folder.

:func:`run_tracking` fits every frame of a :class:`~twistcap.sources.base.FrameSource` from the
previous frame's pose (the silhouette ICP of :mod:`twistcap.track.icp`), writes each frame to
the run folder as it is done (:mod:`twistcap.run.folder`), measures the silhouette IoU per
camera at the fitted pose and, when ground truth is given, the joint position and segment
rotation errors; at the end (also after Ctrl-C) it writes ``motion.bvh``, ``joints.trc``,
``joints.c3d``, ``summary.json``, the plots and the overlays (not the overlays after a second
Ctrl-C while the next frame is still being read: see :class:`twistcap.run.ahead.FramesAhead`).
With ``resume`` it continues a run folder from its last frame; because each frame starts from
the previous frame's stored pose (exact in ``poses.npz``), a resumed run gives the same result
as an uninterrupted one.

A frame in which no camera gives a correspondence keeps the previous pose, is counted in
``frames_without_views`` and explained in ``cameras_sat_out``. A frame judged lost
(:func:`twistcap.run.summary.lost_reason`) is counted in ``lost_frames``; with
``stop_when_lost`` the run stops there (status ``lost``). Any other error ends the run with
status ``failed`` (and its ``error``) after writing what was done, then propagates.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.angle_sigma import AngleSigma
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.skinning import skin_vertices
from twistcap.camera import CameraRig
from twistcap.keypoints.sets import KeypointSet, resolve_sides
from twistcap.keypoints.triangulate import triangulate
from twistcap.native import release_free_memory
from twistcap.provenance import versions
from twistcap.run.ahead import FramesAhead, Loaded
from twistcap.run.folder import RUN_FORMAT, RunFolder
from twistcap.run.limb_state import declared_runs, last_good
from twistcap.run.opensim_step import check_opensim, write_opensim
from twistcap.run.options import RunOptions
from twistcap.run.overlays import write_figures
from twistcap.run.record import FrameRecord
from twistcap.run.summary import (
    LOST_PX_PER_DIAGONAL,
    is_lost,
    reference_count,
    summarise,
)
from twistcap.silhouette.views import CameraView, CroppedMask
from twistcap.sources.base import FrameSource, source_keypoints
from twistcap.sources.truth import (
    GroundTruth,
    angle_errors,
    joint_errors_mm,
    rotation_errors_deg,
)
from twistcap.track.icp import (
    KEYPOINT_MIN_CONFIDENCE,
    KEYPOINT_SWAP_CAP_PX,
    MIRROR_RATIO,
    FrameFit,
    IcpOptions,
    NoCorrespondences,
    SilhouetteFitter,
)
from twistcap.track.limb_check import LimbCheck, check_limbs
from twistcap.track.limbs import LIMB_ROOTS, limbs_of
from twistcap.track.recovery import recover_limbs
from twistcap.track.subject_views import (
    confirmed,
    someone_else,
    subject_ious,
    without_cameras,
)

Array = NDArray[np.float64]
Image = NDArray[np.uint8]


# Read frame k + 1 (views and keypoints) in a background thread while frame k is tracked (see
# FramesAhead); the result is the same either way.
READ_AHEAD = True


@dataclass(frozen=True)
class Display:
    """How a run shows itself: a progress bar (on line ``bar_position``; parallel runs use one
    each) and, with ``whole_frames`` (videos), overlays of the views' whole frames side by side
    and one MP4 per camera, else squares around the person."""

    progress: bool = True
    bar_position: int = 0
    whole_frames: bool = False


@dataclass(frozen=True)
class Exported:
    """The form written to ``joints.csv``, ``motion.bvh``, ``joints.trc`` and ``joints.c3d`` and
    compared with the ground truth: ``model``, whose pose ``from_tracked`` makes from the tracked
    model's (e.g. the ball-joint form of a three-revolute pose)."""

    model: BodyModel
    from_tracked: Callable[[Pose], Pose]


def run_tracking(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    initial: Pose,
    out: str | Path,
    fps: float,
    icp: IcpOptions,
    run: RunOptions,
    *,
    exported: Exported | None = None,
    truth: GroundTruth | None = None,
    resume: bool = False,
    described: dict[str, Any] | None = None,
    label: str = "",
    display: Display = Display(),
) -> dict[str, Any]:
    """Track ``source`` with ``model`` (poses in its parameters, starting from ``initial``) and
    write the run folder ``out``; returns the summary (also in ``out/summary.json``), which
    starts with ``described`` (what the caller records of the run). ``exported`` is by default
    ``model`` itself."""
    n_frames = len(source)
    _check_inputs(model, source, truth, fps, icp)
    exported = exported or Exported(model, lambda p: p)
    kset = getattr(source, "keypoint_set", None)
    if run.opensim:  # a body without the marker set's markers is said before anything is written
        check_opensim(exported.model, run)
    fitter, kset = _fitter(model, rig, icp, kset)
    folder = RunFolder(
        out, model, rig, fps, ground_truth=truth is not None, resume=resume,
        export_model=exported.model, to_export=exported.from_tracked, keypoints=kset is not None,
    )  # fmt: skip
    if folder.frames_done > n_frames:
        fitter.close()
        raise ValueError(
            f"{folder.path}: the run has {folder.frames_done} frames but the input only "
            f"{n_frames}; resume needs the same input"
        )
    session = _Session(model, rig, source, fitter, folder, icp, run, exported, truth, display)
    base = {
        "run_format": RUN_FORMAT,
        "label": label,
        **(described or {}),
        "versions": versions(),
        "frames_total": n_frames,
        "resumed_from_frame": folder.frames_done if resume and folder.frames_done else None,
    }
    folder.write_summary({**base, "status": "running"})
    status, failure, source_free = session.track(initial, label)
    summary = {**base, **session.summary(status, failure, source_free)}
    folder.write_summary(summary)
    if status != "failed":
        try:
            write_figures(folder, model, rig, source, run, label, display.whole_frames,
                          overlays=source_free)  # fmt: skip
        except KeyboardInterrupt:  # the tracking is kept; say that the figures are not whole
            summary["overlays_skipped"] = (
                "interrupted while the plots and overlays were written; --resume writes them"
            )
            folder.write_summary(summary)
            raise
    if run.opensim and folder.records and status != "failed":
        write_opensim(folder, run, summary)
    if run.report and folder.records:
        _write_report(folder, summary)
    summary["outputs_written"] = True  # last: every file of the run is there
    folder.write_summary(summary)
    if failure is not None:
        raise failure
    return summary


def _write_report(folder: RunFolder, summary: dict[str, Any]) -> None:
    """``report.html``; a report that cannot be written is said in the summary, not raised (the
    run's files are all there, and ``twistcap report`` can try again)."""
    from twistcap.run.report import write_report

    t0 = time.perf_counter()
    try:
        write_report(folder.path)
    except Exception as e:  # the page is a view of the run: never the reason a run fails
        summary["report_skipped"] = f"{type(e).__name__}: {e}"
    summary.setdefault("timings", {})["report_s_this_session"] = time.perf_counter() - t0


def _check_inputs(
    model: BodyModel, source: FrameSource, truth: GroundTruth | None, fps: float, icp: IcpOptions
) -> None:
    n_frames = len(source)
    if n_frames == 0:
        raise ValueError("the sequence has no frames")
    if truth is not None and truth.joints_world.shape[0] < n_frames:
        raise ValueError(
            f"ground truth has {truth.joints_world.shape[0]} frames, the sequence {n_frames}"
        )
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if icp.recover_limbs and not limbs_of(model):
        raise ValueError(
            f"limb recovery is on, but the model has none of the limbs {list(LIMB_ROOTS)}"
        )


def _fitter(
    model: BodyModel, rig: CameraRig, icp: IcpOptions, kset: KeypointSet | None
) -> tuple[SilhouetteFitter, KeypointSet | None]:
    """The frame fitter and the keypoint set it uses: a model without the keypoints' joints can
    still be tracked from the silhouettes (there is then no keypoint reprojection to report)."""
    try:
        return SilhouetteFitter(model, rig, icp, kset), kset
    except ValueError:
        if kset is None or icp.cues not in ("auto", "silhouettes"):
            raise
        return SilhouetteFitter(model, rig, icp), None


class _Session:
    """One session of a run: tracks the frames not done yet, keeps what each one gave."""

    def __init__(self, model: BodyModel, rig: CameraRig, source: FrameSource,
                 fitter: SilhouetteFitter, folder: RunFolder, icp: IcpOptions,
                 run: RunOptions, exported: Exported, truth: GroundTruth | None,
                 display: Display) -> None:  # fmt: skip
        self.model, self.rig, self.source, self.fitter = model, rig, source, fitter
        self.folder, self.icp, self.run, self.exported = folder, icp, run, exported
        self.truth, self.display = truth, display
        self.sigma = AngleSigma(folder.anatomy, model.skeleton, exported.from_tracked)
        self.limbs = limbs_of(model)
        diagonal = max(float(np.hypot(c.width, c.height)) for c in rig)
        self.lost_px = LOST_PX_PER_DIAGONAL * diagonal
        self.reference = reference_count(folder.records)
        self.numbers = list(getattr(source, "frames", range(len(source))))  # input frame numbers
        self.recoveries: dict[str, Any] = {}  # this session's limb recoveries, by frame number
        self.last_good = last_good(folder.records, self.limbs)  # for the limb restarts
        self.declared = declared_runs(folder.records, self.limbs)  # and when they are due
        self.predicted: tuple[CroppedMask, ...] | None = None  # the body, last frame's pose
        self.t_other = 0.0
        self.wall = 0.0

    def _load(self, k: int) -> Loaded:
        views = self.source.views(k)
        if len(views) != len(self.rig):
            raise ValueError(f"frame {k}: {len(views)} camera views, the rig has {len(self.rig)}")
        return views, source_keypoints(self.source, k, len(self.rig))

    def track(self, initial: Pose, label: str) -> tuple[str, BaseException | None, bool]:
        """Track every frame not done: the status, the error that ended the session (or
        ``None``), and whether the source is free (no frame still being read)."""
        from tqdm import tqdm

        n, start = len(self.source), self.folder.frames_done
        pose = initial if start == 0 else self.folder.records[-1].pose
        bar = tqdm(total=n, initial=start, disable=not self.display.progress,
                   desc=label or "tracking", unit="frame", leave=False,
                   position=self.display.bar_position)  # fmt: skip
        frames = FramesAhead(self._load, n, READ_AHEAD)
        status, failure = "complete", None
        t_start = time.perf_counter()
        try:
            for k in range(start, n):
                fit = self._frame(k, pose, *frames.take(k))
                bar.update(1)
                pose = fit.pose
                if self.run.stop_when_lost and is_lost(fit, self.reference, self.lost_px):
                    status = "lost"
                    break
        except KeyboardInterrupt as e:
            status, failure = "interrupted", e
        except Exception as e:  # keep what is done, say so, then let the error through
            status, failure = "failed", e
        finally:
            bar.close()
            self.fitter.close()
            self.folder.flush()
        # nothing may read the source after the run, nor beside the overlays: wait for a frame
        # still being read (after Ctrl-C too; a second Ctrl-C stops waiting)
        if status == "interrupted" and self.display.progress and frames.reading():
            print("stopping: waiting for the frame being read (Ctrl-C again to leave it)",
                  file=sys.stderr)  # fmt: skip
        source_free = frames.settle()
        if frames.interrupted and failure is None:
            status, failure = "interrupted", KeyboardInterrupt()
        self.wall = time.perf_counter() - t_start
        return status, failure, source_free

    def _frame(
        self, k: int, pose: Pose, views: list[CameraView], detections: Array | None
    ) -> FrameFit:
        """Fit frame ``k`` from ``pose`` and write it to the run folder."""
        t0 = time.perf_counter()
        rig = self.rig
        views, used, subject, probe = self._subject_views(pose, views, detections)
        notes = {rig[c].name: v.note for c, v in enumerate(views) if v.contour is None}
        try:
            fit = probe or self.fitter.fit([v.contour for v in views], pose, used)
        except NoCorrespondences as e:  # no camera gave a match: keep the pose, say why
            fit = FrameFit(pose, 0, 0, np.nan, np.zeros(len(rig), np.int64), np.nan)
            notes["fit"] = str(e)
        check = None  # the kept fit's limb check, when the recovery made it
        if self.icp.recover_limbs and fit.rounds > 0:
            fit, check = self._recovered(k, views, fit, used)
        seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        if self.reference is None and fit.correspondences.sum() > 0:
            self.reference = int(fit.correspondences.sum())
        m = self._measures(fit, views, (detections, used), k, check)
        self.folder.write(
            FrameRecord(
                int(self.numbers[k]), fit.pose, m["joints"], fit.rounds, fit.iterations,
                fit.residual_px, fit.condition, seconds, fit.correspondences, m["iou"],
                m["error"], m["rotation"], m["keypoint_px"], m["swapped"], m["triangulation"],
                index=k, notes=json.dumps(notes) if notes else "", angle_sigma=m["sigma"],
                angle_error=m["angle_error"], limb_outside=m["check"].outside_share,
                unexplained=m["check"].unexplained_share, lost_limbs=" ".join(m["check"].lost),
                subject_iou=subject,
            )
        )  # fmt: skip
        self.predicted = m["check"].model_px
        lost = m["check"].lost
        self.last_good.update({limb.name: fit.pose for limb in self.limbs if limb.name not in lost})
        self.declared = {n: self.declared[n] + 1 if n in lost else 0 for n in self.declared}
        self.t_other += time.perf_counter() - t1
        return fit

    def _subject_views(
        self, pose: Pose, views: list[CameraView], detections: Array | None
    ) -> tuple[list[CameraView], Array | None, Array, FrameFit | None]:
        """The views and keypoints to fit, without the cameras whose silhouette is someone
        else's (``track.subject_views``), each camera's ``subject_iou``, and the frame's fit
        when the second judgement already made it from exactly those views (else ``None``)."""
        if self.predicted is None:
            if self.folder.frames_done == 0:  # a run's first frame: nothing fitted to compare
                return views, detections, np.full(len(views), np.nan), None
            self.predicted = check_limbs(self.model, self.rig, pose, views, self.limbs).model_px
        subject = subject_ious(self.predicted, views)
        flags = someone_else(subject)
        if not flags.any():
            return views, detections, subject, None
        # judged again against the body fitted without them
        probe_views, probe_kp = without_cameras(views, detections, flags, subject)
        mirrored = self.fitter.last_mirrored.copy()
        try:
            probe = self.fitter.fit([v.contour for v in probe_views], pose, probe_kp)
        except NoCorrespondences:  # nothing to fit without them: they stay out
            self.fitter.last_mirrored = mirrored
            return probe_views, probe_kp, subject, None
        after = check_limbs(self.model, self.rig, probe.pose, views, self.limbs)
        kept = confirmed(flags, subject_ious(after.model_px, views))
        if (kept == flags).all():  # the frame's fit is the probe's: the same views and start
            return probe_views, probe_kp, subject, probe
        self.fitter.last_mirrored = mirrored  # a fit from other views: the probe leaves no trace
        return (*without_cameras(views, detections, kept, subject), subject, None)

    def _recovered(
        self, k: int, views: list[CameraView], fit: FrameFit, detections: Array | None
    ) -> tuple[FrameFit, LimbCheck]:
        fit, rec = recover_limbs(self.fitter, views, fit, detections, self.last_good,
                                 self.declared)  # fmt: skip
        if rec.suspects:
            self.recoveries[str(int(self.numbers[k]))] = {
                "suspects": list(rec.suspects), "replaced_by": rec.replaced_by,
                "start": rec.start, "iou_before": round(rec.iou_before, 4),
                "iou_after": round(rec.iou_after, 4), "restarts": rec.restarts,
            }  # fmt: skip
        return fit, rec.check

    def _measures(
        self,
        fit: FrameFit,
        views: list[CameraView],
        keypoints: tuple[Array | None, Array | None],
        k: int,
        check: LimbCheck | None = None,
    ) -> dict[str, Any]:
        """What frame ``k``'s record holds besides the fit: the exported joints, the silhouette
        IoU per camera (from ``check``, the fit's limb check, when given), the keypoint figures
        (``keypoints``: the frame's detections and those the fit used; the triangulation checks
        them all, the model's distance those it used), and the errors against the truth."""
        detections, used = keypoints
        model, rig, exported = self.model, self.rig, self.exported
        kin_tracked = model.kinematics(fit.pose)
        exports_itself = exported.model is model
        kin = kin_tracked if exports_itself else exported.model.kinematics(
            exported.from_tracked(fit.pose))  # fmt: skip
        if check is None:
            verts = skin_vertices(kin_tracked, model.mesh)
            check = check_limbs(model, rig, fit.pose, views, self.limbs, (kin_tracked, verts))
        out: dict[str, Any] = dict.fromkeys(
            ("keypoint_px", "swapped", "triangulation", "error", "rotation")
        )
        out.update(joints=kin.centres_world, iou=check.iou, angle_error=None, check=check,
                   sigma=self.sigma.sigmas(fit.pose, fit.covariance))  # fmt: skip
        if detections is not None:
            e = triangulate(rig, detections).reprojection_px  # (C, K), dropped views too
            out["triangulation"] = _row_stat(e, np.nanmedian)
            kpp = self.fitter.keypoint_points
            if kpp is not None:
                _, d, out["swapped"] = resolve_sides(
                    rig, kpp, self.fitter.keypoint_set, kin_tracked, used,
                    KEYPOINT_MIN_CONFIDENCE, KEYPOINT_SWAP_CAP_PX, MIRROR_RATIO,
                )  # fmt: skip
                out["keypoint_px"] = _row_stat(d, np.nanmean)
        if self.truth is not None:
            out["error"] = joint_errors_mm(kin.centres_world, self.truth.joints_world[k])
            R = self.truth.rotations_world
            out["rotation"] = (
                np.full(kin.centres_world.shape[0], np.nan) if R is None
                else rotation_errors_deg(kin.G_world_segment[:, :3, :3], R[k])
            )  # fmt: skip
            if self.truth.angles is not None:
                anatomy = self.folder.anatomy
                values = anatomy.angles([exported.from_tracked(fit.pose)])[0][0]
                out["angle_error"] = angle_errors(values, self.truth.angles[k], anatomy.units)
        return out

    def summary(self, status: str, failure: BaseException | None, source_free: bool) -> dict:
        """The summary's entries after the session (besides those it began with)."""
        folder, fitter = self.folder, self.fitter
        recs = folder.records
        exports_skipped = folder.write_motion()
        release_free_memory()  # the exports' whole-run arrays
        fit_s = float(recs.column("seconds").sum())
        out: dict[str, Any] = {
            "status": status,
            **({"error": str(failure)} if status == "failed" else {}),
            **summarise(
                recs,
                self.exported.model.skeleton.names,
                self.rig.names,
                self.lost_px,
                self.reference,
                folder.anatomy.names,
            ),
            "fps": len(recs) / fit_s if fit_s > 0 else None,
            "cameras_sat_out": {
                str(f): json.loads(str(n))
                for f, n in zip(recs.column("frame"), recs.column("notes"), strict=True)
                if n
            },
        }
        if exports_skipped:
            out["exports_skipped"] = exports_skipped
        if not source_free and status != "failed":
            out["overlays_skipped"] = "interrupted twice while the next frame was being read"
        if self.icp.recover_limbs:
            out["limb_recoveries_this_session"] = self.recoveries
            out["limbs_replaced_this_session"] = sum(
                1 for r in self.recoveries.values() if r["replaced_by"]
            )
        out["timings"] = {
            "wall_s_this_session": self.wall,
            "tracking_s_per_stage_this_session": dict(fitter.timings),
            "metrics_and_writing_s_this_session": self.t_other,
        }
        return out


def _row_stat(x: Array, stat: Callable[..., Any]) -> Array:
    """``stat`` of each row of ``x`` ``(C, K)`` over its finite entries, NaN for a row without."""
    return np.array([stat(r) if np.isfinite(r).any() else np.nan for r in x])
