"""`twistcap demo`: the synthetic source and truth through the same preparation and tracking
as `twistcap track`, on tiny settings."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from tests.helpers import CLIP, TOOLS, with_
from twistcap.app.demo import run_demo
from twistcap.cli import main
from twistcap.config import RESOLVED, ConfigError, DemoConfig, load_toml

MOTIONS = ("cmu_131_01_first40", "fast_arm_rotations")
TINY = with_(
    DemoConfig(),
    studio={"frames": 3, "cameras": 4, "motion": str(CLIP), "workers": 1, "surface": "model"},
    run={"overlay_video": False},
)


def _demo(cfg, out, resume=False):
    return run_demo(cfg, out, resume=resume, progress=False)


def _per(out, model, motion):
    return json.loads((out / model / motion / "summary.json").read_text())


def test_demo_writes_both_runs_and_their_folders(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--frames", "3", "--cameras", "4", "--workers", "1",
               "--motion", str(CLIP), "--surface", "model", "--no-overlay-video",
               "--quiet"])  # fmt: skip
    assert rc == 0
    table = capsys.readouterr().out
    assert "ball" in table and "revolute3" in table
    summary = json.loads((out / "summary.json").read_text())
    assert load_toml(out / RESOLVED, DemoConfig) == TINY
    for model in ("ball", "revolute3"):
        run = summary["runs"][model]
        for key in ("mpjpe_mm", "max_joint_error_mm", "mean_iterations", "fps", "frames"):
            assert run[key] is not None, (model, key)
        assert run["frames"] == 6  # 3 frames of each motion
        for motion in MOTIONS:
            folder = out / model / motion
            per = _per(out, model, motion)
            assert per["status"] == "complete" and per["frames"] == 3
            assert run["motions"][motion]["mpjpe_mm"] == pytest.approx(per["mpjpe_mm"])
            for name in ("joints.csv", "poses.npz", "motion.bvh", "joints.trc", "joints.c3d",
                         "motion.glb", "report.html"):  # fmt: skip
                assert (folder / name).stat().st_size > 0
            # by default the lengths are fitted to the silhouettes: the rendered body's ...
            lengths = per["prepared"]["lengths"]
            assert (lengths["overall"], lengths["limbs"]) == (1.0, 1.0), (model, motion)
            # ... through cameras refined first, once per motion for both models
            cameras = per["prepared"]["cameras"]
            assert cameras["because"] == "before the lengths fit to the silhouettes"
            assert per["prepared"] == _per(out, "ball", motion)["prepared"]
        assert run["mpjpe_mm"] < 20.0
    for motion in MOTIONS:
        assert (out / "prepared" / motion / "prepared.json").exists()
    # the index links every run's report, each to a file that is there
    index = (out / "index.html").read_text()
    links = re.findall(r'href="([^"]+)"', index)
    assert sorted(links) == sorted(f"{m}/{n}/report.html" for m in ("ball", "revolute3")
                                   for n in MOTIONS)  # fmt: skip
    assert all((out / link).is_file() for link in links)
    # the results page's tables are made from this summary
    import importlib.util

    spec = importlib.util.spec_from_file_location("results_page", TOOLS / "results_page.py")
    page = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(page)
    rows = page.demo_section(summary)
    per = summary["runs"]["ball"]["motions"]["fast_arm_rotations"]
    assert any(r.startswith("| ball | fast_arm_rotations | 3 | " + format(per["mpjpe_mm"], ".2f"))
               for r in rows), rows  # fmt: skip
    assert any(
        summary["versions"]["commit"] in line for line in rows if summary["versions"]["commit"]
    )


def test_demo_resume_goes_on_only_with_the_same_configuration(tmp_path):
    """--resume with more frames extends the runs, with the first frames as they were; with
    another noise it is refused, naming it; the workers change no result."""
    out = tmp_path / "demo"
    cfg = with_(TINY, studio={"frames": 2, "models": ("ball",)}, preparation={"fit_lengths": "off"})
    _demo(cfg, out)
    folder = out / "ball" / "fast_arm_rotations"
    with np.load(folder / "poses.npz") as z:
        first = z["params"].copy()
    longer = with_(cfg, studio={"frames": 3, "workers": 2})
    _demo(longer, out, resume=True)
    per = json.loads((folder / "summary.json").read_text())
    assert per["frames"] == 3 and per["resumed_from_frame"] == 2
    with np.load(folder / "poses.npz") as z:
        np.testing.assert_array_equal(z["params"][:2], first)
    with pytest.raises(ConfigError, match=r'studio.noise: "" -> "erosion"'):
        _demo(with_(longer, studio={"noise": "erosion"}), out, resume=True)
    with pytest.raises(ConfigError, match=r"tracking\.outline_scale: 1\.0 -> 0\.5"):
        _demo(with_(longer, tracking={"outline_scale": 0.5}), out, resume=True)


def test_demo_passes_the_options_on(tmp_path):
    """The paper's rays, a half-resolution outline and the camera refinement reach the
    tracker and the preparation; the fits use the motion's first 5 frames even when fewer are
    tracked."""
    out = tmp_path / "demo"
    cfg = with_(TINY, studio={"frames": 2, "models": ("ball",)},
                tracking={"tangent_planes": False, "outline_scale": 0.5},
                preparation={"refine_cameras": "always", "fit_lengths": "off"})  # fmt: skip
    _demo(cfg, out)
    assert load_toml(out / RESOLVED, DemoConfig) == cfg
    per = _per(out, "ball", "fast_arm_rotations")
    cameras = per["prepared"]["cameras"]
    assert cameras["because"] == "asked" and cameras["frames"] == 5 and cameras["rounds"] == 4
    assert len(cameras["turns_deg"]) == 4
    assert per["frames"] == 2 and per["prepared"]["contour_offset"]["frames"] == 5


@pytest.mark.parametrize(("noise", "thicker"), [("dilation", True), ("erosion", False)])
def test_girth_fitting_follows_grown_and_shrunk_silhouettes(tmp_path, noise, thicker):
    """Without the contour offset, the girth fit thickens the tracked body for silhouettes grown
    by 2 px and thins it for silhouettes shrunk by 2 px (the studio renders the default human:
    girth 1 is the truth). With the offset (the default) the bias is the offset's, and the
    fitted girth lies closer to the truth than without it."""
    cfg = with_(TINY, studio={"models": ("ball",), "noise": noise},
                preparation={"fit_lengths": "off", "fit_girth": True})  # fmt: skip

    def fitted(label, **preparation):
        _demo(with_(cfg, preparation=preparation), tmp_path / label)
        return {m: _per(tmp_path / label, "ball", m) for m in MOTIONS}

    without = fitted("without", contour_offset_px=0.0)
    with_offset = fitted("with")
    for motion in MOTIONS:
        girth = without[motion]["prepared"]["girth"]["girth"]
        assert (girth > 1.0) if thicker else (girth < 1.0), (motion, girth)
        g_offset = with_offset[motion]["prepared"]["girth"]["girth"]
        assert abs(g_offset - 1.0) < abs(girth - 1.0), (motion, g_offset, girth)
    if thicker:  # the fitted body is the one tracked: it covers the grown silhouettes better
        plain = fitted("plain", contour_offset_px=0.0, fit_girth=False)
        for motion in MOTIONS:
            assert without[motion]["iou"]["mean"] > plain[motion]["iou"]["mean"] + 0.01


def test_simulated_detector_projects_the_rendered_keypoints():
    from twistcap.body import load_default_human
    from twistcap.body.poses import reach_pose, walk_pose
    from twistcap.camera import studio_ring
    from twistcap.keypoints.sets import MEDIAPIPE_POSE, keypoint_points
    from twistcap.sources.studio import SimulatedDetector

    human = load_default_human("decimated")
    rig = studio_ring(4)
    poses = [walk_pose(human), reach_pose(human)]
    exact = SimulatedDetector(human, rig, poses, sigma_px=0.0, dropout=0.0)
    kpp = keypoint_points(human, MEDIAPIPE_POSE)
    X = kpp.points.positions(human.kinematics(poses[1]))
    kp = exact.keypoints(1)
    for c, cam in enumerate(rig):
        assert np.allclose(kp[c, kpp.keypoint, :2], cam.project(X)[0], atol=1e-12)
    assert np.all(kp[:, kpp.keypoint, 2] == 0.9)
    unmapped = np.setdiff1d(np.arange(len(MEDIAPIPE_POSE)), kpp.keypoint)
    assert np.all(kp[:, unmapped, 2] == 0)
    noisy = SimulatedDetector(human, rig, poses, sigma_px=5.0, dropout=0.3, seed=3)
    a, b = noisy.keypoints(0), noisy.keypoints(0)
    assert np.array_equal(a, b, equal_nan=True)  # the same frame, the same detections
    kept = a[:, kpp.keypoint, 2] > 0
    assert 0.5 < kept.mean() < 0.85
    err = a[:, kpp.keypoint, :2][kept] - exact.keypoints(0)[:, kpp.keypoint, :2][kept]
    assert 4.0 < err.std() < 6.0


def test_demo_fits_the_body_to_simulated_keypoints(tmp_path, capsys):
    """The tracked body is 5 % taller with 8 % longer limbs than the rendered one; fitted to
    exact keypoints it comes back to the rendered proportions ("auto" fits the lengths to the
    keypoints when there are keypoints)."""
    from twistcap.body import load_default_human

    out = tmp_path / "demo"
    _demo(with_(TINY, studio={"models": ("ball",), "noise": "body_model", "keypoints": 0.0}), out)
    per = _per(out, "ball", "fast_arm_rotations")
    lengths = per["prepared"]["lengths"]
    assert lengths["from"] == "keypoints"
    assert lengths["overall"] == pytest.approx(1 / 1.05, rel=2e-3)
    assert lengths["limbs"]["LeftForeArm"] == pytest.approx(1 / 1.08, rel=2e-3)
    assert lengths["height_m"] == pytest.approx(load_default_human().height, rel=5e-3)
    assert per["keypoint_px"]["max"] < 5.0
    assert main(["demo", "--out", str(out), "--fit-lengths", "keypoints"]) == 2
    assert "--fit-lengths: = 'keypoints' needs keypoints" in capsys.readouterr().err


def test_demo_refines_the_cameras_when_the_views_disagree(tmp_path):
    """With the moderate calibration error the contour offset does not settle; by default the
    demo then refines the cameras and measures the offset again, which settles, and tracks
    better than with refine_cameras = "never" (which keeps the contours as segmented). With a
    given offset nothing tells it the views disagree."""
    cfg = with_(TINY, studio={"motion": "", "cameras": 8, "models": ("ball",),
                              "noise": "calibration"},
                preparation={"fit_lengths": "off"})  # fmt: skip
    runs = {}
    for label, preparation in (("auto", {}), ("never", {"refine_cameras": "never"}),
                               ("given", {"contour_offset_px": 0.0})):  # fmt: skip
        _demo(with_(cfg, preparation=preparation), tmp_path / label)
        runs[label] = _per(tmp_path / label, "ball", "fast_arm_rotations")
    auto = runs["auto"]["prepared"]
    assert auto["cameras"]["because"] == "the views disagree"
    assert auto["cameras"]["contour_offset"]["settled"] is False
    assert auto["contour_offset"]["settled"] is True
    assert abs(auto["contour_offset"]["offset_px"]) < 1.0  # the masks are exact
    never = runs["never"]["prepared"]
    assert never["cameras"] is None and never["contour_offset"]["offset_px"] == 0.0
    assert runs["auto"]["iou"]["mean"] > runs["never"]["iou"]["mean"] + 0.1
    assert runs["auto"]["mpjpe_mm"] < runs["never"]["mpjpe_mm"]
    given = runs["given"]["prepared"]
    assert given["cameras"] is None and given["contour_offset"] == {"offset_px": 0.0, "given": True}
