"""``twistcap track``: the studio example end to end, video and keypoint inputs, the
preparation in the run folder, resume, and the messages for bad runs."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from tests.helpers import EXAMPLES, track, with_
from twistcap.cli import main
from twistcap.config import RESOLVED, CameraInput, ConfigError, load_config, to_toml
from twistcap.run.folder import RUN_FORMAT


def _read_joints(path):
    with open(path, newline="") as f:
        return {(int(r["frame"]), r["joint"]): np.array([float(r[c]) for c in "xyz"])
                for r in csv.DictReader(f)}  # fmt: skip


def test_the_example_tracks_the_studio_recording(studio_config, tmp_path):
    out = tmp_path / "run"
    summary = track(studio_config, out)
    assert summary["status"] == "complete" and summary["frames"] == 5
    # errors recomputed here from joints.csv and the example's truth file
    est = _read_joints(out / "joints.csv")
    truth = _read_joints(EXAMPLES / "studio" / "truth_joints.csv")
    err = [1000 * np.linalg.norm(x - truth[key]) for key, x in est.items()]
    assert len(err) == 5 * 16
    assert summary["mpjpe_mm"] == pytest.approx(np.mean(err), abs=1e-3)
    assert summary["mpjpe_mm"] < 20.0
    # the run keeps its configuration, which reads back as the one it ran with
    assert summary["config"] == RESOLVED and summary["run_format"] == RUN_FORMAT
    assert load_config(out / RESOLVED) == studio_config
    # and its preparation: the contour offset (the studio's masks are exact), nothing else
    prepared = json.loads((out / "prepared" / "prepared.json").read_text())
    assert prepared["record"] == summary["prepared"]
    offset = summary["prepared"]["contour_offset"]
    assert offset["settled"] and abs(offset["offset_px"]) < 0.5
    assert summary["prepared"]["lengths"] is None and summary["prepared"]["cameras"] is None


def test_openpose_keypoints_join_the_silhouettes(studio_config, tmp_path):
    """OpenPose files made from the true joint centres (the keypoints mapped to joints; nose and
    toes undetected) in every camera: the combined run follows them to within a few pixels."""
    from twistcap.calibration import load_calibration
    from twistcap.keypoints.initialise import joint_keypoints
    from twistcap.keypoints.sets import OPENPOSE_BODY25

    rig = load_calibration(studio_config.calibration.file)
    truth = _read_joints(EXAMPLES / "studio" / "truth_joints.csv")
    jk = joint_keypoints(OPENPOSE_BODY25)
    cameras = {}
    for cam in rig:
        d = tmp_path / "openpose" / cam.name
        d.mkdir(parents=True)
        for frame in range(5):
            flat = np.zeros((len(OPENPOSE_BODY25), 3))
            for joint, k in jk.items():
                flat[k] = (*cam.project(truth[frame, joint][None])[0][0], 0.9)
            person = {"pose_keypoints_2d": flat.ravel().tolist()}
            (d / f"f_{frame:012d}_keypoints.json").write_text(json.dumps({"people": [person]}))
        cameras[cam.name] = replace(studio_config.input.cameras[cam.name],
                                    keypoints=str(d / "*.json"))  # fmt: skip
    cfg = with_(studio_config, input={"cameras": cameras}, tracking={"cues": "both"})
    summary = track(cfg, tmp_path / "run")
    assert summary["status"] == "complete"
    assert summary["keypoint_px"]["median"] < 3.0 and summary["mpjpe_mm"] < 20.0
    with pytest.raises(ValueError, match="give them for every camera or none"):
        with_(
            studio_config,
            input={"cameras": {**studio_config.input.cameras, "cam00": cameras["cam00"]}},
        )


def _write_videos(tmp_path, human, rig, poses):
    """Rendered people over a textured static background, as MP4 per camera, and the
    background image; returns the camera tables and the true masks."""
    from twistcap.render.raster import rasterize
    from twistcap.render.shaded import render_shaded, segment_face_colours

    rng = np.random.default_rng(0)
    colours = segment_face_colours(human.mesh)
    tables, truth = {}, []
    for c, cam in enumerate(rig):
        bg = cv2.GaussianBlur(rng.integers(0, 255, (cam.height, cam.width, 3), np.uint8), (0, 0), 3)
        cv2.imwrite(str(tmp_path / f"bg{c}.png"), bg)
        vw = cv2.VideoWriter(str(tmp_path / f"v{c}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30,
                             (cam.width, cam.height))  # fmt: skip
        masks = []
        for p in poses:
            verts = human.vertices(p)
            img = render_shaded(cam, verts, human.mesh.faces, colours)
            mask = rasterize(cam, verts, human.mesh.faces).mask
            frame = bg.copy()
            frame[mask] = img[mask]
            vw.write(frame)
            masks.append(mask)
        vw.release()
        truth.append(masks)
        tables[cam.name] = CameraInput(video=str(tmp_path / f"v{c}.mp4"),
                                       background=str(tmp_path / f"bg{c}.png"))  # fmt: skip
    return tables, truth


def test_a_video_configuration_tracks(human, tmp_path):
    from twistcap.body.pose_file import save_pose_json
    from twistcap.calibration import save_rig_json
    from twistcap.camera import studio_ring
    from twistcap.config import Calibration, InitialPose, Input, TrackConfig
    from twistcap.prepare import PrepareOptions
    from twistcap.run.tracking import RunOptions
    from twistcap.synth.motions import fast_arm_rotations

    rig = studio_ring(4)
    poses = fast_arm_rotations(human, 4)
    tables, _ = _write_videos(tmp_path, human, rig, poses)
    save_rig_json(tmp_path / "cams.json", rig)
    save_pose_json(tmp_path / "pose.json", human, poses[0])
    cfg = TrackConfig(
        calibration=Calibration(file=str(tmp_path / "cams.json")),
        initial_pose=InitialPose(pose=str(tmp_path / "pose.json")),
        input=Input(kind="video", fps=30.0, cameras=tables),
        preparation=PrepareOptions(fit_lengths="off"),
        run=RunOptions(overlay_video=False),
    )
    summary = track(cfg, tmp_path / "run")
    assert summary["status"] == "complete" and summary["frames"] == 4
    with np.load(tmp_path / "run" / "poses.npz") as z:
        X = z["joints_world"]
    truth = np.array([human.joint_centres(p) for p in poses])
    assert 1000 * np.linalg.norm(X - truth, axis=2).mean() < 20.0
    assert summary["iou"]["mean"] > 0.95


def test_a_killed_run_resumes_to_the_uninterrupted_result(studio_config, tmp_path):
    """SIGKILL a `twistcap track` process once it has written two frames, rerun with --resume:
    poses.npz and joints.csv equal those of an uninterrupted run."""
    import os
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "track.toml"
    config.write_text(to_toml(studio_config))
    cmd = [sys.executable, "-m", "twistcap.cli", "track", str(config), "--quiet"]
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert subprocess.run([*cmd, "--out", str(whole)], capture_output=True).returncode == 0
    proc = subprocess.Popen([*cmd, "--out", str(part)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.time() + 120
    done = 0
    while time.time() < deadline and proc.poll() is None:
        try:
            with np.load(part / "poses.npz") as z:
                done = z["frame"].size
        except (OSError, ValueError, KeyError):
            done = 0
        if done >= 2:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.05)
    proc.wait()
    assert 2 <= done < 5, "the run ended before it could be killed"
    assert json.loads((part / "summary.json").read_text())["status"] == "running"
    resumed = subprocess.run([*cmd, "--out", str(part), "--resume"], capture_output=True)
    assert resumed.returncode == 0, resumed.stderr
    with np.load(whole / "poses.npz") as a, np.load(part / "poses.npz") as b:
        for key in ("frame", "params", "joints_world"):
            np.testing.assert_array_equal(a[key], b[key])
    assert (whole / "joints.csv").read_text() == (part / "joints.csv").read_text()
    assert json.loads((part / "summary.json").read_text())["resumed_from_frame"] >= 2


def test_a_resumed_run_reuses_its_preparation_and_goes_on_exactly(studio_config, tmp_path,
                                                                  monkeypatch):  # fmt: skip
    """A run that fits the body (its girth) keeps it in prepared/; a resumed session tracks with
    it without fitting again, and gives the uninterrupted run's poses to the last bit."""
    import twistcap.prepare.steps as steps

    cfg = with_(studio_config, preparation={"fit_girth": True, "fit_frames": 2})
    whole = track(cfg, tmp_path / "whole")
    assert whole["status"] == "complete" and whole["prepared"]["girth"]["girth"] > 0
    part = tmp_path / "part"
    assert track(with_(cfg, input={"end": 2}), part)["frames"] == 2
    record = (part / "prepared" / "prepared.json").read_text()

    def no_fit(*args, **kwargs):
        raise AssertionError("a resumed run fitted again")

    monkeypatch.setattr(steps, "girth_from_silhouettes", no_fit)
    monkeypatch.setattr(steps, "contour_offset", no_fit)
    again = track(cfg, part, resume=True)  # the whole range again: goes on from frame 2
    assert again["resumed_from_frame"] == 2 and again["frames"] == 5
    assert (part / "prepared" / "prepared.json").read_text() == record
    with np.load(tmp_path / "whole" / "poses.npz") as a, np.load(part / "poses.npz") as b:
        for key in ("frame", "params", "joints_world"):
            np.testing.assert_array_equal(a[key], b[key])


def test_resume_refuses_another_configuration_and_lists_what_differs(studio_config, tmp_path):
    out = tmp_path / "run"
    track(with_(studio_config, input={"end": 2}), out)
    changed = with_(studio_config, tracking={"max_rounds": 14, "tangent_planes": False},
                    input={"stride": 2})  # fmt: skip
    with pytest.raises(ConfigError) as e:
        track(changed, out, resume=True)
    message = str(e.value)
    assert "was run with another configuration" in message
    for diff in ("input.stride: 1 -> 2", "tracking.max_rounds: 15 -> 14",
                 "tracking.tangent_planes: true -> false"):  # fmt: skip
        assert diff in message, message
    # what only changes what is written may differ, and a longer range extends the run
    longer = with_(studio_config, run={"overlay_every": 3})
    assert track(longer, out, resume=True)["frames"] == 5
    # a run folder of another format is not resumed
    summary = json.loads((out / "summary.json").read_text())
    (out / "summary.json").write_text(json.dumps({**summary, "run_format": 0}))
    with pytest.raises(
        ConfigError, match=f"a run folder of format 0; this twistcap resumes format {RUN_FORMAT}"
    ):
        track(studio_config, out, resume=True)


def test_the_calibration_must_name_the_inputs_cameras(studio_config, tmp_path):
    cameras = dict(studio_config.input.cameras)
    cameras["cam09"] = cameras.pop("cam07")
    cfg = with_(studio_config, input={"cameras": cameras})
    with pytest.raises(
        ConfigError, match=r"\[input.cameras\] \['cam09'\] are not in the calibration"
    ):
        track(cfg, tmp_path / "run")
    del cameras["cam09"]
    with pytest.raises(
        ConfigError, match=r"has no table for the calibration's camera\(s\) \['cam07'\]"
    ):
        track(with_(studio_config, input={"cameras": cameras}), tmp_path / "run")


def test_track_command_errors_warnings_and_trials(studio_copy, tmp_path, capsys):
    cfg = str(studio_copy / "track.toml")
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["track", cfg, "--out", str(afile), "--quiet"]) == 2
    assert "--out " + str(afile) + ": a file is there; the run folder must be a folder" in (
        capsys.readouterr().err
    )
    # a trial of 2 frames that --resume extends to the configuration's range (24 frames cut to 5)
    out = tmp_path / "run"
    assert main(["track", cfg, "--out", str(out), "--quiet", "--frames", "2"]) == 0
    assert main(["track", cfg, "--out", str(out), "--quiet", "--resume", "--frames", "5"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 5 and summary["resumed_from_frame"] == 2
    assert main(["track", cfg, "--out", str(tmp_path / "r0"), "--frames", "0"]) == 2
    assert "--frames must be at least 1" in capsys.readouterr().err
    # frame 0 blank in every camera, frame 2 blank in cam03 only: one frame without views, and
    # cam03 named for the other
    for png in [*(studio_copy / "masks").glob("cam*/000000.png"),
                studio_copy / "masks/cam03/000002.png"]:  # fmt: skip
        cv2.imwrite(str(png), np.zeros_like(cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)))
    assert main(["track", cfg, "--out", str(tmp_path / "blind"), "--quiet", "--frames", "4",
                 "--contour-offset-px", "0"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "warning: 1 of 4 frames had no usable view in any camera" in err
    assert "cameras sat out some frames (frames per camera: cam03 1)" in err


def test_track_reports_what_the_summary_would_keep_unseen(capsys):
    from twistcap.cli.run import POOR_IOU, _warn_findings

    summary = {
        "iou": {"mean": 0.11},
        "calibration_findings": ["warning: cam01: image size: the images are 1920x1080"],
        "prepared": {"lengths": {"notes": ["LeftLeg factor 2.514 clamped to 1.250"]}},
    }
    _warn_findings(summary)
    err = capsys.readouterr().err
    assert "calibration: warning: cam01: image size" in err
    assert "lengths fit: LeftLeg factor 2.514 clamped to 1.250" in err
    assert f"covers the silhouettes poorly (mean IoU 0.11, below {POOR_IOU})" in err
    _warn_findings({"iou": {"mean": 0.82}, "prepared": {"lengths": None}})
    assert capsys.readouterr().err == ""


def test_the_lengths_fitted_to_the_silhouettes_are_the_rendered_ones(studio_config, tmp_path):
    """The studio example renders the default human itself: fitting height and limb length to
    its silhouettes gives factors 1 and 1, and the body tracked is the fitted one."""
    cfg = with_(studio_config, preparation={"fit_lengths": "silhouettes", "fit_frames": 1},
                input={"end": 2})  # fmt: skip
    out = tmp_path / "run"
    prepared = track(cfg, out)["prepared"]
    lengths = prepared["lengths"]
    assert (lengths["from"], lengths["overall"], lengths["limbs"]) == ("silhouettes", 1.0, 1.0)
    ious = {(o, f): v for o, f, v in lengths["iou"]}
    assert ious[(1.0, 1.0)] == max(ious.values()) and ious[(1.0, 1.0)] > ious[(0.95, 1.0)] + 0.02
    # "auto" refines the cameras first (a lengths fit takes a small disagreement of the views
    # for a body of other proportions): the fit was made through the refined cameras
    assert lengths["through"] == "refined cameras"
    assert prepared["cameras"]["because"] == "before the lengths fit to the silhouettes"
    from twistcap.body import load_model

    assert load_model(out / "prepared" / "body.json").height == pytest.approx(lengths["height_m"])


def test_refining_a_wrong_calibration(studio_config, studio_copy, tmp_path):
    """The example's cameras turned by 0.5 degrees: "never" tracks through them (the contour
    offset does not settle: the views disagree); "always" refines them first; "auto" refines
    them because the offset did not settle, then measures it again. Refined runs track better,
    and keep the refined cameras in prepared/cameras.json."""
    from twistcap.calibration import load_calibration, load_rig_json, save_calibration
    from twistcap.synth.noise import perturb_rig

    true_rig = load_calibration(studio_config.calibration.file)
    wrong = studio_copy / "cameras.json"
    save_calibration(wrong, perturb_rig(true_rig, 3, rotation_deg=0.5), "opencv-json")
    base = with_(studio_config, calibration={"file": str(wrong)}, input={"end": 3})
    runs = {how: track(with_(base, preparation={"refine_cameras": how}), tmp_path / how)
            for how in ("never", "always", "auto")}  # fmt: skip
    never, always, auto = (runs[k]["prepared"] for k in ("never", "always", "auto"))
    assert never["cameras"] is None and never["contour_offset"]["settled"] is False
    assert never["contour_offset"]["offset_px"] == 0.0
    assert always["cameras"]["because"] == "asked"
    assert auto["cameras"]["because"] == "the views disagree"
    assert auto["cameras"]["contour_offset"]["settled"] is False
    assert auto["contour_offset"]["settled"] is True
    for how in ("always", "auto"):
        assert runs[how]["mpjpe_mm"] < runs["never"]["mpjpe_mm"]
        refined = load_rig_json(tmp_path / how / "prepared" / "cameras.json")
        assert refined.names == true_rig.names
        turns = runs[how]["prepared"]["cameras"]["turns_deg"]
        assert set(turns) == set(true_rig.names) and 0.1 < max(turns.values()) < 1.0


def test_auto_refines_the_cameras_before_a_lengths_fit(studio_config, tmp_path, monkeypatch):
    """refine_cameras = "auto" with a lengths fit to the silhouettes refines the cameras even
    where the contour offset would settle, and fits the lengths through the refined cameras
    only; without the lengths fit it leaves a good calibration alone. The lengths fit itself
    (tested above) is replaced by one that keeps the body and records its cameras."""
    import twistcap.track.subject as subject_mod
    from twistcap.calibration import load_calibration, load_rig_json

    file_rig = load_calibration(studio_config.calibration.file)
    calls = []

    def keep_the_body(model, rig, source, start, icp, n_frames, *a, **k):
        calls.append([cam.R_cam_world.copy() for cam in rig])
        return subject_mod.LengthFit(model, 1.0, 1.0, {(1.0, 1.0): 0.9}, False)

    monkeypatch.setattr(subject_mod, "fit_lengths_to_source", keep_the_body)
    cfg = with_(studio_config, input={"end": 2})
    out = tmp_path / "lengths"
    prepared = track(with_(cfg, preparation={"fit_lengths": "silhouettes"}), out)["prepared"]
    assert prepared["cameras"]["because"] == "before the lengths fit to the silhouettes"
    assert prepared["contour_offset"]["settled"] is True
    refined = load_rig_json(out / "prepared" / "cameras.json")
    assert len(calls) == 1
    for R, file_cam, cam in zip(calls[0], file_rig, refined, strict=True):
        assert not np.allclose(R, file_cam.R_cam_world, atol=1e-9)
        assert np.allclose(R, cam.R_cam_world, atol=1e-6)
    assert track(cfg, tmp_path / "plain")["prepared"]["cameras"] is None


def test_a_trial_that_a_resume_extends_is_the_uninterrupted_run(studio_config, tmp_path):
    """The preparation uses its first frames even when a trial tracks fewer (here the body's
    lengths over 5 frames, a trial of 2): the trial resumed gives the whole run's poses."""
    from twistcap.app.track import trial

    cfg = with_(studio_config, preparation={"fit_lengths": "silhouettes", "refine_cameras": "never"},
                input={"end": 4})  # fmt: skip
    whole = track(cfg, tmp_path / "whole")
    part = tmp_path / "part"
    assert track(trial(cfg, 2), part)["frames"] == 2
    again = track(cfg, part, resume=True)
    assert again["prepared"]["lengths"] == whole["prepared"]["lengths"]
    with np.load(tmp_path / "whole" / "poses.npz") as a, np.load(part / "poses.npz") as b:
        np.testing.assert_array_equal(a["params"], b["params"])


def test_a_new_run_leaves_nothing_to_resume_of_the_old_one(studio_config, tmp_path, monkeypatch):
    """A new run into an old run's folder, interrupted in its preparation: --resume then starts
    the new run from its first frame, never from the old run's frames; frames without a
    resolved configuration beside them are not resumed."""
    import twistcap.app.track as app_track

    out = tmp_path / "run"
    track(with_(studio_config, input={"end": 3}), out)
    changed = with_(studio_config, input={"end": 3}, tracking={"max_rounds": 9})

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(app_track, "prepare", interrupted)
    with pytest.raises(KeyboardInterrupt):
        track(changed, out)
    assert not (out / "poses.npz").exists() and not (out / "prepared").exists()
    monkeypatch.undo()
    again = track(changed, out, resume=True)
    assert again["resumed_from_frame"] is None and again["frames"] == 3
    (out / RESOLVED).unlink()
    with pytest.raises(ConfigError, match=r"its frames have no config\.resolved\.toml beside them"):
        track(changed, out, resume=True)
