"""angles.csv and angles.mot of real runs: the values are the decomposition of the poses the run
kept, the errors are small against the studio's truth, and OpenSim reads the motion file."""

from __future__ import annotations

import csv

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
from twistcap.export.trc import OPENSIM_FROM_OURS

TINY = with_(
    DemoConfig(),
    studio={"frames": 4, "cameras": 8, "motion": str(CLIP), "workers": 1},
    run={"overlay_video": False, "report": False},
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
    # eight cameras determine the large joints; a hand no contour point falls on gets the cap
    big = [anatomy.column[n] for n in anatomy.names if n.startswith(("hip", "knee", "shoulder"))]
    assert np.all(sigma[:, big] < 5), sigma[:, big].max()
    assert set(np.unique(sigma[sigma >= 20])) <= {180.0}


@pytest.mark.parametrize("model", ["ball", "revolute3"])
def test_the_angles_are_close_to_the_studios_truth(demo, model):
    import json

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
