"""The real lab recording (examples/pose2sim-demo, BSD-3-Clause): Qualisys calibration against
keypoints, the segmentation cache, ``twistcap track`` on a few frames with each cue, and bad
input. Needs the ``video`` extra (MediaPipe); skipped with that reason where it is missing."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip(
    "mediapipe", reason="the video extra is not installed: pip install 'twistcap[video]'"
)

from tests.helpers import track, with_
from twistcap.calibration import load_calibration
from twistcap.calibration.check import fit_to_video_sizes
from twistcap.config import CameraInput, ConfigError, load_config
from twistcap.keypoints import mediapipe_pose
from twistcap.keypoints.triangulate import triangulate
from twistcap.prepare.options import KEYPOINT_FRAMES
from twistcap.sources.segmented import SegmentedVideoSource

EXAMPLE = Path(__file__).parents[1] / "examples" / "pose2sim-demo"
SIZES = {"cam01": (1080, 1920), "cam02": (1080, 1920), "cam03": (1088, 1920), "cam04": (1088, 1920)}
FRAMES = 6


@pytest.fixture(scope="module")
def detections(tmp_path_factory):
    """The first frames' masks and landmarks, detected once for the module."""
    cache = tmp_path_factory.mktemp("detections")
    rig = fit_to_video_sizes(load_calibration(EXAMPLE / "Calib.qca.txt"), SIZES)
    src = SegmentedVideoSource(
        rig, {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names}, cache, end=FRAMES
    )
    kps = [src.keypoints(k) for k in range(FRAMES)]
    views = [src.views(k) for k in range(FRAMES)]
    src.close()
    return rig, cache, np.stack(kps), views


def example_config(cache: Path, **sections):
    """The example's configuration on its first frames, the module's detections as the cache,
    without overlay videos; ``sections``: options replaced (see ``tests.helpers.with_``)."""
    cfg = load_config(EXAMPLE / "track.toml")
    cfg = with_(cfg, input={"end": FRAMES, "cache": str(cache)}, run={"overlay_video": False})
    return with_(cfg, **sections) if sections else cfg


def _video(cfg, camera: str, path: Path):
    """``cfg`` with camera ``camera``'s video replaced."""
    cameras = {**cfg.input.cameras, camera: CameraInput(video=str(path))}
    return with_(cfg, input={"cameras": cameras})


def test_qualisys_calibration_agrees_with_the_detected_keypoints(detections):
    rig, _, kps, _ = detections
    errors = []
    for kp in kps:
        tri = triangulate(rig, kp)
        errors.append(tri.reprojection_px[tri.used])
    e = np.concatenate(errors)
    assert e.size > 100
    assert np.median(e) < 20.0  # the bar; 13 px measured over all 100 frames
    # a flipped convention (the camera's y and z not turned) makes the views disagree wildly
    from twistcap.camera import Camera, CameraRig

    flip = np.diag([1.0, -1.0, -1.0])
    wrong = CameraRig(
        tuple(
            Camera(
                c.name, c.K, c.dist, flip @ c.R_cam_world, flip @ c.t_cam_world, c.width, c.height
            )
            for c in rig
        )
    )
    tri = triangulate(wrong, kps[0], outlier_px=None)
    close = np.nan_to_num(tri.reprojection_px, nan=np.inf)[tri.used] < 20.0
    assert close.mean() < 0.2  # behind the cameras or far off


def test_masks_and_landmarks_are_plausible_and_cached(detections, monkeypatch):
    rig, cache, kps, views = detections
    for frame_views in views:
        for c, v in enumerate(frame_views):
            assert v.contour is not None, v.note
            W, H = SIZES[rig[c].name]
            assert 0.02 < v.mask.area / (W * H) < 0.25  # a person, not the room
    assert (kps[..., 2] > 0.5).sum(axis=2).min() >= 25  # most of 33 landmarks, every view
    names = sorted(p.name for p in (cache / "cam02").iterdir())
    assert names[:2] == ["000000.kp.npy", "000000.png"] and "meta.json" in names

    def fail(*a, **k):
        raise AssertionError("the detector ran although the frame is cached")

    monkeypatch.setattr(mediapipe_pose.MediaPipePose, "process", fail)
    src = SegmentedVideoSource(
        rig, {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names}, cache, end=FRAMES
    )
    assert np.array_equal(src.keypoints(3), kps[3], equal_nan=True)
    assert src.frames_detected == 0


def test_set_graph_threads_sizes_the_default_executor():
    from mediapipe.framework.calculator_pb2 import CalculatorGraphConfig
    from mediapipe.framework.thread_pool_executor_pb2 import ThreadPoolExecutorOptions

    for executors in ([], [""], ["io", ""]):  # none, the pose graph's, and a named one beside
        graph = CalculatorGraphConfig()
        for name in executors:
            graph.executor.add().name = name
        mediapipe_pose.set_graph_threads(graph, 1)
        default = [e for e in graph.executor if not e.name]
        assert len(default) == 1 and len(graph.executor) == max(1, len(executors))
        assert default[0].options.Extensions[ThreadPoolExecutorOptions.ext].num_threads == 1
        assert all(not e.HasField("options") for e in graph.executor if e.name)
    with pytest.raises(ValueError, match="at least 1"), mediapipe_pose.graph_threads(0):
        pass


def _threads() -> int:
    return len(os.listdir("/proc/self/task"))


def _detect(images: list[np.ndarray]) -> tuple[list, int]:
    """MediaPipe's masks and landmarks on ``images`` and the threads its graph added."""
    before = _threads()
    detector = mediapipe_pose.MediaPipePose()
    found = [detector.process(im) for im in images]
    added = _threads() - before
    detector.close()
    return found, added


@pytest.mark.skipif(
    not Path("/proc/self/task").is_dir() or (os.cpu_count() or 1) < 2,
    reason="counts threads in Linux's /proc on a machine of two cores or more",
)
def test_mediapipe_in_one_thread_detects_the_same(tmp_path):
    video = cv2.VideoCapture(str(EXAMPLE / "cam01.mp4"))
    images = [video.read()[1] for _ in range(3)]
    video.release()
    _detect(images[:1])  # the process's own pools (OpenCV's) start here, not in what is counted
    default, added_default = _detect(images)
    with mediapipe_pose.graph_threads(1):  # a batch worker's setting
        one, added_one = _detect(images)
    assert added_one < added_default
    for (mask_a, kp_a), (mask_b, kp_b) in zip(default, one, strict=True):
        assert mask_a.sum() > 10_000 and np.array_equal(mask_a, mask_b)
        assert np.allclose(kp_a, kp_b, atol=1e-3, equal_nan=True)


@pytest.mark.parametrize("cues", ["both", "silhouettes", "keypoints"])
def test_track_the_recording_with_each_cue(detections, tmp_path, cues):
    rig, cache, _, _ = detections
    out = tmp_path / "run"
    s = track(example_config(cache, tracking={"cues": cues}), out)
    assert s["status"] == "complete" and s["frames"] == FRAMES
    # every camera, every frame (over 100 frames, both cues: 0.745; 0.650 with the file's cameras)
    assert s["iou"]["min"] > 0.55
    assert s["keypoint_px"]["median"] < 30.0
    tri = s["triangulation_px"]  # the calibration, model-free
    assert tri["median"] < 20.0 and all(v < 25.0 for v in tri["per_camera_median"].values())
    # the lengths from the keypoints of the first frames, also beyond the few tracked
    assert s["prepared"]["lengths"]["frames_used"] == KEYPOINT_FRAMES
    assert (out / "prepared" / "body.json").exists()
    assert not s["lost_frames"]
    # the subject's arms are where the views show them: the band of hair and clothes along
    # the outline is no lost limb
    assert s["frames_with_a_limb_lost"] == [] and not s.get("limb_recoveries_this_session")
    with np.load(out / "poses.npz") as z:
        assert z["keypoint_px"].shape == (FRAMES, 4)
        assert np.all(np.isfinite(z["params"]))
    findings = " ".join(s["calibration_findings"])
    assert "cam01" in findings and "1080x1920" in findings
    # the example refines the cameras: small turns, written beside the run
    turns = s["prepared"]["cameras"]["turns_deg"]
    assert sorted(turns) == ["cam01", "cam02", "cam03", "cam04"]
    assert all(0.0 <= t < 2.0 for t in turns.values())
    if cues != "keypoints":  # a few dozen landmarks per view are too few to turn a camera
        assert all(t > 0.0 for t in turns.values())
    assert (out / "prepared" / "cameras.json").exists()
    # the likely subject, with the person behind painted over, and the listing in the folder
    assert (s["subject"], s["subject_rule"], s["people_found"]) == (1, "likely", 2)
    listing = json.loads((out / "people" / "people.json").read_text())
    assert listing["subject"] == 1 and (out / "people" / "person_2.png").exists()
    if cues == "both":
        # the body is fitted again through the refined cameras: the measured lengths are those
        # of the landmarks triangulated through them, not through the file's
        from twistcap.body import load_default_human
        from twistcap.calibration.opencv_json import load_rig_json
        from twistcap.keypoints.initialise import fit_subject
        from twistcap.keypoints.sets import MEDIAPIPE_POSE

        subject = s["prepared"]["lengths"]
        assert subject["through"] == "refined cameras"
        human = load_default_human("decimated")

        from twistcap.app.subject import choose_in_recording

        cfg = example_config(cache)  # the run's segmentation: the person behind painted over
        others = choose_in_recording(cfg, rig, tmp_path / "choice", "example", KEYPOINT_FRAMES)

        def measured(rig):
            src = SegmentedVideoSource(rig, {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names},
                                       cache, end=KEYPOINT_FRAMES, others=others.others)  # fmt: skip
            points = np.stack([triangulate(rig, src.keypoints(k)).points
                               for k in range(KEYPOINT_FRAMES)])  # fmt: skip
            src.close()
            return fit_subject(human, MEDIAPIPE_POSE, points).measured_m

        refined, file_rig = (
            measured(load_rig_json(out / "prepared" / "cameras.json")),
            measured(rig),
        )
        for name, value in subject["measured_m"].items():
            assert value == pytest.approx(refined[name], rel=1e-9), name
        assert max(abs(refined[n] - file_rig[n]) for n in refined) > 1e-4


def test_overlays_of_a_real_recording(detections, tmp_path):
    _, cache, _, _ = detections
    out = tmp_path / "run"
    track(example_config(cache, run={"overlay_video": True}), out)
    for name in ("overlay.mp4", "cam01.mp4", "cam04.mp4"):
        cap = cv2.VideoCapture(str(out / "overlays" / name))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == FRAMES
        ok, frame = cap.read()
        assert ok
        if name == "overlay.mp4":  # four portrait views side by side
            assert frame.shape[1] > 2 * frame.shape[0]
    assert list((out / "overlays").glob("frame_00000*.png"))  # "_worst" if it is the worst


def write_video(path: Path, frames: list[np.ndarray], fps: float = 60.0) -> None:
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        vw.write(f)
    vw.release()


def first_frames(path: Path, n: int) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = [cap.read()[1] for _ in range(n)]
    cap.release()
    return out


def test_bad_recordings_are_named(detections, tmp_path):
    _, cache, _, _ = detections
    cfg = example_config(cache)
    # fewer videos than cameras
    fewer = {c: v for c, v in cfg.input.cameras.items() if c != "cam04"}
    with pytest.raises(
        ConfigError, match=r"no table for the calibration's camera\(s\) \['cam04'\]"
    ):
        track(with_(cfg, input={"cameras": fewer}), tmp_path / "a")
    # more videos than cameras
    with pytest.raises(ConfigError, match=r"\['cam05'\] are not in"):
        track(_video(cfg, "cam05", EXAMPLE / "cam04.mp4"), tmp_path / "b")
    # videos of different lengths
    write_video(tmp_path / "short.mp4", first_frames(EXAMPLE / "cam01.mp4", 3))
    short = with_(_video(cfg, "cam01", tmp_path / "short.mp4"), input={"end": 0})
    with pytest.raises(
        ValueError, match=r"different numbers of video frames \(cam01: 3, cam02: 100"
    ):
        track(short, tmp_path / "c")
    # a corrupt video file
    (tmp_path / "broken.mp4").write_bytes((EXAMPLE / "cam02.mp4").read_bytes()[:2000])
    with pytest.raises(ValueError, match=r"camera 'cam02': .*broken.mp4"):
        track(_video(cfg, "cam02", tmp_path / "broken.mp4"), tmp_path / "d")
    # a calibration in an unknown format
    (tmp_path / "calib.xyz").write_text("nothing a calibration reader knows\n")
    with pytest.raises(ValueError, match=r"calib.xyz.*format"):
        track(with_(cfg, calibration={"file": str(tmp_path / "calib.xyz")}), tmp_path / "e")


def test_a_view_without_the_person_sits_out(detections, tmp_path):
    """cam03 films an empty wall: no person is detected there, the camera sits every frame
    out, the other three views track on."""
    _, cache, _, _ = detections
    wall = [np.full((1920, 1088, 3), (200, 205, 210), np.uint8) for _ in range(FRAMES)]
    write_video(tmp_path / "wall.mp4", wall)
    cfg = _video(example_config(tmp_path / "cache2", input={"lengths": "shortest"}), "cam03",
                 tmp_path / "wall.mp4")  # fmt: skip
    shutil.copytree(cache, tmp_path / "cache2", dirs_exist_ok=True)  # cam03's cache is stale
    s = track(cfg, tmp_path / "run")
    assert s["status"] == "complete"
    notes = s["cameras_sat_out"]
    assert len(notes) == FRAMES and all(
        n == {"cam03": "no person detected"} for n in notes.values()
    )
    assert s["iou"]["per_camera_mean"]["cam03"] is None
    assert s["iou"]["min"] > 0.5


def test_an_interrupted_segmentation_resumes_with_the_same_detections(detections, tmp_path):
    """Frames 0-2 cached by a first run; a second run over 0-5 replays the detector over the
    cached frames before detecting frame 3, so frames 3-5 equal those of an uninterrupted run
    (the module's detections)."""
    rig, _, kps, views = detections
    videos = {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names}
    first = SegmentedVideoSource(rig, videos, tmp_path, end=3)
    for k in range(3):
        first.keypoints(k)
    first.close()
    second = SegmentedVideoSource(rig, videos, tmp_path, end=FRAMES)
    for k in range(3, FRAMES):
        assert np.array_equal(second.keypoints(k), kps[k], equal_nan=True)
        for a, b in zip(second.views(k), views[k], strict=True):
            assert np.array_equal(a.mask.full(), b.mask.full())
    assert second.frames_detected == 4 * (3 + 3)  # 3 replayed and 3 new frames per camera
    second.close()


def test_the_cache_is_discarded_when_a_setting_changes(detections, tmp_path):
    rig, cache, _, _ = detections
    d = tmp_path / "cache"
    shutil.copytree(cache, d)
    videos = {c: str(EXAMPLE / f"{c}.mp4") for c in rig.names}
    plain = SegmentedVideoSource(rig, videos, d, end=FRAMES)  # as with subject 'alone'
    for k in range(FRAMES):  # (runs with the person behind painted over keyed cam01's anew)
        plain.views(k)
    plain.close()
    mine = d / "cam01" / "notes.png"  # not a file of the cache: kept
    mine.write_bytes(b"user data")
    (d / "cam01" / "000002.tmp.npy").write_bytes(b"half")  # an interrupted write: removed
    SegmentedVideoSource(rig, videos, d, end=FRAMES).close()  # same settings: kept
    assert (d / "cam01" / "000003.png").exists()
    assert not (d / "cam01" / "000002.tmp.npy").exists()
    SegmentedVideoSource(rig, videos, d, end=FRAMES, stride=2).close()
    assert (
        not (d / "cam01" / "000003.png").exists() and not (d / "cam04" / "000000.kp.npy").exists()
    )
    assert mine.read_bytes() == b"user data"
    meta = json.loads((d / "cam02" / "meta.json").read_text())
    assert meta["stride"] == 2 and meta["first"] == 0 and meta["model_complexity"] == 1


def test_a_resumed_run_keeps_the_fitted_body(detections, tmp_path):
    """A trial of 3 frames, resumed to 6: the second session tracks with the body and cameras
    the first prepared (not fitted again), which a changed preparation cannot resume."""
    _, cache, _, _ = detections
    cfg = example_config(cache)
    out = tmp_path / "run"
    first = track(with_(cfg, input={"end": 3}), out)
    body = (out / "prepared" / "body.decimated.npz").read_bytes()
    again = track(cfg, out, resume=True)
    assert again["resumed_from_frame"] == 3 and again["frames"] == FRAMES
    assert again["prepared"] == first["prepared"]
    assert (out / "prepared" / "body.decimated.npz").read_bytes() == body
    with pytest.raises(ConfigError, match=r"preparation\.fit_girth: true -> false"):
        track(with_(cfg, preparation={"fit_girth": False}), out, resume=True)
    # a new run without the fits leaves no stale preparation behind
    plain = track(with_(cfg, preparation={"fit_girth": False, "fit_lengths": "off"}), out)
    assert plain["prepared"]["lengths"] is None and plain["prepared"]["girth"] is None


def test_the_recording_s_glb_and_report(detections, tmp_path):
    """The example recording's motion.glb passes the Khronos validator and puts its joints on
    joints.csv; its report opens in Chromium without errors, with the overlay still."""
    from tests.viewers import Glb, browser, joints_csv, open_report, validate_gltf

    _, cache, _, _ = detections
    out = tmp_path / "run"
    track(example_config(cache), out)
    report = validate_gltf(out / "motion.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    names, joints = joints_csv(out / "joints.csv")
    glb = Glb(out / "motion.glb")
    assert max(np.abs(glb.joints_world(k, names) - joints[k]).max() for k in range(FRAMES)) < 1e-5
    driver = browser()
    try:
        open_report(driver, out / "report.html")
        assert driver.execute_script("return window.twistcap.error") is None
        assert driver.find_element("id", "still").get_attribute("src").endswith(".png")
        assert [e for e in driver.get_log("browser") if e["level"] == "SEVERE"] == []
    finally:
        driver.quit()


def test_the_recording_goes_through_opensim(detections, tmp_path, monkeypatch):
    """The example recording end to end with the OpenSim step: scaled, solved, loadable; the
    run folder given relative to the working folder, as on a command line."""
    from tests.viewers import need_opensim

    opensim = need_opensim()
    _, cache, _, _ = detections
    monkeypatch.chdir(tmp_path)
    out = Path("run")
    s = track(example_config(cache, run={"opensim": True, "report": False}), out)
    assert "opensim_skipped" not in s, s.get("opensim_skipped")
    rms = s["opensim"]["marker_rms_mm"]
    assert 0 < rms["median"] <= rms["max"] < 100.0
    ik = opensim.Storage(str(out / "opensim" / "ik.mot"))
    assert ik.getSize() == FRAMES
    markers = opensim.TimeSeriesTableVec3(str(out / "opensim" / "markers.trc"))
    assert markers.getNumRows() == FRAMES and markers.getNumColumns() == 25
    angles = opensim.Storage(str(out / "angles.mot"))
    assert angles.getSize() == FRAMES


def test_the_recordings_cameras_from_its_person(tmp_path, capsys):
    """`twistcap calibration extrinsics --person` on the example's first 30 frames, from the
    Qualisys file's intrinsics only: the poses against the file's after the similarity the gauge
    leaves free, and the person's keypoints triangulate at least as well as with the file's."""
    from tests.test_person_calibration import _similarity
    from twistcap.cli import main

    out = tmp_path / "person.toml"
    assert main(["calibration", "extrinsics", "--person", str(EXAMPLE / "track.toml"),
                 "--height", "1.64", "--frames", "30", "--out", str(out)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    recovered = load_calibration(out)
    qualisys = fit_to_video_sizes(load_calibration(EXAMPLE / "Calib.qca.txt"), SIZES)
    _, rot, centre, _ = _similarity(recovered, qualisys)
    assert rot.max() < 5.0 and centre.max() < 250.0, (rot, centre)
    import re

    ours, theirs = map(float, re.search(r"reprojection: ([\d.]+) px with these cameras, "
                                        r"([\d.]+) px", printed).groups())  # fmt: skip
    assert ours <= theirs, printed


def test_the_check_triangulates_the_recording(tmp_path, capsys):
    """``calibration check --recording``: the Qualisys file on the example's first 5 frames,
    and the same file with cam02 turned by 2 degrees about its axis: cam02's median grows most
    (measured 7.7 to 13.4 px; the others take a little of its error through the triangulated
    points, 0.4 to 2.3 px)."""
    import re

    import cv2

    from twistcap.calibration import save_calibration
    from twistcap.camera import Camera, CameraRig
    from twistcap.cli import main

    qualisys = load_calibration(EXAMPLE / "Calib.qca.txt")
    R = cv2.Rodrigues(np.array([0.0, 0.0, np.radians(2.0)]))[0]
    turned = CameraRig(tuple(c if c.name != "cam02" else Camera(
        c.name, c.K, c.dist, R @ c.R_cam_world, R @ c.t_cam_world, c.width, c.height)
        for c in qualisys))  # fmt: skip
    medians = {}
    for label, rig in (("file", qualisys), ("turned", turned)):
        save_calibration(tmp_path / f"{label}.toml", rig, "toml")
        assert main(["calibration", "check", str(tmp_path / f"{label}.toml"), "--recording",
                     str(EXAMPLE / "track.toml"), "--frames", "5"]) == 0  # fmt: skip
        line = re.search(r"reprojection of the recording's keypoints.*", capsys.readouterr().out)
        medians[label] = {c: float(v) for c, v in re.findall(r"(cam\d\d|all) ([\d.]+) px",
                                                             line.group(0))}  # fmt: skip
    assert medians["file"]["all"] < 20.0, medians
    growth = {c: medians["turned"][c] - medians["file"][c] for c in qualisys.names}
    assert max(growth, key=growth.get) == "cam02" and growth["cam02"] > 3.0, medians
