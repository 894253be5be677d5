"""angles.csv and angles.mot of real runs: the values are the decomposition of the poses the run
kept, the errors are small against the studio's truth, and OpenSim reads the motion file. The
OpenSim step on the studio: OpenSim's own tools scale the model and solve the inverse kinematics
of the virtual markers; the files load in OpenSim, and the marker errors are small."""

from __future__ import annotations

import csv
import importlib.util
import json

import numpy as np
import pytest

from tests.helpers import CLIP, track, with_
from tests.viewers import need_opensim
from twistcap.app.demo import run_demo
from twistcap.body.anatomy import anatomy_of
from twistcap.body.baseline import three_revolute_variant
from twistcap.body.model_file import load_model
from twistcap.body.pose import Pose
from twistcap.config import DemoConfig
from twistcap.export.opensim_ik import MARKER_SET, OpenSimError, marker_names
from twistcap.export.trc import OPENSIM_FROM_OURS
from twistcap.export.virtual_markers import MarkerError, virtual_markers
from twistcap.options import OptionError

# one demo for the module: the angles' files and the OpenSim step
TINY = with_(
    DemoConfig(),
    studio={"frames": 6, "cameras": 8, "motion": str(CLIP), "workers": 1, "surface": "model"},
    run={
        "overlay_video": False,
        "report": False,
        "opensim": importlib.util.find_spec("opensim") is not None,
    },
)
MOTION = "cmu_131_01_first40"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("angles") / "demo"
    run_demo(TINY, out, progress=False)
    return out


def _csv(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows


@pytest.mark.parametrize("model", ["ball", "revolute3"])
def test_the_csv_holds_the_decomposition_of_the_kept_poses(demo, model):
    folder = demo / model / MOTION
    body = load_model(demo / "prepared" / MOTION / "body.json")
    z = np.load(folder / "poses.npz")
    poses = [Pose(z["root"][k], z["rotations"][k], z["angles"][k])
             for k in range(z["root"].shape[0])]  # fmt: skip
    if model == "revolute3":
        poses = [three_revolute_variant(body).to_ball_pose(p) for p in poses]
    anatomy = anatomy_of(body)
    values, _ = anatomy.angles(poses)
    rows = _csv(folder / "angles.csv")
    assert [int(r["frame"]) for r in rows] == list(z["frame"])
    got = np.array([[float(r[n]) for n in anatomy.names] for r in rows])
    np.testing.assert_allclose(got, values, atol=2e-6)
    sigma = np.array([[float(r[f"{n}_sigma"]) for n in anatomy.names] for r in rows])
    np.testing.assert_allclose(sigma, z["angle_sigma"], atol=2e-6)
    assert list(z["angle_names"]) == list(anatomy.names)
    assert np.all(sigma[:, 3:] > 0)
    # eight cameras determine the large joints; a hand few contour points fall on may reach
    # the cap (undetermined), never more
    big = [anatomy.column[n] for n in anatomy.names if n.startswith(("hip", "knee", "shoulder"))]
    assert np.all(sigma[:, big] < 5), sigma[:, big].max()
    assert np.all(sigma[:, 3:] <= 180.0)


@pytest.mark.parametrize("model", ["ball", "revolute3"])
def test_the_angles_are_close_to_the_studios_truth(demo, model):

    summary = json.loads((demo / model / MOTION / "summary.json").read_text())
    rmse = summary["angle_rmse"]
    for name in ("hip_flexion_l", "hip_flexion_r", "knee_flexion_l", "knee_flexion_r",
                 "shoulder_adduction_l", "elbow_flexion_r", "lumbar_extension"):  # fmt: skip
        assert rmse[name] < 3.0, (name, rmse[name])
    assert 0.5 < summary["angle_within_2sigma"] <= 1.0


def test_opensim_reads_the_motion_file(demo):
    opensim = need_opensim()
    folder = demo / "ball" / MOTION
    rows = _csv(folder / "angles.csv")
    storage = opensim.Storage(str(folder / "angles.mot"))
    labels = [storage.getColumnLabels().get(i) for i in range(storage.getColumnLabels().getSize())]
    names = [n for n in rows[0] if n not in ("frame", "time_s", "near_singularity")
             and not n.endswith("_sigma")]  # fmt: skip
    assert labels == ["time", *names]
    assert storage.getSize() == len(rows) and storage.isInDegrees()
    for k in (0, len(rows) - 1):
        state = storage.getStateVector(k)
        assert state.getTime() == pytest.approx(float(rows[k]["time_s"]))
        data = state.getData()
        got = np.array([data.get(i) for i in range(data.getSize())])
        want = np.array([float(rows[k][n]) for n in names])
        want[:3] = OPENSIM_FROM_OURS @ want[:3]  # the pelvis in OpenSim's ground axes
        np.testing.assert_allclose(got, want, atol=1e-6)
    assert got[1] == pytest.approx(float(rows[-1]["pelvis_tz"]), abs=1e-6)  # OpenSim's y is up


def test_a_run_on_the_studio_example_writes_its_angles(studio_config, tmp_path):
    out = tmp_path / "run"
    track(studio_config, out)
    rows = _csv(out / "angles.csv")
    assert len(rows) == 5
    assert all(r["near_singularity"] == "" for r in rows)
    body = load_model(out / "prepared" / "body.json")
    assert list(rows[0])[2] == anatomy_of(body).names[0]


def _poses(folder, body, model):
    with np.load(folder / "poses.npz") as z:
        poses = [Pose(z["root"][k], z["rotations"][k], z["angles"][k])
                 for k in range(z["root"].shape[0])]  # fmt: skip
    if model == "revolute3":
        poses = [three_revolute_variant(body).to_ball_pose(p) for p in poses]
    return poses


@pytest.mark.parametrize("motion", [MOTION, "fast_arm_rotations"])
@pytest.mark.parametrize("model", ["ball", "revolute3"])
def test_opensim_scales_and_solves_with_small_marker_errors(demo, model, motion):
    opensim = need_opensim()
    folder = demo / model / motion
    summary = json.loads((folder / "summary.json").read_text())
    assert "opensim_skipped" not in summary, summary.get("opensim_skipped")  # say why
    osdir = folder / "opensim"
    # the marker errors OpenSim reports, read with OpenSim
    errors = opensim.Storage(str(osdir / "ik_marker_errors.sto"))
    labels = errors.getColumnLabels()
    rms_col = [labels.get(i) for i in range(labels.getSize())].index("marker_error_RMS") - 1
    rms = np.array([errors.getStateVector(k).getData().get(rms_col)
                    for k in range(errors.getSize())])  # fmt: skip
    assert rms.size == 6
    assert summary["opensim"]["marker_rms_mm"]["median"] == pytest.approx(1000 * np.median(rms))
    # placed markers: Pose2Sim's own marker positions leave about 50 mm, a placement in a wrong
    # pose 30-70 mm (tools/angles_table.py measures the goal over longer runs)
    assert np.all(rms < 0.025), rms
    # the joint-centre markers, posed by OpenSim itself from ik.mot, are where ours are
    scaled = opensim.Model(str(osdir / "model_scaled.osim"))
    errors = _marker_errors_mm(opensim, scaled, osdir)
    joints = [n for n in errors if n[1:] in ("Hip", "Knee", "Ankle", "Shoulder", "Elbow", "Wrist")]
    assert np.mean([errors[n] for n in joints]) < 5.0, errors
    assert scaled.getTotalMass(scaled.initSystem()) == pytest.approx(70.0, rel=1e-6)
    assert scaled.getMarkerSet().getSize() == len(marker_names(MARKER_SET))
    # the IK motion: OpenSim's coordinates for every frame
    ik = opensim.Storage(str(osdir / "ik.mot"))
    assert ik.getSize() == 6
    names = [ik.getColumnLabels().get(i) for i in range(ik.getColumnLabels().getSize())]
    assert {"knee_angle_r", "hip_flexion_l", "elbow_flex_r"} <= set(names)
    assert (osdir / "ik_coordinates.png").stat().st_size > 0


def _marker_errors_mm(opensim, model, osdir) -> dict[str, float]:
    """Per marker, the mean distance over the frames between the model's marker posed by
    ik.mot (OpenSim's own kinematics) and markers.trc's."""
    from twistcap.export.opensim_ik import read_sto

    state = model.initSystem()
    labels, values = read_sto(osdir / "ik.mot")
    trc = opensim.TimeSeriesTableVec3(str(osdir / "markers.trc"))
    names = list(trc.getColumnLabels())
    coordinates = model.getCoordinateSet()
    out = np.zeros(len(names))
    for f in range(values.shape[0]):
        for i, name in enumerate(labels[1:]):
            c = coordinates.get(name)
            rotational = c.getMotionType() == opensim.Coordinate.Rotational
            c.setValue(state, np.radians(values[f, i + 1]) if rotational else values[f, i + 1],
                       False)  # fmt: skip
        model.assemble(state)
        model.realizePosition(state)
        row = trc.getRowAtIndex(f)
        for j, name in enumerate(names):
            p = model.getMarkerSet().get(name).getLocationInGround(state)
            out[j] += 1000 * np.linalg.norm([p.get(a) - row[j][a] for a in range(3)])
    return dict(zip(names, out / values.shape[0], strict=True))


def test_the_markers_file_holds_the_tracked_bodys_points(demo):
    """TimeSeriesTableVec3 of markers.trc against the virtual markers recomputed from poses.npz
    and the fitted body, mapped to OpenSim's axes."""
    opensim = need_opensim()
    folder = demo / "ball" / MOTION
    body = load_model(demo / "prepared" / MOTION / "body.json")
    names = marker_names(MARKER_SET)
    want = virtual_markers(body, names).positions(body, _poses(folder, body, "ball"))
    table = opensim.TimeSeriesTableVec3(str(folder / "opensim" / "markers.trc"))
    assert list(table.getColumnLabels()) == names
    for k in (0, table.getNumRows() - 1):
        row = table.getRowAtIndex(k)
        got = np.array([[row[i][a] for a in range(3)] for i in range(len(names))])
        np.testing.assert_allclose(got, want[k] @ OPENSIM_FROM_OURS.T, atol=1e-6)


def test_a_model_file_opensim_cannot_load_is_named_before_tracking(tmp_path):
    need_opensim()
    bad = tmp_path / "broken.osim"
    bad.write_text("<OpenSimDocument><Model name='x'><BodySet><objects><Body name='a'>")
    cfg = with_(TINY, run={"opensim_model": str(bad)})
    with pytest.raises(OpenSimError, match=r"broken\.osim"):
        run_demo(cfg, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()  # nothing was prepared nor tracked


def test_a_marker_set_naming_markers_the_body_lacks_lists_them(human, tmp_path):
    text = MARKER_SET.read_text().replace('name="LHeel"', 'name="LSpine3"')
    text = text.replace('name="RHeel"', 'name="C7"')
    bad = tmp_path / "markers.xml"
    bad.write_text(text)
    with pytest.raises(MarkerError, match=r"\['LSpine3', 'C7'\]"):
        virtual_markers(human, marker_names(bad))
    need_opensim()
    with pytest.raises(MarkerError, match=r"\['LSpine3', 'C7'\]"):  # a run says it at once
        run_demo(with_(TINY, run={"opensim_markers": str(bad)}), tmp_path / "out",
                 progress=False)  # fmt: skip
    assert not (tmp_path / "out").exists()


def test_asking_for_opensim_without_it_says_what_to_install(monkeypatch):
    import importlib.util

    from twistcap.run.options import RunOptions

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "opensim" else real(name, *a))  # fmt: skip
    with pytest.raises(OptionError, match=r"twistcap\[opensim\]"):
        RunOptions(opensim=True)
    assert RunOptions(opensim=False).opensim is False


def test_the_marker_placer_holds_the_pose_and_has_a_task_for_every_marker(tmp_path):
    """The placer's setup as OpenSim reads it: each coordinate held at its value, each marker a
    task of weight 1 (the placer names its worst marker by an index into its marker tasks; with
    none it read past them, an intermittent bad_alloc or crash)."""
    opensim = need_opensim()
    from twistcap.export.opensim_ik import SCALING_SETUP, _held_at

    names = marker_names(MARKER_SET)
    pose = {"knee_angle_r": -0.5, "pelvis_tx": 0.25}
    setup = tmp_path / SCALING_SETUP.name
    setup.write_text(_held_at(SCALING_SETUP.read_text(), pose, names))
    tool = opensim.ScaleTool(str(setup))  # alive while its task set is read
    tasks = tool.getMarkerPlacer().getIKTaskSet()
    markers, held = [], {}
    for i in range(tasks.getSize()):
        marker = opensim.IKMarkerTask.safeDownCast(tasks.get(i))
        if marker is not None:
            markers.append((marker.getName(), marker.getApply(), marker.getWeight()))
        coordinate = opensim.IKCoordinateTask.safeDownCast(tasks.get(i))
        if coordinate is not None:
            assert coordinate.getValueType() == opensim.IKCoordinateTask.ManualValue
            held[coordinate.getName()] = coordinate.getValue()
    assert markers == [(n, True, 1.0) for n in names]
    assert held == pose


def test_the_pose_held_is_the_first_passs_in_radians_and_beyond_the_ranges_where_it_is():
    """The fast arm rotations take the arms past their (unclamped) ranges; the placer must
    hold them there, not at the range's end, or the markers are placed on another pose."""
    opensim = need_opensim()
    from twistcap.export.opensim_ik import MODEL, _in_model_units

    pose = {"arm_flex_l": 120.0, "knee_angle_r": 30.0, "pelvis_tx": 0.5, "no_such": 1.0}
    held = _in_model_units(opensim, MODEL, pose)
    assert held == pytest.approx({"arm_flex_l": np.radians(120.0),
                                  "knee_angle_r": np.radians(30.0), "pelvis_tx": 0.5})  # fmt: skip
    model = opensim.Model(str(MODEL))
    assert held["arm_flex_l"] > model.getCoordinateSet().get("arm_flex_l").getRangeMax()
