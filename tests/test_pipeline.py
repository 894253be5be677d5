"""Tracking runs into run folders: contents checked against independent computations, resume
after an interruption, cameras that sit frames out."""

from __future__ import annotations

import csv
import json
import signal
import threading
import time

import cv2
import numpy as np
import pytest

import twistcap.run.tracking as pipeline
from twistcap.body import three_revolute_variant
from twistcap.camera import studio_ring
from twistcap.export.bvh import BVH_FROM_OURS
from twistcap.run.tracking import Display, Exported, RunOptions, run_tracking
from twistcap.silhouette.views import CameraView, CroppedMask, iou, observe
from twistcap.sources.studio import StudioSource
from twistcap.synth.bvh import load_bvh
from twistcap.synth.motions import fast_arm_rotations
from twistcap.track.icp import IcpOptions

try:
    import ezc3d
except ImportError:  # the dev extra has it
    ezc3d = None

RIG = studio_ring(4)
FAST = RunOptions(overlay_video=False, overlay_every=100)
ICP = IcpOptions()
QUIET = Display(progress=False)


@pytest.fixture(scope="module")
def motion(human):
    return fast_arm_rotations(human, 6)


def _run(human, poses, out, source=None, **kw):
    source = source or StudioSource(human, RIG, poses)
    opts = kw.pop("options", FAST)
    return run_tracking(human, RIG, source, poses[0], out, 60.0, ICP, opts, truth=source.truth(),
                        display=QUIET, **kw)  # fmt: skip


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_run_folder_holds_what_the_tracker_found(human, motion, tmp_path):
    out = tmp_path / "run"
    summary = _run(human, motion, out, options=RunOptions(overlay_every=2))
    assert summary["status"] == "complete" and summary["frames"] == 6
    with np.load(out / "poses.npz") as z:
        names = [str(n) for n in z["joint_names"]]
        assert names == list(human.skeleton.names)
        from twistcap.body.pose import Pose

        poses = [
            Pose(r, R, a) for r, R, a in zip(z["root"], z["rotations"], z["angles"], strict=True)
        ]
        params = z["params"]
        err = z["joint_error_mm"]
        joints_world = z["joints_world"]
    # joints.csv: the joint centres of the stored poses, one row per joint and frame
    rows = _read_csv(out / "joints.csv")
    assert len(rows) == 6 * human.skeleton.n_joints
    X = np.array([[float(r[c]) for c in "xyz"] for r in rows]).reshape(6, -1, 3)
    expect = np.array([human.joint_centres(p) for p in poses])
    np.testing.assert_allclose(X, expect, atol=1e-6)
    np.testing.assert_allclose(params[3], poses[3].to_vector(human.skeleton), atol=0)
    # errors: recomputed from the ground truth poses
    truth = np.array([human.joint_centres(p) for p in motion])
    np.testing.assert_allclose(err, 1000 * np.linalg.norm(expect - truth, axis=2), atol=1e-9)
    assert summary["mpjpe_mm"] == pytest.approx(err.mean())
    assert summary["max_joint_error_mm"] == pytest.approx(err.max())
    assert summary["mpjpe_mm"] < 20.0
    # diagnostics.csv: one row per frame; IoU recomputed for one camera and frame
    diag = _read_csv(out / "diagnostics.csv")
    assert [int(r["frame"]) for r in diag] == list(range(6))
    src = StudioSource(human, RIG, motion)
    seen = src.views(4)[2].mask
    model = src.render(4)[2]  # the truth; the fitted model is compared below
    fitted = StudioSource(human, RIG, poses).render(4)[2]
    assert float(diag[4]["iou_cam02"]) == pytest.approx(iou(fitted, seen), abs=1e-4)
    assert 0.9 < iou(fitted, model) <= 1.0
    # motion.bvh: Blender's axes; read back, the joints are those of joints.csv
    bvh = load_bvh(out / "motion.bvh")
    P = bvh.world_positions() @ BVH_FROM_OURS  # back to z-up (row vectors)
    idx = [bvh.index(n) for n in human.skeleton.names]
    np.testing.assert_allclose(P[:, idx], X, atol=1e-5)
    # joints.trc: the same joints, in OpenSim's axes (y up, facing +x, right at +z)
    lines = (out / "joints.trc").read_text().split("\n")
    assert lines[3].split("\t")[2::3] == list(human.skeleton.names)
    T = np.array([[float(x) for x in ln.split("\t")[2:]] for ln in lines[5:-1]])
    T = T.reshape(6, -1, 3)
    np.testing.assert_allclose(T, np.stack([-X[..., 1], X[..., 2], -X[..., 0]], -1), atol=2e-6)
    assert [int(ln.split("\t")[0]) for ln in lines[5:-1]] == list(range(1, 7))
    # joints.c3d: the same joints in millimetres, our axes, frames 0..5 (ezc3d, of the dev
    # extra, counts from 0; tests/test_c3d.py reads the format with two readers)
    np.testing.assert_allclose(joints_world, X, atol=1e-6)
    if ezc3d is not None:
        ez = ezc3d.c3d(str(out / "joints.c3d"))
        assert list(ez["parameters"]["POINT"]["LABELS"]["value"]) == list(human.skeleton.names)
        assert ez["header"]["points"]["first_frame"] == 0
        assert ez["header"]["points"]["last_frame"] == 5
        got = np.transpose(ez["data"]["points"][:3], (2, 1, 0)) / 1000.0
        np.testing.assert_allclose(got, joints_world, atol=1e-6)
    # summary.json, plots and overlays
    saved = json.loads((out / "summary.json").read_text())
    assert saved["mpjpe_mm"] == pytest.approx(summary["mpjpe_mm"])
    assert saved["versions"]["numpy"] == np.__version__
    for name in ("error_per_frame", "iterations_per_frame", "iou_per_frame"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000
    stills = sorted(p.name for p in (out / "overlays").glob("*.png"))
    assert "frame_00000.png" in stills[0] or stills[0].startswith("frame_00000")
    cap = cv2.VideoCapture(str(out / "overlays" / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    cap.release()
    # a new run into the same folder leaves none of the old run's figures behind
    (out / "overlays" / "frame_09999_worst.png").write_bytes(b"stale")
    _run(human, motion[:2], out, options=RunOptions(overlay_video=False))
    assert not (out / "overlays" / "frame_09999_worst.png").exists()
    assert not (out / "overlays" / "overlay.mp4").exists()


class _Interrupted:
    """A source whose frame ``at`` raises KeyboardInterrupt (as Ctrl-C would)."""

    def __init__(self, source, at):
        self.source, self.at = source, at

    def __len__(self):
        return len(self.source)

    def views(self, k):
        if k == self.at:
            raise KeyboardInterrupt
        return self.source.views(k)

    def image(self, k, c):
        return None

    def truth(self):
        return self.source.truth()


class _LateFrames:
    """A source whose frames are numbered from ``first`` (a run late in a long recording),
    every ``step``-th frame of the input."""

    def __init__(self, source, first, step=1):
        self.source = source
        self.frames = range(first, first + step * len(source), step)

    def __len__(self):
        return len(self.source)

    def views(self, k):
        return self.source.views(k)

    def image(self, k, c):
        return None

    def truth(self):
        return self.source.truth()


def test_an_export_that_cannot_hold_the_run_is_left_out_and_said(human, motion, tmp_path):
    """C3D numbers frames up to 65535: past that, joints.c3d is left out (a stale one removed)
    and the summary says why; the run and its other exports complete."""
    out = tmp_path / "late"
    out.mkdir()
    (out / "joints.c3d").write_bytes(b"stale")
    src = _LateFrames(StudioSource(human, RIG, motion[:2]), 70000)
    summary = _run(human, motion[:2], out, source=src)
    assert summary["status"] == "complete"
    assert list(summary["exports_skipped"]) == ["joints.c3d"]
    assert "65535" in summary["exports_skipped"]["joints.c3d"]
    assert not (out / "joints.c3d").exists()
    saved = json.loads((out / "summary.json").read_text())
    assert saved["exports_skipped"] == summary["exports_skipped"]
    rows = (out / "joints.trc").read_text().split("\n")[5:-1]
    assert [r.split("\t")[0] for r in rows] == ["70001", "70002"]
    assert (out / "motion.bvh").stat().st_size > 0


def test_a_strided_run_keeps_the_inputs_clock_in_its_exports(human, motion, tmp_path):
    """Every second frame of a 60 fps input, from frame 10, tracked at 30 frames/s: the TRC's
    times and the C3D's frames are those of the input, the C3D without gaps."""
    out = tmp_path / "strided"
    src = _LateFrames(StudioSource(human, RIG, motion[:3]), 10, step=2)
    truth = src.source.truth()
    s = run_tracking(human, RIG, src, motion[0], out, 30.0, ICP, FAST, truth=truth, display=QUIET)
    assert s["status"] == "complete" and "exports_skipped" not in s
    rows = [r.split("\t") for r in (out / "joints.trc").read_text().split("\n")[5:-1]]
    assert [r[0] for r in rows] == ["11", "13", "15"]
    np.testing.assert_allclose([float(r[1]) for r in rows], [10 / 60, 12 / 60, 14 / 60], atol=1e-6)
    if ezc3d is not None:
        ez = ezc3d.c3d(str(out / "joints.c3d"))
        assert ez["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(30.0)
        assert ez["header"]["points"]["first_frame"] == 5  # frame 10 at 60 fps = sample 5 at 30
        assert ez["header"]["points"]["last_frame"] == 7
        assert not np.isnan(ez["data"]["points"][:3]).any()


def test_resume_gives_the_uninterrupted_result(human, motion, tmp_path):
    whole = _run(human, motion, tmp_path / "whole")
    with pytest.raises(KeyboardInterrupt):  # written, then passed on to the caller
        _run(human, motion, tmp_path / "part", _Interrupted(StudioSource(human, RIG, motion), 3))
    part = json.loads((tmp_path / "part" / "summary.json").read_text())
    assert part["status"] == "interrupted" and part["frames"] == 3
    page = (tmp_path / "part" / "report.html").read_text()  # the frames there are, and why
    assert "This run is incomplete (the run was interrupted): 3 of 6 frames" in page
    # a killed process may leave a half-written row behind: resume must not keep it
    with open(tmp_path / "part" / "joints.csv", "a") as f:
        f.write("3,Hips,0.01")
    again = _run(human, motion, tmp_path / "part", resume=True)
    assert again["status"] == "complete" and again["resumed_from_frame"] == 3
    with (
        np.load(tmp_path / "whole" / "poses.npz") as a,
        np.load(tmp_path / "part" / "poses.npz") as b,
    ):
        for key in (
            "frame",
            "root",
            "rotations",
            "angles",
            "params",
            "joint_error_mm",
            "subject_iou",
        ):
            np.testing.assert_array_equal(a[key], b[key])
    for name in ("joints.csv", "joints.trc", "motion.bvh"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text()
    assert again["mpjpe_mm"] == whole["mpjpe_mm"]


class _Logged:
    """A source that logs which frames are read, in which thread, and fails at frame ``bad``."""

    def __init__(self, source, bad=None):
        self.source, self.bad, self.reads = source, bad, []

    def __len__(self):
        return len(self.source)

    def views(self, k):
        self.reads.append((k, threading.current_thread().name))
        if k == self.bad:
            raise ValueError(f"frame {k} cannot be decoded")
        return self.source.views(k)

    def image(self, k, c):
        return None

    def truth(self):
        return self.source.truth()


def test_reading_ahead_gives_the_same_run_and_reads_each_frame_once_in_order(
    human, motion, tmp_path, monkeypatch
):
    runs = {}
    for ahead in (False, True):
        src = _Logged(StudioSource(human, RIG, motion))
        monkeypatch.setattr(pipeline, "READ_AHEAD", ahead)
        runs[ahead] = _run(human, motion, tmp_path / str(ahead), src)
        tracked = src.reads[: len(motion)]  # (the overlays read some frames again after)
        assert [k for k, _ in tracked] == list(range(len(motion)))
        threads = {name for k, name in tracked if k > 0}
        assert (threads == {"MainThread"}) != ahead, threads  # read ahead: not in the main one
    with (
        np.load(tmp_path / "False" / "poses.npz") as a,
        np.load(tmp_path / "True" / "poses.npz") as b,
    ):
        for key in ("root", "rotations", "angles", "params", "joint_error_mm", "iou"):
            np.testing.assert_array_equal(a[key], b[key])
    assert runs[True]["mpjpe_mm"] == runs[False]["mpjpe_mm"]
    # a frame that cannot be read ends the run there, with what was done before it kept
    for ahead in (False, True):
        src = _Logged(StudioSource(human, RIG, motion), bad=3)
        monkeypatch.setattr(pipeline, "READ_AHEAD", ahead)
        with pytest.raises(ValueError, match="frame 3 cannot be decoded"):
            _run(human, motion, tmp_path / f"bad{ahead}", src)
        part = json.loads((tmp_path / f"bad{ahead}" / "summary.json").read_text())
        assert part["status"] == "failed" and part["frames"] == 3
        assert "frame 3 cannot be decoded" in part["error"]
        assert [k for k, _ in src.reads] == [0, 1, 2, 3]


def test_without_a_thread_to_read_ahead_the_frames_are_read_in_turn(
    human, motion, tmp_path, monkeypatch
):
    start = threading.Thread.start

    def no_reader(self):  # the reader's thread cannot start (the cameras' threads can)
        if self.name.startswith("twistcap-read"):
            raise RuntimeError("can't start new thread")
        start(self)

    monkeypatch.setattr(threading.Thread, "start", no_reader)
    src = _Logged(StudioSource(human, RIG, motion))
    summary = _run(human, motion, tmp_path / "run", src)
    assert summary["status"] == "complete" and summary["frames"] == len(motion)
    tracked = src.reads[: len(motion)]
    assert tracked == [(k, "MainThread") for k in range(len(motion))]


class _StuckAt(_Logged):
    """A source whose frame ``at`` is not read until ``release`` is set."""

    def __init__(self, source, at):
        super().__init__(source)
        self.at, self.entered, self.release = at, threading.Event(), threading.Event()

    def views(self, k):
        if k == self.at:
            self.entered.set()
            self.release.wait(120)
        return super().views(k)


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_waits_for_the_frame_being_read_ahead_unless_pressed_again(
    human, motion, tmp_path, monkeypatch, presses
):
    """A Ctrl-C while frame 2 is still being read (slowly: a detector replaying, a stalled disk)
    ends the run with what is done, its exports, plots and overlays, once that read is over:
    nothing reads the source after the run. A second Ctrl-C stops the wait: then the overlays,
    which would read the source again, are left out and the summary says so."""
    src = _StuckAt(StudioSource(human, RIG, motion), at=2)
    main = threading.main_thread().ident
    asking, settling = threading.Event(), threading.Event()
    take, settle = pipeline.FramesAhead.take, pipeline.FramesAhead.settle

    def logged_take(self, k):
        if k == 2:
            asking.set()  # the run asks for frame 2, which is still being read
        return take(self, k)

    def logged_settle(self):
        settling.set()
        return settle(self)

    monkeypatch.setattr(pipeline.FramesAhead, "take", logged_take)
    monkeypatch.setattr(pipeline.FramesAhead, "settle", logged_settle)

    def ctrl_c():  # as the terminal's Ctrl-C: SIGINT to the main thread
        if not (src.entered.wait(120) and asking.wait(120)):
            return
        time.sleep(0.2)  # into the wait
        signal.pthread_kill(main, signal.SIGINT)
        if not settling.wait(120):
            return
        time.sleep(0.2)
        if presses == 2:
            signal.pthread_kill(main, signal.SIGINT)
        else:
            src.release.set()  # the read ends; the run then ends

    # Python's own Ctrl-C handler: a process started in the background by a shell without job
    # control (as CI may start the tests) inherits SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    sender = threading.Thread(target=ctrl_c, daemon=True)
    sender.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            _run(human, motion, tmp_path / "run", src)
        reader = [t for t in threading.enumerate() if t.name == "twistcap-read-2"]
        assert bool(reader and reader[0].is_alive()) == (presses == 2)
    finally:
        src.release.set()
        sender.join(10)
        signal.signal(signal.SIGINT, previous)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["frames"] == 2
    assert (tmp_path / "run" / "motion.bvh").exists()
    assert (tmp_path / "run" / "plots").is_dir()
    overlays = list((tmp_path / "run").glob("overlays/*.png"))
    if presses == 1:
        assert "overlays_skipped" not in summary and overlays
    else:
        skipped = summary["overlays_skipped"]
        assert skipped == "interrupted twice while the next frame was being read"
        assert not overlays
    rows = _read_csv(tmp_path / "run" / "joints.csv")
    assert len({r["frame"] for r in rows}) == summary["frames"]


def test_revolute_runs_export_the_ball_joint_form(human, motion, tmp_path):
    variant = three_revolute_variant(human)
    source = StudioSource(human, RIG, motion)
    summary = run_tracking(
        variant.model, RIG, source, variant.from_ball_pose(motion[0]), tmp_path, 60.0, ICP, FAST,
        exported=Exported(human, variant.to_ball_pose), truth=source.truth(), display=QUIET,
    )  # fmt: skip
    rows = _read_csv(tmp_path / "joints.csv")
    assert {r["joint"] for r in rows} == set(human.skeleton.names)
    with np.load(tmp_path / "poses.npz") as z:
        assert "RightArm.r2" in [str(n) for n in z["joint_names"]]
    assert summary["mpjpe_mm"] < 20.0


class _Blinded:
    """Camera ``c``'s view replaced in every frame (an empty or a full mask)."""

    def __init__(self, source, c, view):
        self.source, self.c, self.view = source, c, view

    def __len__(self):
        return len(self.source)

    def views(self, k):
        v = list(self.source.views(k))
        v[self.c] = self.view
        return v

    def image(self, k, c):
        return None

    def truth(self):
        return self.source.truth()


@pytest.mark.parametrize("kind", ["empty", "full"])
def test_a_camera_without_a_usable_mask_sits_out(human, motion, tmp_path, kind):
    W, H = RIG[1].width, RIG[1].height
    mask = np.zeros((H, W), bool) if kind == "empty" else np.ones((H, W), bool)
    view = observe(mask)
    assert view.contour is None and view.note
    src = _Blinded(StudioSource(human, RIG, motion), 1, view)
    summary = _run(human, motion, tmp_path, src)
    diag = _read_csv(tmp_path / "diagnostics.csv")
    assert all(int(r["correspondences_cam01"]) == 0 for r in diag)
    assert set(summary["cameras_sat_out"]["2"]) == {"cam01"}
    assert summary["mpjpe_mm"] < 20.0  # three cameras still hold the person


def test_no_views_at_all_keeps_the_pose(human, motion, tmp_path):
    empty = CameraView(None, None, "unreadable frame")
    src = StudioSource(human, RIG, motion[:3])
    for c in range(len(RIG)):
        src = _Blinded(src, c, empty)
    summary = _run(human, motion[:3], tmp_path, src)
    assert summary["frames_without_views"] == [0, 1, 2]
    with np.load(tmp_path / "poses.npz") as z:
        assert np.all(np.isfinite(z["params"]))
        np.testing.assert_array_equal(z["params"][2], motion[0].to_vector(human.skeleton))


def test_person_leaving_one_view_is_tracked_from_the_others(human, tmp_path):
    """The body stands at the edge of camera 0's image (and of camera 2's, which faces it) and
    drifts out of it. Where the image border cuts a silhouette no pixel is matched (the
    observed contour leaves the border out, so does the model's outline), and the run keeps
    the person: MPJPE under
    50 mm (measured 22.5 mm with 4 cameras, 2 of them cutting the body; 1.4 mm for the same
    frames in full view)."""
    from twistcap import lie
    from twistcap.silhouette.correspondences import match_outline

    base = fast_arm_rotations(human, 6)
    right = RIG[0].R_cam_world[0]  # camera 0's image x axis in the world
    poses = [
        p.replace(root=lie.se3_from_rt(np.eye(3), (1.35 + 0.03 * k) * right) @ p.root)
        for k, p in enumerate(base)
    ]
    src = StudioSource(human, RIG, poses)
    full = StudioSource(human, RIG, base).views(5)[0].mask.area
    cut = src.views(5)[0].mask
    W = RIG[0].width
    assert cut.area < 0.9 * full and cut.origin[0] + cut.bits.shape[1] == W
    contour = src.views(5)[0].contour
    assert contour.pixels[:, 0].max() < W - 1  # the border column is not part of the contour
    m = match_outline(RIG[0], human.vertices(poses[5]), human.mesh.faces, contour)
    assert m.vertex.size > 100 and m.pixels[:, 0].max() < W - 1
    summary = _run(human, poses, tmp_path, src)
    assert summary["mpjpe_mm"] < 50.0 and summary["lost_frames"] == []


def test_cropped_masks_iou_matches_full_images(rng):
    a = rng.random((60, 80)) > 0.7
    b = rng.random((60, 80)) > 0.6
    a[:10] = False
    b[:, :20] = False
    inter, union = (a & b).sum(), (a | b).sum()
    assert iou(CroppedMask.from_full(a), CroppedMask.from_full(b)) == pytest.approx(inter / union)
    np.testing.assert_array_equal(CroppedMask.from_full(a).full(), a)
    empty = CroppedMask.from_full(np.zeros((60, 80), bool))
    assert iou(empty, empty) == 1.0 and iou(empty, CroppedMask.from_full(a)) == 0.0


def test_ctrl_c_while_the_figures_are_written_is_told_in_the_summary(
    human, motion, tmp_path, monkeypatch
):
    """The tracking is whole and kept; the summary says the plots and overlays are not, and
    --resume (nothing left to track) writes them."""
    import twistcap.run.tracking as pipeline

    real = pipeline.write_figures

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "write_figures", interrupted)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        _run(human, motion, out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(motion)
    assert "interrupted while the plots and overlays" in summary["overlays_skipped"]
    monkeypatch.setattr(pipeline, "write_figures", real)
    again = _run(human, motion, out, resume=True)
    assert "overlays_skipped" not in again and (out / "plots").is_dir()
