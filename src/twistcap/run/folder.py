"""The run folder: what one tracking run leaves for users and scripts, written frame by frame.

Layout (``DIR/``):

* ``summary.json``: settings, versions, metrics, timings and the run's ``status`` (``running``,
  ``complete``, ``interrupted``, ``lost``, or ``failed`` with its ``error``); rewritten at the
  start and the end of a run.
* ``joints.csv``: ``frame,joint,x,y,z``, metres, world frame (z up), one row per joint and frame.
* ``poses.npz``: the absolute pose of every frame done: ``root`` ``(N, 4, 4)``, ``rotations``
  ``(N, J, 3, 3)``, ``angles`` ``(N, J, 2)``, ``params`` ``(N, n_dof)`` (the flat vector: root
  twist, ball-joint rotation vectors, angles; labels in ``dof_labels``; joints in
  ``joint_names``), ``joints_world`` ``(N, Je, 3)`` (the export model's joints, named in
  ``export_joint_names``), ``frame`` ``(N,)`` (the input's frame numbers), ``index`` ``(N,)``
  (positions in the run's input), ``notes``, ``camera_names``, ``fps``; and the diagnostics as
  arrays (the columns of ``diagnostics.csv``; ``joint_error_mm`` and ``rotation_error_deg``
  ``(N, J)`` with ground truth; ``keypoint_px`` ``(N, C)`` and ``keypoint_swapped`` with
  keypoints), ``angle_sigma`` ``(N, A)`` (1-sigma of each anatomical angle, named in
  ``angle_names``) and, with the studio's truth, ``angle_error`` ``(N, A)``.
  Rewritten atomically after a frame when the last rewrite took at most
  :data:`SAVE_SHARE` of the time since, and when the run ends: after every frame of a short
  run, every few frames of a long one (a rewrite costs in proportion to the frames done). It is
  the record a resumed run continues from; the CSV rows of frames after it are dropped and
  tracked again.
* ``diagnostics.csv``: per frame: ICP rounds, solver iterations, mean match distance (px),
  condition number of A, seconds, correspondences and silhouette IoU per camera, and the errors
  against ground truth when there is one; with keypoints, the mean distance per camera between
  the detected keypoints and the projections of their model points at the fitted pose (px; a
  view whose detector swapped left and right is measured swapped, and named in
  ``keypoints_swapped``), and per camera the median reprojection error of the keypoints
  triangulated from the frame's detections alone, ``triangulation_px_<camera>`` (a check of the
  calibration; views the triangulation left out count too, so a wrong camera shows).
* ``motion.bvh``: the motion for Blender and other tools (see :mod:`twistcap.export.bvh`).
* ``joints.trc``: the joint centres as TRC markers, for OpenSim and other biomechanics tools
  (OpenSim's y-up axes; see :mod:`twistcap.export.trc`).
* ``joints.c3d``: the same points as C3D, the labs' binary format (our z-up axes, millimetres;
  see :mod:`twistcap.export.c3d`).
* ``angles.csv`` and ``angles.mot``: the anatomical angles with their 1-sigma, for spreadsheets
  and OpenSim (see :mod:`twistcap.export.angles` and :mod:`twistcap.body.anatomy`).
* ``motion.glb``: the skinned body, its skeleton and the cameras, animated, as glTF 2.0 (see
  :mod:`twistcap.export.gltf`).
* ``plots/`` and ``overlays/``: written at the end (see :mod:`twistcap.export.figures`).
"""

from __future__ import annotations

import csv
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.anatomy import anatomy_of
from twistcap.body.angle_sigma import SIGMA_CAP_DEG, SIGMA_CAP_M
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.camera import CameraRig
from twistcap.native import release_free_memory
from twistcap.run.clock import input_step, run_times_s
from twistcap.run.record import FrameRecord, shares
from twistcap.run.table import FrameTable
from twistcap.textfiles import atomic_write, write_json
from twistcap.track.limbs import limbs_of

Array = NDArray[np.float64]

SUMMARY = "summary.json"
JOINTS = "joints.csv"
POSES = "poses.npz"
SAVE_SHARE = 0.1  # of a run's time, at most, spent rewriting poses.npz
# seconds between two hand-backs of the C heap's free memory after a rewrite: each rewrite copies
# every column, and a hand-back after every one costs the tracking its reused pages
TRIM_EVERY_S = 10.0
DIAGNOSTICS = "diagnostics.csv"
MOTION = "motion.bvh"
MARKERS = "joints.trc"
MARKERS_C3D = "joints.c3d"
MOTION_GLB = "motion.glb"
ANGLES = "angles.csv"
ANGLES_MOT = "angles.mot"
REPORT = "report.html"
OPENSIM_DIR = "opensim"
RUN_FILES = (SUMMARY, JOINTS, POSES, DIAGNOSTICS, MOTION, MARKERS, MARKERS_C3D, MOTION_GLB,
             ANGLES, ANGLES_MOT, REPORT)  # fmt: skip
RUN_FORMAT = 5  # summary.json's run_format: the layout of a run folder that --resume continues


def camera_arrays(rig: CameraRig) -> dict[str, np.ndarray]:
    """The calibration as ``poses.npz`` keeps it: ``camera_K`` ``(C, 3, 3)``, ``camera_dist``
    ``(C, 5)``, ``camera_R_cam_world`` ``(C, 3, 3)``, ``camera_t_cam_world`` ``(C, 3)``,
    ``camera_size`` ``(C, 2)`` (width, height, pixels)."""
    return {
        "camera_K": np.array([c.K for c in rig]),
        "camera_dist": np.array([c.dist for c in rig]),
        "camera_R_cam_world": np.array([c.R_cam_world for c in rig]),
        "camera_t_cam_world": np.array([c.t_cam_world for c in rig]),
        "camera_size": np.array([(c.width, c.height) for c in rig], dtype=np.int64),
    }


class RunFolder:
    """Writes (and, with ``resume``, reopens) one run folder for ``model`` seen by ``rig``;
    ``ground_truth`` adds the error columns, ``keypoints`` the keypoint reprojection columns.
    ``poses.npz`` holds ``model``'s parameters; ``joints.csv``, ``motion.bvh``, ``joints.trc``
    and ``joints.c3d`` are written for ``export_model`` (default ``model``), whose pose
    ``to_export`` makes from ``model``'s (e.g. the ball-joint form of a three-revolute pose),
    and ``FrameRecord.joints_world`` must follow its joint order."""

    def __init__(
        self,
        path: str | Path,
        model: BodyModel,
        rig: CameraRig,
        fps: float,
        ground_truth: bool = False,
        resume: bool = False,
        export_model: BodyModel | None = None,
        to_export: Callable[[Pose], Pose] | None = None,
        keypoints: bool = False,
    ) -> None:
        self.path = Path(path)
        self.keypoints = keypoints
        self.model = model
        self.export_model = export_model or model
        self.to_export = to_export or (lambda p: p)
        self.rig = rig
        self.cameras = rig.names
        self.fps = float(fps)
        self.ground_truth = ground_truth
        self.records = FrameTable()
        self.anatomy = anatomy_of(self.export_model)
        self.limbs = tuple(limb.name for limb in limbs_of(model))
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / "plots").mkdir(exist_ok=True)
        (self.path / "overlays").mkdir(exist_ok=True)
        self._saved = 0  # frames poses.npz holds
        self._save_s, self._saved_at = 0.0, 0.0  # the last rewrite's duration and end
        self._trimmed_at = 0.0  # when the free memory was last handed back
        if resume and (self.path / POSES).exists():
            self._reopen()
        else:
            for name in RUN_FILES[1:]:
                (self.path / name).unlink(missing_ok=True)
            shutil.rmtree(self.path / OPENSIM_DIR, ignore_errors=True)
            # a new run over an old folder: the old run's figures go too (not a resumed run's,
            # whose figures are rewritten at the end anyway)
            for pattern in ("overlays/*.png", "overlays/*.mp4", "plots/*.png"):
                for f in self.path.glob(pattern):
                    f.unlink()
            self._write_header(JOINTS, ["frame", "joint", "x", "y", "z"])
            self._write_header(DIAGNOSTICS, self.diagnostic_columns())

    # --- columns -------------------------------------------------------------------------
    def diagnostic_columns(self) -> list[str]:
        cols = ["frame", "rounds", "iterations", "residual_px", "condition", "seconds"]
        cols += [f"correspondences_{c}" for c in self.cameras]
        cols += [f"iou_{c}" for c in self.cameras]
        cols += [f"outside_{n}" for n in self.limbs]
        cols += [f"unexplained_{c}" for c in self.cameras] + ["lost_limbs"]
        cols += [f"subject_iou_{c}" for c in self.cameras]
        if self.keypoints:
            cols += [f"keypoint_px_{c}" for c in self.cameras]
            cols += ["keypoints_swapped"]
            cols += [f"triangulation_px_{c}" for c in self.cameras]
        if self.ground_truth:
            cols += ["mpjpe_mm", "max_joint_error_mm", "worst_joint", "mean_rotation_error_deg"]
        return cols

    def _write_header(self, name: str, columns: list[str]) -> None:
        with open(self.path / name, "w", newline="") as f:
            csv.writer(f).writerow(columns)

    # --- resume --------------------------------------------------------------------------
    @property
    def frames_done(self) -> int:
        return len(self.records)

    @property
    def poses(self) -> list[Pose]:
        return self.records.poses()

    def _reopen(self) -> None:
        sk = self.model.skeleton
        where = self.path / POSES
        try:
            with np.load(where) as z:
                names = [str(n) for n in z["joint_names"]]
                if names != list(sk.names):
                    raise RuntimeError(
                        f"{where}: the run was made with joints {names}, "
                        f"not this model's {list(sk.names)}"
                    )
                cols = {k: z[k] for k in z.files}
        except RuntimeError as e:
            raise ValueError(str(e)) from None
        except Exception as e:  # a truncated or foreign file: say so, whatever numpy raised
            raise ValueError(f"{where}: cannot resume from it ({type(e).__name__}: {e})") from None
        needed = {"frame", "root", "rotations", "angles", "joints_world", "rounds", "iterations",
                  "residual_px", "condition", "seconds", "correspondences", "iou",
                  "camera_names", "fps", "index", "notes", "angle_sigma", "limb_outside_share",
                  "unexplained_share", "lost_limbs", "subject_iou"}  # fmt: skip
        missing = sorted(needed - set(cols))
        if missing:
            raise ValueError(f"{where}: cannot resume from it (missing arrays {missing})")
        cams = [str(c) for c in cols["camera_names"]]
        if cams != list(self.cameras):
            raise ValueError(
                f"{where}: the run was made with cameras {cams}, not {list(self.cameras)}"
            )
        if float(cols["fps"]) != self.fps:
            raise ValueError(
                f"{where}: the run was made at {float(cols['fps'])} fps, not {self.fps}"
            )
        gt = "joint_error_mm" in cols
        if gt != self.ground_truth:
            raise ValueError(
                f"{where}: the run was made {'with' if gt else 'without'} ground truth"
            )
        kp = "keypoint_px" in cols
        if kp != self.keypoints:
            raise ValueError(f"{where}: the run was made {'with' if kp else 'without'} keypoints")
        for k in range(cols["frame"].size):
            pose = Pose(cols["root"][k], cols["rotations"][k], cols["angles"][k])
            self.records.append(
                FrameRecord(
                    int(cols["frame"][k]),
                    pose,
                    cols["joints_world"][k],
                    int(cols["rounds"][k]),
                    int(cols["iterations"][k]),
                    float(cols["residual_px"][k]),
                    float(cols["condition"][k]),
                    float(cols["seconds"][k]),
                    cols["correspondences"][k],
                    cols["iou"][k],
                    cols["joint_error_mm"][k] if gt else None,
                    cols["rotation_error_deg"][k] if gt else None,
                    cols["keypoint_px"][k] if kp else None,
                    cols["keypoint_swapped"][k] if kp else None,
                    cols["triangulation_px"][k] if kp else None,
                    int(cols["index"][k]),
                    str(cols["notes"][k]),
                    cols["angle_sigma"][k],
                    cols["angle_error"][k] if "angle_error" in cols else None,
                    cols["limb_outside_share"][k],
                    cols["unexplained_share"][k],
                    str(cols["lost_limbs"][k]),
                    cols["subject_iou"][k],
                ),
                params=pose.to_vector(sk),
            )
        # the CSV files are rewritten from the records: whatever a killed run left half-written
        # in them is replaced by exactly what poses.npz holds
        self._write_header(JOINTS, ["frame", "joint", "x", "y", "z"])
        self._write_header(DIAGNOSTICS, self.diagnostic_columns())
        self._append_csv(self.records)
        self._saved = len(self.records)

    # --- writing -------------------------------------------------------------------------
    def _joint_rows(self, rec: FrameRecord) -> list[list[Any]]:
        names = self.export_model.skeleton.names
        return [
            [rec.frame, name, f"{x[0]:.6f}", f"{x[1]:.6f}", f"{x[2]:.6f}"]
            for name, x in zip(names, rec.joints_world, strict=True)
        ]

    def _diagnostic_row(self, rec: FrameRecord) -> list[Any]:
        names = self.export_model.skeleton.names
        row: list[Any] = [
            rec.frame,
            rec.rounds,
            rec.iterations,
            f"{rec.residual_px:.4f}",
            f"{rec.condition:.4g}",
            f"{rec.seconds:.4f}",
        ]
        row += [int(c) for c in rec.correspondences]
        row += ["" if not np.isfinite(v) else f"{v:.4f}" for v in rec.iou]
        row += shares(rec.limb_outside, len(self.limbs))
        row += shares(rec.unexplained, len(self.cameras)) + [rec.lost_limbs]
        row += shares(rec.subject_iou, len(self.cameras))
        if self.keypoints:
            kpx = rec.keypoint_px if rec.keypoint_px is not None else np.full(len(rec.iou), np.nan)
            row += ["" if not np.isfinite(v) else f"{v:.3f}" for v in kpx]
            sw = rec.keypoint_swapped
            row += [
                " ".join(c for c, s in zip(self.cameras, sw, strict=True) if s)
                if sw is not None
                else ""
            ]
            t = rec.triangulation_px
            t = t if t is not None else np.full(len(rec.iou), np.nan)
            row += ["" if not np.isfinite(v) else f"{v:.3f}" for v in t]
        if self.ground_truth:
            e = rec.joint_error_mm
            e = e if e is not None else np.full(len(names), np.nan)
            r = rec.rotation_error_deg
            row += [
                f"{np.mean(e):.3f}",
                f"{np.max(e):.3f}",
                names[int(np.argmax(e))],
                "" if r is None else f"{np.mean(r):.3f}",
            ]
        return row

    def _append_csv(self, recs: Sequence[FrameRecord]) -> None:
        with open(self.path / JOINTS, "a", newline="") as f:
            w = csv.writer(f)
            for rec in recs:
                w.writerows(self._joint_rows(rec))
        with open(self.path / DIAGNOSTICS, "a", newline="") as f:
            csv.writer(f).writerows([self._diagnostic_row(rec) for rec in recs])

    def write(self, rec: FrameRecord) -> None:
        """Append one frame to every per-frame file."""
        self.write_many([rec])

    def write_many(self, recs: Sequence[FrameRecord]) -> None:
        """Append frames to every per-frame file (a run writes each frame as it is done:
        :meth:`write`); ``poses.npz`` is rewritten when that costs at most :data:`SAVE_SHARE`
        of the time since its last rewrite, and by :meth:`flush`."""
        self._append_csv(recs)
        for rec in recs:
            self.records.append(rec, params=rec.pose.to_vector(self.model.skeleton))
        if time.perf_counter() - self._saved_at >= self._save_s / SAVE_SHARE:
            self._save_poses()

    def flush(self) -> None:
        """``poses.npz`` with every frame written (a run calls it when it ends, however)."""
        if self._saved != len(self.records):
            self._save_poses()

    def _save_poses(self) -> None:
        t0 = time.perf_counter()

        def write(p: Path) -> None:
            arrays = self._pose_arrays()  # before the file is opened: no empty file if it fails
            with open(p, "wb") as f:
                np.savez(f, **arrays)

        atomic_write(self.path / POSES, write)
        if t0 - self._trimmed_at >= TRIM_EVERY_S:  # the copies of every column made for the file
            release_free_memory()
            self._trimmed_at = t0
        self._saved, self._saved_at = len(self.records), time.perf_counter()
        self._save_s = self._saved_at - t0

    def _pose_arrays(self) -> dict[str, np.ndarray]:
        """``poses.npz``'s arrays from the records."""
        sk, t = self.model.skeleton, self.records
        N, C, L = len(t), len(self.cameras), len(self.limbs)
        nan_c = np.full(C, np.nan)
        per_frame = ("frame", "index", "notes", "joints_world", "rounds", "iterations",
                     "residual_px", "condition", "seconds", "correspondences", "iou",
                     "lost_limbs")  # fmt: skip
        arrays = {
            **{name: t.column(name) for name in per_frame},
            "root": t.column("pose.root"),
            "rotations": t.column("pose.rotations"),
            "angles": t.column("pose.angles"),
            "params": t.column("params"),
            "export_joint_names": np.array(self.export_model.skeleton.names),
            "export_joint_parents": self.export_model.skeleton.parents.astype(np.int64),
            "joint_names": np.array(sk.names),
            "dof_labels": np.array(sk.dof_labels()),
            "camera_names": np.array(self.cameras),
            "angle_names": np.array(self.anatomy.names),
            "limb_names": np.array(self.limbs, dtype=str),
            "limb_outside_share": t.filled("limb_outside", np.full(L, np.nan)),
            "unexplained_share": t.filled("unexplained", nan_c),
            "subject_iou": t.filled("subject_iou", nan_c),
            "angle_sigma": self.angle_sigma(),
            **camera_arrays(self.rig),
            "fps": np.float64(self.fps),
        }
        if self.ground_truth:
            arrays["joint_error_mm"] = t.column("joint_error_mm")
            arrays["rotation_error_deg"] = t.column("rotation_error_deg")
            if N and t.given("angle_error")[0]:
                arrays["angle_error"] = t.column("angle_error")
        if self.keypoints:
            arrays["keypoint_px"] = t.filled("keypoint_px", nan_c)
            arrays["keypoint_swapped"] = t.filled("keypoint_swapped", np.zeros(C, bool))
            arrays["triangulation_px"] = t.filled("triangulation_px", nan_c)
        return arrays

    def input_clock(self) -> tuple[NDArray[np.int64], int]:
        """The records' input frame numbers and the stride between them (:func:`input_step`):
        a frame's time on the input's clock is ``frame / (fps * stride)``, as in joints.trc."""
        frames, index = self.records.column("frame"), self.records.column("index")
        return frames, input_step(frames, index)

    def angle_sigma(self) -> Array:
        """``(N, A)`` the records' angle sigmas (the cap, undetermined, where a frame has none)."""
        cap = np.where(np.array(self.anatomy.units) == "deg", SIGMA_CAP_DEG, SIGMA_CAP_M)
        return self.records.filled("angle_sigma", cap)

    def export_poses(self) -> list[Pose]:
        """Every frame's pose for the export model."""
        return [self.to_export(p) for p in self.records.poses()]

    def write_motion(self) -> dict[str, str]:
        """``motion.bvh``, ``joints.trc``, ``joints.c3d``, ``motion.glb``, ``angles.csv`` and
        ``angles.mot`` from every frame done. An export that cannot hold the run (e.g. C3D's 65535
        frames) or cannot be written is left out, not raised: the run's other files and its
        summary are still written.
        Returns the file names left out, each with why. With a stride (every n-th input
        frame), the TRC's times and the C3D's frame numbers stay on the input's clock."""
        from twistcap.export.angles import write_angles_csv, write_mot
        from twistcap.export.bvh import write_bvh
        from twistcap.export.c3d import write_c3d
        from twistcap.export.gltf import write_glb
        from twistcap.export.trc import write_trc

        skipped: dict[str, str] = {}
        if not self.records:
            return skipped
        poses = self.export_poses()
        names = self.export_model.skeleton.names
        joints = self.records.column("joints_world")
        frames, step = self.input_clock()
        index = self.records.column("index")
        times_s = run_times_s(index, self.fps)
        values, flags = self.anatomy.angles(poses)  # decomposed here, for the files only
        clock_s = frames / (self.fps * step)  # the input's clock, as joints.trc's and OpenSim's
        exports = (
            (MOTION, lambda p: write_bvh(p, self.export_model, poses, self.fps)),
            # rows at the run's rate, times on the input's clock
            (MARKERS, lambda p: write_trc(p, names, joints, self.fps, frames, self.fps * step)),
            # C3D's frames are consecutive samples at its rate: the run's, numbered as the input's
            (MARKERS_C3D, lambda p: write_c3d(p, names, joints, self.fps, frames // step)),
            (MOTION_GLB, lambda p: write_glb(p, self.export_model, poses, times_s, self.rig)),
            (
                ANGLES,
                lambda p: write_angles_csv(
                    p, self.anatomy, frames, clock_s, values, self.angle_sigma(), flags
                ),
            ),
            (ANGLES_MOT, lambda p: write_mot(p, self.anatomy, clock_s, values)),
        )
        for name, write in exports:
            try:
                write(self.path / name)
            except (ValueError, OSError) as e:
                skipped[name] = f"{type(e).__name__}: {e}"
                try:
                    (self.path / name).unlink(missing_ok=True)  # not a stale file from before
                except OSError:
                    pass  # said in the summary already
        return skipped

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_json(self.path / SUMMARY, summary)
