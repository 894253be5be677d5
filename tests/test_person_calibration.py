"""Camera poses from the person alone: the synthetic studio (poses against the true rig after the
similarity the gauge leaves free, the floor and the scale), and what it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import unposed
from twistcap import lie
from twistcap.body.pose import Pose
from twistcap.body.skeleton import JointKind
from twistcap.calibration.compare import similarity_errors
from twistcap.calibration.person import (
    NOSE_TO_STATURE,
    PersonCalibrationError,
    leave_out_crowded,
    person_extrinsics,
)
from twistcap.camera import Camera, CameraRig, look_at, studio_ring
from twistcap.keypoints.sets import MEDIAPIPE_POSE, keypoint_points
from twistcap.sources.studio import SimulatedDetector


def _walk(model, rng, n):
    """``n`` upright poses spread over the floor (feet on it), each limb turned a little."""
    sk = model.skeleton
    out = []
    for _ in range(n):
        rest = Pose.identity(sk)
        rot = rest.rotations.copy()
        for j in sk.joints_of_kind(JointKind.BALL):
            a = rng.normal(size=3)
            rot[j] = lie.so3_exp(a / np.linalg.norm(a) * rng.uniform(0, 0.3))
        heading = lie.so3_exp(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
        root = lie.se3_from_rt(heading, np.array([*rng.uniform(-1.0, 1.0, 2), 0.0]))
        out.append(Pose(root, rot, rest.angles))
    return out


def _similarity(got: CameraRig, truth: CameraRig):
    """Scale, per camera rotation (degrees) and centre (mm) errors, and the similarity's
    rotation, of ``got`` against ``truth``."""
    e = similarity_errors(got, truth)
    return e.scale, e.rotation_deg, e.centre_mm, e.R


@pytest.fixture(scope="module")
def studio(human):
    rng = np.random.default_rng(7)
    rig = studio_ring(8)
    poses = _walk(human, rng, 60)
    det = SimulatedDetector(human, rig, poses, sigma_px=1.0, dropout=0.05)
    return rig, poses, np.stack([det.keypoints(k) for k in range(len(poses))])


def test_the_studio_rig_from_its_person(human, studio):
    rig, _, kps = studio
    result = person_extrinsics(unposed(rig), kps, MEDIAPIPE_POSE.names, human.height)
    s, rot, centre, R = _similarity(result.rig, rig)
    # one-pixel noise: the poses up to a similarity, as far as the noise lets them
    assert rot.max() < 0.1 and centre.max() < 10.0, (rot, centre)
    # the bundle's residuals are the detector's noise (a 2-D Gaussian's median radius: 1.18 sigma)
    assert all(0.9 < r < 1.5 for r in result.reprojection_px.values()), result.reprojection_px
    # the gauge: the floor within a degree of the true one, the scale from the height within 2 %
    assert np.degrees(np.arccos((R @ [0.0, 0.0, 1.0])[2])) < 1.0
    assert s == pytest.approx(1.0, abs=0.02)
    assert set(result.order) == set(rig.names)


def test_the_nose_ratio_is_the_default_humans(human_full):
    kp = keypoint_points(human_full, MEDIAPIPE_POSE)
    names = [MEDIAPIPE_POSE.names[i] for i in kp.keypoint]
    nose_z = kp.points.points_rest[names.index("nose"), 2]
    floor = human_full.mesh.vertices_rest[:, 2].min()
    assert NOSE_TO_STATURE == pytest.approx((nose_z - floor) / human_full.height, abs=0.002)


def test_a_camera_that_never_sees_the_person_is_named(human, studio):
    rig, poses, _ = studio
    R, t = look_at(np.array([0.0, 8.0, 1.5]), np.array([0.0, 20.0, 1.5]))  # facing away
    away = Camera("away", rig[0].K, rig[0].dist, R, t, rig[0].width, rig[0].height)
    wide = CameraRig((*rig, away))
    det = SimulatedDetector(human, wide, poses, sigma_px=1.0, dropout=0.05)
    kps9 = np.stack([det.keypoints(k) for k in range(len(poses))])
    with pytest.raises(PersonCalibrationError, match=r"\['away'\] share no view"):
        person_extrinsics(unposed(wide), kps9, MEDIAPIPE_POSE.names, human.height)


def test_too_little_of_the_person_is_refused(human, studio):
    rig, _, kps = studio
    with pytest.raises(PersonCalibrationError, match="no two cameras share"):
        person_extrinsics(unposed(rig), kps[:1], MEDIAPIPE_POSE.names, human.height)
    with pytest.raises(PersonCalibrationError, match=r"4 frames give .* fewer than 100"):
        person_extrinsics(unposed(rig), kps[:4], MEDIAPIPE_POSE.names, human.height)
    with pytest.raises(PersonCalibrationError, match=r"keypoints must be \(frames, 8 cameras"):
        person_extrinsics(unposed(rig), kps[:, :4], MEDIAPIPE_POSE.names, human.height)
    with pytest.raises(PersonCalibrationError, match="height must be positive"):
        person_extrinsics(unposed(rig), kps, MEDIAPIPE_POSE.names, 0.0)


def test_views_of_two_people_are_left_out(human, studio):
    """cam03's detector takes another person in every other frame (the largest of two people):
    with those views, cam03 is placed 32 mm off (the others 6-10 mm, measured); with them left
    out, as the recording's people counts say, every camera within 3 mm, as without them."""
    rig, poses, kps = studio
    other = SimulatedDetector(human, rig, _walk(human, np.random.default_rng(8), len(poses)),
                              sigma_px=1.0, dropout=0.05)  # fmt: skip
    frames = np.arange(0, len(poses), 2)
    mixed, people = kps.copy(), np.ones(kps.shape[:2], int)
    mixed[frames, 3] = np.stack([other.keypoints(k) for k in frames])[:, 3]
    people[frames, 3] = 2
    centre = {}
    cleaned, left_out = leave_out_crowded(mixed, people, rig.names)
    assert left_out == {"cam03": frames.tolist()}
    for label, k in (("mixed", mixed), ("left out", cleaned)):
        result = person_extrinsics(unposed(rig), k, MEDIAPIPE_POSE.names, human.height)
        centre[label] = _similarity(result.rig, rig)[2]
    assert centre["mixed"][3] > 20.0 and centre["left out"].max() < 3.0, centre
    people[:, 5] = 3
    with pytest.raises(PersonCalibrationError, match=r"cameras \['cam05'\] see two or more people "
                       "in every frame"):  # fmt: skip
        leave_out_crowded(mixed, people, rig.names)


def test_the_similarity_of_two_rigs_is_undone():
    """A rig moved by a known similarity (scale 1.3, a turn, a shift): no error after it, and
    the similarity found."""
    rig = studio_ring(8)
    R = lie.so3_exp(np.array([0.3, -0.2, 1.1]))
    s, shift = 1.3, np.array([0.5, -2.0, 0.7])
    # world' = s R world + shift: the camera sees world' points as it saw world ones
    moved = CameraRig(tuple(Camera(c.name, c.K, c.dist, c.R_cam_world @ R.T,
                                   s * c.t_cam_world - c.R_cam_world @ R.T @ shift,
                                   c.width, c.height) for c in rig))  # fmt: skip
    np.testing.assert_allclose(moved[2].centre_world, s * R @ rig[2].centre_world + shift)
    e = similarity_errors(moved, rig)
    assert e.scale == pytest.approx(1 / s) and e.rotation_deg.max() < 1e-6
    assert e.centre_mm.max() < 1e-6
    np.testing.assert_allclose(e.R, R.T, atol=1e-9)
