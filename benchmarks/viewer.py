"""What ``motion.glb`` and ``report.html`` cost: their sizes and writing times for a 100- and a
1,000-frame run, beside the BVH's writing time in the same run (the baseline) and the tracking
time per frame they are spread over. The run folders are written from the generated fast arm
rotations' poses (no tracking), so only the writing is timed."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from twistcap.body import load_default_human
from twistcap.camera import studio_ring
from twistcap.export.bvh import write_bvh
from twistcap.export.gltf import write_glb
from twistcap.run.clock import run_times_s
from twistcap.run.folder import RUN_FORMAT, RunFolder
from twistcap.run.record import FrameRecord
from twistcap.run.report import write_report
from twistcap.synth.motions import fast_arm_rotations

FPS = 60.0
SIZE_GOAL_MB = 20.0  # the goal for 1,000 frames of the decimated body


def _folder(path: Path, n_frames: int) -> RunFolder:
    """A run folder holding ``n_frames`` frames of the arm rotations as if tracked."""
    model = load_default_human("decimated")
    rig = studio_ring(8)
    folder = RunFolder(path, model, rig, FPS)
    C = len(rig)
    folder.write_many([
        FrameRecord(k, pose, model.joint_centres(pose), 5, 12, 0.8, 40.0, 0.1, np.full(C, 900),
                    np.full(C, 0.95))
        for k, pose in enumerate(fast_arm_rotations(model, n_frames))
    ])  # fmt: skip
    folder.write_summary({"run_format": RUN_FORMAT, "status": "complete", "frames": n_frames,
                          "frames_total": n_frames})  # fmt: skip
    return folder


def _bench_one(n: int, report: Callable[..., None],
               measure: Callable[..., tuple[float, float]]) -> None:  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        folder = _folder(Path(tmp) / "run", n)
        poses = folder.poses
        times = run_times_s(np.arange(n), FPS)
        glb = folder.path / "motion.glb"
        note = "baseline: motion.bvh of the same frames"
        bvh_best, _ = measure(lambda: write_bvh(folder.path / "m.bvh", folder.model, poses, FPS),
                              repeat=3)  # fmt: skip
        best, med = measure(lambda: write_glb(glb, folder.model, poses, times, folder.rig),
                            repeat=3)  # fmt: skip
        mb = glb.stat().st_size / 1e6
        report(f"motion.glb, {n} frames ({mb:.2f} MB)", best, med, baseline=bvh_best, note=note)
        best, med = measure(lambda: write_report(folder.path), repeat=3)
        mb_html = (folder.path / "report.html").stat().st_size / 1e6
        report(f"report.html, {n} frames ({mb_html:.2f} MB)", best, med,
               goal=f"goal: under {SIZE_GOAL_MB:g} MB at 1,000 frames", baseline=bvh_best,
               note=note)  # fmt: skip


def bench_viewer(report: Callable[..., None], measure: Callable[..., tuple[float, float]]) -> None:
    for n in (100, 1000):
        _bench_one(n, report, measure)
