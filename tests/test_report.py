"""motion.glb and report.html, checked in the programs that open them: the Khronos validator, a
reader that evaluates the glTF itself, three.js in headless Chromium (the page's own loader),
and bad input to ``twistcap report``."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from tests.helpers import TOOLS, track, with_
from tests.viewers import Glb, blender_command, browser, joints_csv, open_report, validate_gltf
from twistcap.body import load_model
from twistcap.cli import main
from twistcap.export.gltf import GLTF_FROM_OURS, top_influences
from twistcap.run.folder import RUN_FORMAT
from twistcap.run.report import BACKGROUND, ReportError, write_report

FRAMES = 8


@pytest.fixture(scope="module", params=["ball", "revolute3"])
def run(request, studio_config, tmp_path_factory):
    """The studio example tracked for a few frames, stills every third frame."""
    out = tmp_path_factory.mktemp(request.param) / "run"
    cfg = with_(studio_config, input={"end": FRAMES}, run={"overlay_every": 3},
                model={"kind": request.param})  # fmt: skip
    summary = track(cfg, out)
    assert summary["status"] == "complete" and summary["frames"] == FRAMES
    return out


def test_motion_glb_passes_the_khronos_validator(run):
    report = validate_gltf(run / "motion.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasSkins"]
    assert info["maxInfluences"] == 4


def test_the_glb_puts_every_joint_on_joints_csv(run):
    """The file's own node hierarchy and animation, evaluated at every frame, against the
    joint centres the run wrote (rounded to a micrometre there)."""
    glb = Glb(run / "motion.glb")
    names, joints = joints_csv(run / "joints.csv")
    assert glb.times.shape == (FRAMES,)
    np.testing.assert_allclose(glb.times, np.arange(FRAMES) / 60.0, atol=1e-6)
    worst = max(np.abs(glb.joints_world(k, names) - joints[k]).max() for k in range(FRAMES))
    assert worst < 1e-5  # metres: float32 and the CSV's 6 decimals


def test_the_glb_skin_is_the_fitted_body_s(run):
    """Skinned as a glTF viewer does, the mesh is the fitted body (not the default one) at the
    tracked pose: exact where a vertex has at most four weights, and the largest shift where
    the fifth is dropped is small."""
    body = load_model(run / "prepared" / "body.json")
    with np.load(run / "poses.npz") as z:
        revolute = any(str(n).endswith(".r3") for n in z["joint_names"])
    assert revolute == run.parent.name.startswith("revolute3")  # the model tracked
    glb = Glb(run / "motion.glb")
    names, joints = joints_csv(run / "joints.csv")
    assert names == list(body.skeleton.names)
    # the ball-joint pose that puts the body's joints on joints.csv: from the glb's own rotations
    k = FRAMES - 1
    w = glb.world(k)
    G = []
    for j, name in enumerate(names):  # node world = G_j T(q_j)
        m = w[glb.names.index(name)].copy()
        C4 = np.eye(4)
        C4[:3, :3] = GLTF_FROM_OURS
        m_ours = np.linalg.inv(C4) @ m @ C4
        T = np.eye(4)
        T[:3, 3] = -body.skeleton.centres_rest[j]
        G.append(m_ours @ T)
    G = np.array(G)
    ours = body.mesh.vertices_rest  # our skinning of the same G, all weights
    D = (G[:, :3, :] - np.eye(4)[:3]).reshape(len(names), 12)
    A = (body.mesh.weights @ D).reshape(-1, 3, 4)
    ours = ours + np.einsum("vab,vb->va", A[:, :, :3], ours) + A[:, :, 3]
    got = glb.skinned_vertices(k)
    shift = np.linalg.norm(got - ours, axis=1)
    few = (body.mesh.weights > 0).sum(axis=1) <= 4
    assert shift[few].max() < 1e-5
    assert shift.max() < 0.005  # metres; the studio frames give 0.7 mm where fifth weights go
    assert np.abs(joints[k] - G[:, :3, 3] - np.einsum("jab,jb->ja", G[:, :3, :3],
                  body.skeleton.centres_rest)).max() < 1e-5  # fmt: skip


def test_top_influences_keep_the_largest_weights_renormalised():
    w = np.array([[0.1, 0.4, 0.05, 0.3, 0.15], [0.0, 1.0, 0.0, 0.0, 0.0]])
    j, v = top_influences(w)
    assert j.tolist() == [[1, 3, 4, 0], [1, 0, 0, 0]]
    np.testing.assert_allclose(v[0], np.array([0.4, 0.3, 0.15, 0.1]) / 0.95)
    np.testing.assert_allclose(v[1], [1, 0, 0, 0])


def _canvas(driver) -> np.ndarray:
    png = driver.find_element("css selector", "#view canvas").screenshot_as_png
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]  # RGB


def _projected(camera: dict, points_gltf: np.ndarray) -> np.ndarray:
    """Pixels of ``points`` through the page's camera (its column-major matrices)."""
    P = np.array(camera["projection"]).reshape(4, 4).T
    V = np.array(camera["world_inverse"]).reshape(4, 4).T
    x = np.c_[points_gltf, np.ones(len(points_gltf))] @ (P @ V).T
    ndc = x[:, :2] / x[:, 3:]
    return np.c_[(ndc[:, 0] + 1) / 2 * camera["width"], (1 - ndc[:, 1]) / 2 * camera["height"]]


def _set_slider(driver, k: int) -> None:
    """As a user drags it: the value changes, then the input event."""
    driver.execute_script(
        "const s = document.getElementById('slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input'));", k)  # fmt: skip


def test_the_report_in_chromium(run):
    driver = browser()
    try:
        open_report(driver, run / "report.html")
        assert driver.execute_script("return window.twistcap.error") is None
        names, joints = joints_csv(run / "joints.csv")
        bg = np.array([int(BACKGROUND[i : i + 2], 16) for i in (1, 3, 5)])
        first = _canvas(driver)
        cam = driver.execute_script("return window.twistcap.viewCamera()")
        px = np.round(_projected(cam, joints[0] @ GLTF_FROM_OURS.T)).astype(int)
        assert first.shape[:2] == (cam["height"], cam["width"])
        # where the body projects the canvas is not the background; the top corners are
        on_body = [
            np.abs(first[v - 2 : v + 3, u - 2 : u + 3].astype(int) - bg).max() for u, v in px
        ]
        assert min(on_body) > 30, on_body
        assert np.abs(first[:10, :10].astype(int) - bg).max() <= 2
        still_0 = driver.find_element("id", "still").get_attribute("src")
        for k in (3, FRAMES - 1, 2, FRAMES - 1, 0):  # three.js's bones against joints.csv,
            _set_slider(driver, k)  # back again after the clip's end too
            bones = driver.execute_script("return window.twistcap.boneWorld()")
            got = np.array([bones[n] for n in names]) @ np.linalg.inv(GLTF_FROM_OURS).T
            assert np.abs(got - joints[k]).max() < 1e-3
        _set_slider(driver, FRAMES - 1)
        last = _canvas(driver)
        assert np.abs(last.astype(int) - first.astype(int)).max() > 30
        assert driver.find_element("id", "still").get_attribute("src") != still_0
        stills = [int(p.stem[6:11]) for p in (run / "overlays").glob("frame_*.png")]
        shown = max(f for f in stills if f <= FRAMES - 1)
        assert f"frame {shown}" in driver.find_element("id", "still-label").text
        driver.save_screenshot(str(run / "report.png"))
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert errors == []
    finally:
        driver.quit()


def test_report_of_an_interrupted_run_shows_its_frames(run, tmp_path):
    """A run killed after 5 frames (summary still 'running', no motion.glb): the report shows
    the 5 frames' skeleton and says the run is incomplete; in the browser it loads."""
    killed = tmp_path / "killed"
    shutil.copytree(run, killed)
    with np.load(killed / "poses.npz") as z:  # the arrays with one row per frame, cut
        per_frame = {k for k in z.files if z[k].ndim and z[k].shape[0] == z["frame"].shape[0]
                     and not k.startswith(("camera_", "export_", "joint_names", "dof_"))}  # fmt: skip
        cut = {k: z[k][:5] if k in per_frame else z[k] for k in z.files}
    assert "rotations" in per_frame and "camera_K" not in per_frame
    np.savez(killed / "poses.npz", **cut)
    summary = json.loads((killed / "summary.json").read_text())
    summary["status"] = "running"
    (killed / "summary.json").write_text(json.dumps(summary))
    (killed / "motion.glb").unlink()
    (killed / "report.html").unlink()
    assert main(["report", str(killed)]) == 0
    page = (killed / "report.html").read_text()
    assert "This run is incomplete" in page and f"5 of {FRAMES} frames" in page
    assert "No motion.glb" in page
    data = json.loads(page.split('id="twistcap-data">')[1].split("</script>")[0])
    assert data["frames"] == list(range(5)) and data["glb"] is None
    driver = browser()
    try:
        open_report(driver, killed / "report.html")
        assert driver.execute_script("return window.twistcap.error") is None
        driver.execute_script("window.twistcap.setFrame(7)")  # past the end: the last there is
        assert driver.execute_script("return window.twistcap.frame") == 4
        _set_slider(driver, 7)  # the slider's own end
        assert driver.execute_script("return window.twistcap.frame") == 4
    finally:
        driver.quit()


def test_report_embeds_the_run_s_own_glb(run):
    page = (run / "report.html").read_text()
    data = json.loads(page.split('id="twistcap-data">')[1].split("</script>")[0])
    assert base64.b64decode(data["glb"]) == (run / "motion.glb").read_bytes()
    assert len(data["joints"]) == FRAMES * len(data["joint_names"]) * 3


def test_report_refuses_what_is_not_a_run(tmp_path, capsys):
    with pytest.raises(ReportError, match="not a run folder"):
        write_report(tmp_path)
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "summary.json").write_text(json.dumps({"run_format": RUN_FORMAT}))
    with pytest.raises(ReportError, match="no frames yet"):
        write_report(tmp_path)
    (tmp_path / "summary.json").write_text('{"run_format": 99}')
    with pytest.raises(ReportError, match="run format 99"):
        write_report(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"run_format": RUN_FORMAT}))
    (tmp_path / "poses.npz").write_bytes(b"not a zip")
    with pytest.raises(ReportError, match=r"poses\.npz: cannot be read"):
        write_report(tmp_path)


def test_no_report_when_asked_and_one_later(studio_config, tmp_path, capsys):
    out = tmp_path / "run"
    track(with_(studio_config, input={"end": 2}, run={"report": False}), out)
    assert (out / "motion.glb").is_file() and not (out / "report.html").exists()
    assert main(["report", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out / "report.html")
    assert "This run is incomplete" not in (out / "report.html").read_text()


def test_the_demo_index_links_every_run(tmp_path):
    """write_index as the demo calls it: one row per run, a link where it has a report."""
    from twistcap.run.report import write_index

    runs = {"ball/a": {"status": "complete", "frames": 3, "iou": {"mean": 0.91}},
            "revolute3/a": {"status": "failed"}}  # fmt: skip
    (tmp_path / "ball" / "a").mkdir(parents=True)
    (tmp_path / "ball" / "a" / "report.html").write_text("")  # the failed run has none
    page = write_index(tmp_path, runs).read_text()
    assert page.count("<tr>") == 3
    assert 'href="ball/a/report.html"' in page and 'href="revolute3/a' not in page
    assert "<td>revolute3/a</td>" in page
    assert "0.91" in page


def test_blender_s_gltf_importer_puts_the_bones_on_the_joints(run, tmp_path):
    """Blender's own glTF importer, its defaults (it turns glTF's y-up into z-up): every bone
    head at every key on joints.csv."""
    tool = TOOLS / "blender_glb_heads.py"
    out = tmp_path / "heads.json"
    subprocess.run(blender_command(tool, str(run / "motion.glb"), str(out), "60"), check=True,
                   capture_output=True)  # fmt: skip
    got = json.loads(out.read_text())
    names, joints = joints_csv(run / "joints.csv")
    assert got["keys"] == list(range(FRAMES))
    heads = np.stack([np.array(got["heads"][n]) for n in names], axis=1)
    assert np.abs(heads - joints).max() < 1e-3


def test_a_demo_run_s_glb(tmp_path):
    """``twistcap demo``'s runs, both models: each glb passes the validator, and its joints are
    the run's."""
    from tests.test_demo import TINY
    from twistcap.app.demo import run_demo

    out = tmp_path / "demo"
    run_demo(TINY, out, progress=False)
    for glb_path in sorted(out.glob("*/*/motion.glb")):
        report = validate_gltf(glb_path)
        assert report["issues"]["numErrors"] == 0, (glb_path, report["issues"]["messages"])
        assert report["issues"]["numWarnings"] == 0, (glb_path, report["issues"]["messages"])
        names, joints = joints_csv(glb_path.parent / "joints.csv")
        glb = Glb(glb_path)
        assert max(np.abs(glb.joints_world(k, names) - joints[k]).max()
                   for k in range(len(joints))) < 1e-5  # fmt: skip
    assert len(list(out.glob("*/*/motion.glb"))) == 4  # 2 models x 2 motions
