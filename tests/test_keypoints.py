"""Keypoints: the sets and their map to the model, triangulation, OpenPose files, keypoint
constraints in the tracker, left/right swaps, subject fitting and automatic initialisation.
References are independent: projections of known points, the skinning of the mesh, the
generating pose and the generating scale factors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twistcap.body import skin_vertices
from twistcap.body.poses import reach_pose, walk_pose
from twistcap.body.proportions import scaled_model
from twistcap.camera import studio_ring
from twistcap.keypoints.initialise import (
    InitialisationError,
    fit_subject,
    initial_pose,
    joint_keypoints,
)
from twistcap.keypoints.openpose import KeypointFileError, OpenPoseFolders, read_openpose_json
from twistcap.keypoints.sets import (
    MEDIAPIPE_POSE,
    OPENPOSE_BODY25,
    check_detections,
    keypoint_distances,
    keypoint_points,
    resolve_sides,
)
from twistcap.keypoints.triangulate import triangulate
from twistcap.track import icp as icp_module
from twistcap.track.icp import IcpOptions, SilhouetteFitter


@pytest.fixture(scope="module")
def rig():
    return studio_ring(8)


def detections_of(rig, model, kset, pose, noise_px=0.0, rng=None):
    """What a perfect detector would report: the projections of the keypoints' model points
    (confidence 1; unmapped keypoints undetected)."""
    kpp = keypoint_points(model, kset)
    X = kpp.points.positions(model.kinematics(pose))
    out = np.full((len(rig), len(kset), 3), np.nan)
    out[..., 2] = 0.0
    for c, cam in enumerate(rig):
        px, _ = cam.project(X)
        if noise_px:
            px = px + rng.normal(0, noise_px, px.shape)
        out[c, kpp.keypoint, :2] = px
        out[c, kpp.keypoint, 2] = 1.0
    return out, X


def test_mirrored_swaps_every_left_and_right_and_nothing_else():
    for kset in (MEDIAPIPE_POSE, OPENPOSE_BODY25):
        m = kset.mirrored
        assert np.array_equal(m[m], np.arange(len(kset)))  # an involution
        for i, j in enumerate(m):
            a, b = kset.names[i], kset.names[j]
            if i == j:  # no side in the name
                if kset is MEDIAPIPE_POSE:
                    assert "left" not in a and "right" not in a, a
                else:
                    assert a[0] not in "LR" or a[1].islower(), a  # "LWrist", but "Neck"
            else:
                swapped = a.replace("left", "#").replace("right", "left").replace("#", "right")
                if kset is OPENPOSE_BODY25:
                    swapped = {"L": "R", "R": "L"}[a[0]] + a[1:]
                assert b == swapped
    assert MEDIAPIPE_POSE.names[MEDIAPIPE_POSE.mirrored[11]] == "right_shoulder"


def test_keypoint_points_move_with_the_skeleton_and_the_skin(human):
    pose = reach_pose(human)
    kin = human.kinematics(pose)
    kpp = keypoint_points(human, MEDIAPIPE_POSE)
    X = kpp.points.positions(kin)
    verts = skin_vertices(kin, human.mesh)
    for i, label in enumerate(kpp.labels):
        if " vertex " in label:
            v = int(label.split()[-1])
            assert np.allclose(X[i], verts[v], atol=1e-12)
        else:
            assert np.allclose(X[i], kin.centres_world[human.skeleton.index(label)], atol=1e-12)
    jk = joint_keypoints(MEDIAPIPE_POSE)
    assert MEDIAPIPE_POSE.names[jk["LeftForeArm"]] == "left_elbow"
    assert OPENPOSE_BODY25.names[joint_keypoints(OPENPOSE_BODY25)["RightLeg"]] == "RKnee"


def test_check_detections_names_the_bad_entry(rig):
    kp = np.zeros((len(rig), len(MEDIAPIPE_POSE), 3))
    kp[..., 2] = 1.0
    with pytest.raises(ValueError, match=r"\(8, 33, 3\)"):
        check_detections(kp[:3], len(rig), MEDIAPIPE_POSE)
    bad = kp.copy()
    bad[2, 13, 0] = np.nan
    with pytest.raises(ValueError, match="camera 2, keypoint 'left_elbow': pixel is not finite"):
        check_detections(bad, len(rig), MEDIAPIPE_POSE, "frame 4")
    bad = kp.copy()
    bad[1, 0, 2] = 1.5
    with pytest.raises(ValueError, match=r"confidence 1\.5 not in"):
        check_detections(bad, len(rig), MEDIAPIPE_POSE)


def test_triangulation_recovers_points_and_drops_a_wrong_view(rig, rng):
    X = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], (10, 3))
    kp = np.zeros((len(rig), 10, 3))
    for c, cam in enumerate(rig):
        kp[c, :, :2] = cam.project(X)[0]
    kp[..., 2] = 1.0
    kp[3, 4, :2] += (250.0, -120.0)  # one camera's detection of point 4 is elsewhere
    kp[:, 7, 2] = 0.0
    kp[5, 7, 2] = 0.9  # point 7 seen in one view only
    tri = triangulate(rig, kp)
    ok = np.arange(10) != 7
    assert np.allclose(tri.points[ok], X[ok], atol=1e-9)
    assert np.all(np.isnan(tri.points[7]))
    assert not tri.used[3, 4] and tri.used[:, 4].sum() == 7
    assert tri.reprojection_px[3, 4] == pytest.approx(np.hypot(250, 120), rel=0.05)
    assert np.nanmax(tri.reprojection_px[tri.used]) < 1e-6
    loose = triangulate(rig, kp, outlier_px=None)  # without the test the wrong view drags it
    assert np.linalg.norm(loose.points[4] - X[4]) > 0.01


def test_openpose_file_takes_the_largest_person_and_rejects_bad_files(tmp_path):
    K = len(OPENPOSE_BODY25)
    small = np.zeros((K, 3))
    small[:5] = [[100, 100, 0.9], [110, 120, 0.8], [105, 130, 0.9], [100, 140, 0.7], [0, 0, 0]]
    big = np.zeros((K, 3))
    big[:, :2] = np.column_stack([np.linspace(300, 700, K), np.linspace(200, 1200, K)])
    big[:, 2] = 0.8
    big[3, 2] = 0.0
    p = tmp_path / "f_000000000000_keypoints.json"
    people = [{"pose_keypoints_2d": a.ravel().tolist()} for a in (small, big)]
    p.write_text(json.dumps({"version": 1.3, "people": people}))
    kp = read_openpose_json(str(p))
    assert np.allclose(kp[[0, 1, 2, 4]], big[[0, 1, 2, 4]])
    assert kp[3, 2] == 0 and np.all(np.isnan(kp[3, :2]))
    p.write_text(json.dumps({"people": []}))
    assert np.all(read_openpose_json(str(p))[:, 2] == 0)
    p.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1, 2, 3]}]}))
    with pytest.raises(KeypointFileError, match="has 3 numbers, openpose_body25 needs 75"):
        read_openpose_json(str(p))
    p.write_text("{not json")
    with pytest.raises(KeypointFileError, match="not valid JSON"):
        read_openpose_json(str(p))


def test_openpose_folders_read_per_camera_frames_and_count_files(tmp_path):
    rig = studio_ring(2)
    K = len(OPENPOSE_BODY25)
    for c in rig.names:
        d = tmp_path / c
        d.mkdir()
        for f in range(12):
            a = np.zeros((K, 3))
            a[0] = (f, 10 + f, 0.5)
            a[1] = (f + 5, 30, 0.6)
            (d / f"x_{f}_keypoints.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": a.ravel().tolist()}]})
            )
    pats = {c: str(tmp_path / c / "*.json") for c in rig.names}
    src = OpenPoseFolders(rig, pats, [2, 10])  # natural order: x_10 after x_9
    assert src.keypoints(1)[1, 0, :2].tolist() == [10, 20]
    with pytest.raises(KeypointFileError, match="frames up to 12"):
        OpenPoseFolders(rig, pats, [0, 12])
    with pytest.raises(KeypointFileError, match="no keypoint files for camera"):
        OpenPoseFolders(rig, {rig.names[0]: pats[rig.names[0]]}, [0])


def test_keypoints_alone_fit_the_keypoint_positions(human, rig, monkeypatch):
    target = walk_pose(human)
    kp, X = detections_of(rig, human, MEDIAPIPE_POSE, target)
    # run to convergence: no early stop on the pose or the residual
    monkeypatch.setattr(icp_module, "POSE_TOL", 1e-9)
    monkeypatch.setattr(icp_module, "RESIDUAL_RTOL", 0.0)
    opt = IcpOptions(cues="keypoints", max_rounds=30)
    fitter = SilhouetteFitter(human, rig, opt, MEDIAPIPE_POSE)
    fit = fitter.fit([None] * len(rig), human.rest_pose(), kp)
    got = fitter.keypoint_points.points.positions(human.kinematics(fit.pose))
    assert np.abs(got - X).max() < 1e-4  # the keypoints do not fix every DoF, their points yes
    assert fit.correspondences.tolist() == [15] * len(rig)


def test_a_camera_with_left_and_right_swapped_is_used_swapped(human, rig, rng):
    pose = walk_pose(human)
    kp, _ = detections_of(rig, human, MEDIAPIPE_POSE, pose, 1.0, rng)
    bad = kp.copy()
    bad[2] = kp[2, MEDIAPIPE_POSE.mirrored]  # the detector confused the sides in camera 2
    kpp = keypoint_points(human, MEDIAPIPE_POSE)
    kin = human.kinematics(pose)
    used, d, swapped = resolve_sides(rig, kpp, MEDIAPIPE_POSE, kin, bad, 0.5, 200.0, 0.5)
    assert swapped.tolist() == [c == 2 for c in range(len(rig))]
    assert np.array_equal(used, kp, equal_nan=True)
    assert np.nanmax(d) < 6.0
    raw = keypoint_distances(rig, kpp, kin, bad, 0.5)
    assert np.nanmax(raw[2]) > 50 and np.allclose(np.delete(raw, 2, 0), np.delete(d, 2, 0))
    _, _, never = resolve_sides(rig, kpp, MEDIAPIPE_POSE, kin, bad, 0.5, 200.0, 0.0)
    assert not never.any()
    # only the legs swapped in camera 5 (common for a person seen from the side)
    legs = kp.copy()
    legs[5] = kp[5, MEDIAPIPE_POSE.mirrored_part("legs")]
    assert not np.array_equal(legs[5], kp[5], equal_nan=True)
    used, d, swapped = resolve_sides(rig, kpp, MEDIAPIPE_POSE, kin, legs, 0.5, 200.0, 0.5)
    assert swapped.tolist() == [c == 5 for c in range(len(rig))]
    assert np.array_equal(used, kp, equal_nan=True) and np.nanmax(d) < 6.0
    # only the arms swapped in camera 1 ("foot_index" is not a hand's "index": the feet stay)
    arms = kp.copy()
    arms[1] = kp[1, MEDIAPIPE_POSE.mirrored_part("arms")]
    feet = [MEDIAPIPE_POSE.names.index(n) for n in ("left_foot_index", "right_foot_index")]
    assert np.array_equal(arms[1, feet], kp[1, feet], equal_nan=True)
    used, d, swapped = resolve_sides(rig, kpp, MEDIAPIPE_POSE, kin, arms, 0.5, 200.0, 0.5)
    assert swapped.tolist() == [c == 1 for c in range(len(rig))]
    assert np.array_equal(used, kp, equal_nan=True)


def test_both_cues_weigh_keypoints_by_their_share(human, rig):
    # the share is a fraction of the total weight: 0.25 of it on 15 x 8 keypoint lines
    from twistcap.render.raster import rasterize
    from twistcap.silhouette.views import observe

    pose = walk_pose(human)
    verts = human.vertices(pose)
    views = [observe(rasterize(cam, verts, human.mesh.faces).mask) for cam in rig]
    kp, _ = detections_of(rig, human, MEDIAPIPE_POSE, pose)
    fitter = SilhouetteFitter(human, rig, IcpOptions(cues="both", max_rounds=1), MEDIAPIPE_POSE)

    def share_of_keypoints(detections):
        # the constraints of the first round, as fit() solves them
        lines = fitter.constraints_at([v.contour for v in views], pose, detections)
        is_kp = lines.point_index >= human.mesh.n_vertices
        assert is_kp.sum() == 15 * len(rig)
        return lines.weights[is_kp].sum() / lines.weights.sum()

    assert share_of_keypoints(kp) == pytest.approx(0.25, rel=1e-9)
    # every detection 200 px off: Huber weights 20 / 200 lower the keypoints' pull to
    # (0.1 / 3) / (1 + 0.1 / 3) of the total
    off = kp.copy()
    off[..., 0] += 200.0
    assert share_of_keypoints(off) == pytest.approx((0.1 / 3) / (1 + 0.1 / 3), rel=1e-6)
    with pytest.raises(ValueError, match="keypoint_share must lie in"):
        IcpOptions(keypoint_share=1.0)
    with pytest.raises(ValueError, match="needs a keypoint set"):
        SilhouetteFitter(human, rig, IcpOptions(cues="both"))


def test_initial_pose_from_triangulated_points(human, rig, rng):
    target = reach_pose(human)
    kp, X = detections_of(rig, human, MEDIAPIPE_POSE, target, 0.5, rng)
    P = triangulate(rig, kp).points
    pose = initial_pose(human, MEDIAPIPE_POSE, P)
    kpp = keypoint_points(human, MEDIAPIPE_POSE)
    got = kpp.points.positions(human.kinematics(pose))
    assert np.linalg.norm(got - X, axis=1).max() < 0.01  # 0.5 px noise: millimetres
    # joints without keypoints (the spine inside the torso) are not fixed by them: a bend shared
    # differently between LowerBack and Spine puts the shoulders at the same place
    J = np.linalg.norm(human.joint_centres(pose) - human.joint_centres(target), axis=1)
    assert J.max() < 0.1
    P[[MEDIAPIPE_POSE.names.index(n) for n in ("left_hip", "right_hip")]] = np.nan
    with pytest.raises(InitialisationError, match="fewer than three of the shoulder and hip"):
        initial_pose(human, MEDIAPIPE_POSE, P)


def test_fit_subject_recovers_scale_and_arm_lengths(human, rig):
    limbs = {"LeftArm": 1.12, "RightArm": 1.12, "LeftForeArm": 0.93, "RightForeArm": 0.93,
             "LeftUpLeg": 1.15, "RightUpLeg": 1.15, "LeftLeg": 0.9, "RightLeg": 0.9}  # fmt: skip
    truth = scaled_model(human, 1.07, limbs)
    frames = []
    for pose in (walk_pose(truth), reach_pose(truth), truth.rest_pose()):
        kp, _ = detections_of(rig, truth, MEDIAPIPE_POSE, pose)
        frames.append(triangulate(rig, kp).points)
    sf = fit_subject(human, MEDIAPIPE_POSE, np.stack(frames))
    # the shoulder-to-hip distance changes a little with the spine's pose: 5e-5 here
    assert sf.overall == pytest.approx(1.07, rel=1e-4)
    assert sf.limbs["LeftArm"] == pytest.approx(1.12, rel=1e-4)
    assert sf.limbs["RightForeArm"] == pytest.approx(0.93, rel=1e-4)
    assert sf.limbs["LeftUpLeg"] == pytest.approx(1.15, rel=1e-4)  # longer legs: same torso
    assert sf.limbs["RightLeg"] == pytest.approx(0.9, rel=1e-4)
    assert sf.model.height == pytest.approx(truth.height, rel=1e-3)
    assert np.allclose(sf.model.skeleton.centres_rest, truth.skeleton.centres_rest, atol=2e-4)
    assert sf.frames_used == 3 and not sf.notes
    huge = scaled_model(human, 1.6)
    kp, _ = detections_of(rig, huge, MEDIAPIPE_POSE, huge.rest_pose())
    sf = fit_subject(human, MEDIAPIPE_POSE, triangulate(rig, kp).points[None])
    assert sf.overall == pytest.approx(1.25) and "clamped" in sf.notes[0]
    with pytest.raises(InitialisationError, match="shoulders and hips were not all seen"):
        fit_subject(human, MEDIAPIPE_POSE, np.full((2, 33, 3), np.nan))


def test_thickened_model_moves_flesh_away_from_the_bones(human):
    from twistcap.body.proportions import thickened_model

    same = thickened_model(human, 1.0)
    assert np.array_equal(same.mesh.vertices_rest, human.mesh.vertices_rest)
    thick = thickened_model(human, 1.2)
    sk = human.skeleton
    assert np.array_equal(thick.skeleton.centres_rest, sk.centres_rest)  # lengths unchanged
    W = human.mesh.weights
    X, Y = human.mesh.vertices_rest, thick.mesh.vertices_rest
    j, c = sk.index("LeftArm"), sk.index("LeftForeArm")
    q0, bone = sk.centres_rest[j], sk.centres_rest[c] - sk.centres_rest[j]
    t = (X - q0) @ bone / (bone @ bone)
    only_arm = (W[:, j] == 1.0) & (t > 0.05) & (t < 0.95)
    assert only_arm.sum() > 10

    def radius(P):
        tt = (P - q0) @ bone / (bone @ bone)
        return np.linalg.norm(P - (q0 + tt[:, None] * bone), axis=1)

    assert np.allclose(radius(Y[only_arm]), 1.2 * radius(X[only_arm]), rtol=1e-12)
    # no flesh moves along a bone: positions along every limb and torso bone are kept
    for seg in ("LeftArm", "Hips", "RightUpLeg", "Spine"):
        from twistcap.body.proportions import _bone_child

        jj, cc = sk.index(seg), _bone_child(human, sk.index(seg))
        ax = sk.centres_rest[cc] - sk.centres_rest[jj]
        ax = ax / np.linalg.norm(ax)
        own = W[:, jj] == 1.0
        assert np.allclose((Y[own] - X[own]) @ ax, 0.0, atol=1e-12)
    hand_only = W[:, sk.index("LeftHand")] == 1.0
    assert hand_only.any() and np.array_equal(Y[hand_only], X[hand_only])
    with pytest.raises(ValueError, match="girth must be a finite positive"):
        thickened_model(human, 0.0)


def test_fit_girth_finds_the_rendered_girth(human, rig):
    from twistcap.body.proportions import thickened_model
    from twistcap.render.raster import rasterize
    from twistcap.silhouette.views import observe
    from twistcap.track.subject import fit_girth

    truth = thickened_model(human, 1.15)
    frames = []
    for pose in (walk_pose(human), reach_pose(human)):
        verts = truth.vertices(pose)
        frames.append((pose, [observe(rasterize(c, verts, truth.mesh.faces).mask) for c in rig]))
    gf = fit_girth(human, rig, frames)
    assert gf.girth == 1.15 and not gf.at_grid_end
    assert gf.scores[1.15] > gf.scores[1.1] and gf.scores[1.15] > gf.scores[1.2]
    assert gf.scores[1.15] > 0.99


def test_keypoint_points_of_the_three_revolute_model_match_the_ball_model(human):
    from twistcap.body import three_revolute_variant

    variant = three_revolute_variant(human)
    pose = walk_pose(human)
    ball = keypoint_points(human, MEDIAPIPE_POSE)
    rev = keypoint_points(variant.model, MEDIAPIPE_POSE)
    a = ball.points.positions(human.kinematics(pose))
    b = rev.points.positions(variant.model.kinematics(variant.from_ball_pose(pose)))
    assert np.allclose(a, b, atol=1e-9)


def test_triangulation_from_four_views_drops_the_wrong_one(rng):
    """Four cameras (as in the lab recording), one detection far off in a random view: the
    wrong view is the one dropped, and the point is exact, in every trial."""
    rig = studio_ring(4)
    X = rng.uniform([-0.6, -0.6, 0.1], [0.6, 0.6, 1.9], (300, 3))
    kp = np.zeros((4, 300, 3))
    for c, cam in enumerate(rig):
        kp[c, :, :2] = cam.project(X)[0]
    kp[..., 2] = 1.0
    bad = rng.integers(0, 4, 300)
    offset = rng.normal(size=(300, 2))
    offset *= rng.uniform(80, 300, (300, 1)) / np.linalg.norm(offset, axis=1, keepdims=True)
    kp[bad, np.arange(300), :2] += offset
    tri = triangulate(rig, kp)
    assert np.array_equal(np.flatnonzero(~tri.used.T.ravel()), np.arange(300) * 4 + bad)
    assert np.allclose(tri.points, X, atol=1e-9)


def test_bad_keypoint_arrays_are_named(human, rig):
    fitter = SilhouetteFitter(human, rig, IcpOptions(cues="keypoints"), MEDIAPIPE_POSE)
    with pytest.raises(ValueError, match=r"keypoints must be \(8, 33, 3\) .* got \(8, 25, 3\)"):
        fitter.fit([None] * len(rig), human.rest_pose(), np.zeros((len(rig), 25, 3)))
    kp = np.zeros((len(rig), 4, 3))
    kp[..., 2] = 1.0
    kp[5, 2, 1] = np.nan
    with pytest.raises(
        ValueError, match="triangulate: camera 5, keypoint '2': pixel is not finite"
    ):
        triangulate(rig, kp)
    with pytest.raises(ValueError, match=r"keypoints must be \(8, 4, 3\) .* got \(3, 4, 3\)"):
        triangulate(rig, kp[:3])


def test_triangulation_ends_when_no_subset_fits(rng):
    """Cameras in a row looking the same way, the first one blind, three detections whose rays
    diverge: every leave-one-out set is bad too; views are still dropped one per pass until
    min_views remain (an earlier version looped here for ever)."""
    from twistcap.camera import Camera, CameraRig, look_at

    cams = []
    for i in range(4):
        R, t = look_at([0.6 * i, -4.0, 1.0], [0.6 * i, 0.0, 1.0])
        K = np.array([[1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]])
        cams.append(Camera(f"c{i}", K, np.zeros(5), R, t, 1000, 1000))
    rig = CameraRig(tuple(cams))
    kp = np.zeros((4, 1, 3))
    kp[1:, 0] = [[100.0, 900.0, 1.0], [900.0, 100.0, 1.0], [500.0, 950.0, 1.0]]
    tri = triangulate(rig, kp, outlier_px=5.0)
    assert tri.used.sum() == 2 and not tri.used[0].any()


def test_the_per_frame_triangulation_check_names_a_miscalibrated_camera(human, tmp_path):
    """Exact keypoints from the studio, but the tracker's calibration has camera 2 turned by
    4°: the triangulation leaves its views out, and its own median error still shows it."""
    from twistcap import lie
    from twistcap.camera import Camera, CameraRig
    from twistcap.run.tracking import Display, RunOptions, run_tracking
    from twistcap.sources.base import WithKeypoints
    from twistcap.sources.studio import SimulatedDetector, StudioSource

    rig = studio_ring(4)
    poses = [walk_pose(human)] * 2
    source = WithKeypoints(
        StudioSource(human, rig, poses), SimulatedDetector(human, rig, poses, 0.0, 0.0)
    )
    turn = lie.so3_exp(np.array([0.0, np.radians(4.0), 0.0]))
    cams = list(rig)
    c2 = cams[2]
    cams[2] = Camera(c2.name, c2.K, c2.dist, turn @ c2.R_cam_world, turn @ c2.t_cam_world,
                     c2.width, c2.height)  # fmt: skip
    opts = RunOptions(overlay_video=False, overlay_every=100)
    s = run_tracking(human, CameraRig(tuple(cams)), source, poses[0], tmp_path / "run", 60.0,
                     IcpOptions(), opts, display=Display(progress=False))  # fmt: skip
    per = s["triangulation_px"]["per_camera_median"]
    assert per["cam02"] > 50.0  # about 4° x 1400 px/rad
    assert max(per[c] for c in ("cam00", "cam01", "cam03")) < 1e-6
    with np.load(tmp_path / "run" / "poses.npz") as z:
        assert z["triangulation_px"].shape == (2, 4)


class _StubDetector:
    """Stands in for MediaPipe: its landmarks depend on every frame it has seen since its last
    reset (as a tracking detector's do), so a replay that skipped or repeated a frame shows."""

    calls = 0

    def __init__(self, options=None):
        self.seen = []

    def reset(self):
        self.seen = []

    def close(self):
        pass

    def release_stderr(self):
        pass

    def process(self, img):
        _StubDetector.calls += 1
        self.seen.append(int(img[0, 0, 0]))
        kp = np.zeros((len(MEDIAPIPE_POSE), 3))
        kp[:, 0] = sum(self.seen)
        kp[:, 1] = len(self.seen)
        kp[:, 2] = 0.9
        mask = np.zeros(img.shape[:2], bool)
        mask[10:30, 10:20] = True
        return mask, kp


def test_segmented_source_replays_the_detector_like_an_uninterrupted_run(tmp_path, monkeypatch):
    """A stub detector (no MediaPipe needed): frames 0-5 with frame 2 unreadable, then a second
    source over frames 0-7 on the same cache: the unreadable frame costs no replay, frame 6
    replays the readable frames before it once, and frames 6-7 equal an uninterrupted run's."""
    import cv2

    import twistcap.sources.segmented as seg
    from twistcap.sources.files import VideoFrames

    monkeypatch.setattr(seg, "MediaPipePose", _StubDetector)
    import twistcap.keypoints.mediapipe_pose as mpp

    monkeypatch.setattr(mpp, "mediapipe_available", lambda: True)
    rig = studio_ring(1, image_size=(64, 48))
    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for f in range(10):
        vw.write(np.full((48, 64, 3), 10 * (f + 1), np.uint8))
    vw.release()
    real_read = VideoFrames.read

    def read(self, c, index):
        return None if index == 2 else real_read(self, c, index)

    monkeypatch.setattr(VideoFrames, "read", read)
    videos = {rig.names[0]: str(path)}
    whole = seg.SegmentedVideoSource(rig, videos, tmp_path / "whole", end=8)
    expect = [whole.keypoints(k) for k in range(8)]
    assert whole.views(2)[0].note == "unreadable video frame 2"
    first = seg.SegmentedVideoSource(rig, videos, tmp_path / "cache", end=6)
    for k in range(6):
        first.keypoints(k)
    _StubDetector.calls = 0
    second = seg.SegmentedVideoSource(rig, videos, tmp_path / "cache", end=8)
    got = [second.keypoints(k) for k in range(8)]
    assert _StubDetector.calls == 5 + 2  # frames 0, 1, 3, 4, 5 replayed once; 6 and 7 new
    for k in range(8):
        assert np.array_equal(got[k], expect[k], equal_nan=True), k


def test_segment_input_without_the_video_extra_says_how_to_install_it(monkeypatch, tmp_path):
    import twistcap.keypoints.mediapipe_pose as mpp
    import twistcap.sources.segmented as seg

    monkeypatch.setattr(mpp, "mediapipe_available", lambda: False)
    rig = studio_ring(1)
    with pytest.raises(
        ValueError, match=r"input kind 'segment': .*pip install 'twistcap\[video\]'"
    ):
        seg.SegmentedVideoSource(rig, {rig.names[0]: "nothing.mp4"}, tmp_path)


def test_threads_give_the_same_fit_with_both_cues(human, rig, rng):
    from twistcap.render.raster import rasterize
    from twistcap.silhouette.views import observe

    target = walk_pose(human)
    verts = human.vertices(target)
    views = [observe(rasterize(cam, verts, human.mesh.faces).mask) for cam in rig]
    kp, _ = detections_of(rig, human, MEDIAPIPE_POSE, target, 3.0, rng)
    kp[4] = kp[4, MEDIAPIPE_POSE.mirrored]  # one swapped view, so the swap test has work
    fits = []
    for threads in (1, 3):
        f = SilhouetteFitter(human, rig, IcpOptions(cues="both", threads=threads), MEDIAPIPE_POSE)
        fits.append(f.fit([v.contour for v in views], walk_pose(human), kp))
        assert f.last_mirrored.tolist() == [c == 4 for c in range(len(rig))]
        f.close()
    assert np.array_equal(
        fits[0].pose.to_vector(human.skeleton), fits[1].pose.to_vector(human.skeleton)
    )
    assert np.array_equal(fits[0].correspondences, fits[1].correspondences)


def test_fit_lengths_finds_the_rendered_size(human):
    """The studio renders a body 3 % smaller with 3 % longer limbs than the tracked one, off
    the coarse grid: the silhouettes give both factors back to within the fine grid's step
    (0.02), and the fitted body explains them better than the unfitted one (which is scored at
    the girth and head grow that suit it, so that they make up for part of its size)."""
    from twistcap.body.proportions import scaled_model
    from twistcap.camera import studio_ring
    from twistcap.sources.studio import StudioSource
    from twistcap.track.icp import IcpOptions
    from twistcap.track.subject import fit_lengths_to_source

    rig4 = studio_ring(4)
    pose = walk_pose(human)
    source = StudioSource(scaled_model(human, 0.97, 1.03), rig4, [pose])
    lf = fit_lengths_to_source(human, rig4, source, pose, IcpOptions(threads=1), 1)
    assert abs(lf.overall - 0.97) <= 0.02 + 1e-9 and abs(lf.limbs - 1.03) <= 0.02 + 1e-9
    assert not lf.at_grid_end
    assert len(lf.scores) == 25 + 8  # the coarse grid and the best's eight neighbours
    coarse = [k for k in lf.scores if k[0] in (0.9, 0.95, 1.0, 1.05, 1.1) and
              k[1] in (0.9, 0.95, 1.0, 1.05, 1.1)]  # fmt: skip
    assert len(coarse) == 25
    assert lf.scores[(lf.overall, lf.limbs)] >= max(lf.scores[k] for k in coarse)
    assert lf.scores[(lf.overall, lf.limbs)] > lf.scores[(1.0, 1.0)]
    with pytest.raises(ValueError, match="positive factors"):
        fit_lengths_to_source(human, rig4, source, pose, IcpOptions(threads=1), 1, (0.0,))


def test_openpose_folders_count_the_people_in_each_view(tmp_path):
    """Two people listed in cam01's file, and two stray detections that are not people: three
    confident keypoints, and ten of confidence 0.1; cam00 has one person."""
    from twistcap.camera import studio_ring

    def person(n_confident: int, confidence: float = 0.9) -> dict:
        flat = np.zeros((len(OPENPOSE_BODY25), 3))
        flat[:n_confident] = [100.0, 200.0, confidence]
        flat[:n_confident, 0] += np.arange(n_confident)
        return {"pose_keypoints_2d": flat.ravel().tolist()}

    rig = studio_ring(2)
    for cam, people in (
        ("cam00", [person(10)]),
        ("cam01", [person(10), person(6), person(3), person(10, 0.1)]),
    ):
        (tmp_path / cam).mkdir()
        (tmp_path / cam / "f_0.json").write_text(json.dumps({"people": people}))
    folders = OpenPoseFolders(rig, {c: str(tmp_path / c / "*.json") for c in rig.names}, [0])
    np.testing.assert_array_equal(folders.people(0), [1, 2])
