"""The paper's experiments: the figures they report are the quantities they claim to be."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twistcap import lie
from twistcap.body.baseline import mirrored_angles, revolute_rotation
from twistcap.experiments.convergence import (
    TARGET_RIGHT_SHOULDER,
    arm_rotation_pair,
    convergence_poses,
    partway_pose,
    run_convergence,
)
from twistcap.experiments.grid import grid_angles, grid_starts, grid_target, run_grid
from twistcap.experiments.setup import make_setup, section4_lines
from twistcap.solve.system import point_line_distances


@pytest.fixture(scope="module")
def setup():
    return make_setup()


def test_shoulder_rotation_is_the_revolute_model(setup):
    """The grid's angles are the revolute model's (theta1, theta2, theta3) of Eq. 17."""
    theta = np.array([0.3, 1.1, -2.0])
    variant = setup.variant
    sk = variant.model.skeleton
    pose = variant.model.rest_pose()
    ang = pose.angles.copy()
    ang[list(variant.triples["RightArm"]), 0] = theta
    ang[list(variant.triples["LeftArm"]), 0] = mirrored_angles(theta)
    ball = variant.to_ball_pose(pose.replace(angles=ang))
    np.testing.assert_allclose(
        ball.rotations[setup.ball.skeleton.index("RightArm")], revolute_rotation(theta), atol=1e-14
    )
    # the mirrored left arm is the mirror image of the right arm
    M = np.diag([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(
        ball.rotations[setup.ball.skeleton.index("LeftArm")],
        M @ revolute_rotation(theta) @ M,
        atol=1e-14,
    )
    assert sk.n_dof == setup.ball.skeleton.n_dof


def test_section4_correspondences(setup):
    _, target = convergence_poses(setup)
    lines_b, lines_r = section4_lines(setup, target)
    assert len(lines_b) == 8 * setup.ball.mesh.n_vertices
    # zero error at the target, for both models
    kin = setup.ball.kinematics(target)
    assert point_line_distances(kin, lines_b).max() < 1e-12
    kin_r = setup.revolute.kinematics(setup.variant.from_ball_pose(target))
    assert point_line_distances(kin_r, lines_r).max() < 1e-12
    # the target's right shoulder is near the revolute model's singular configuration
    r = setup.variant.from_ball_pose(target)
    theta = r.angles[list(setup.variant.triples["RightArm"]), 0]
    np.testing.assert_allclose(theta, TARGET_RIGHT_SHOULDER, atol=1e-12)
    assert abs(theta[1] - np.pi / 2) < 0.15


def test_convergence_experiment_reports_what_it_measured(tmp_path, setup):
    summary = run_convergence(tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["models"].keys() == {"ball", "revolute3"}
    start, target = convergence_poses(setup)
    lines_b, _ = section4_lines(setup, target)
    first = point_line_distances(setup.ball.kinematics(start), lines_b).mean()
    for name, m in on_disk["models"].items():
        assert len(m["errors"]) == m["iterations"] + 1
        assert m["errors"][0] == pytest.approx(first, rel=1e-12)
        assert m["monotonic"] == bool(np.all(np.diff(m["errors"]) <= 0))
        if m["converged"]:
            assert m["max_vertex_error_m"] < 1e-6, name
    # the sweep's last row is the experiment itself; its first errors grow with the fraction
    sweep = on_disk["sweep"]
    assert [r["fraction"] for r in sweep] == [0.25, 0.5, 0.75, 1.0]
    for name in ("ball", "revolute3"):
        assert sweep[-1][name]["iterations"] == on_disk["models"][name]["iterations"]
    first = [r["ball"]["initial_error_m"] for r in sweep]
    assert first == sorted(first) and first[-1] == pytest.approx(
        on_disk["models"]["ball"]["errors"][0]
    )
    # the pair from the arm rotations: frame 0 and a frame near the revolute singularity
    pair = on_disk["arm_rotation_pair"]
    assert pair["frames"][0] == 0 and pair["frames"][1] > 0
    assert abs(abs(pair["right_shoulder_theta2"]) - np.pi / 2) < 0.15
    a, b, _ = arm_rotation_pair(setup)
    lines_b, _ = section4_lines(setup, b)
    first = point_line_distances(setup.ball.kinematics(a), lines_b).mean()
    for name, m in pair["models"].items():
        assert len(m["errors"]) == m["iterations"] + 1
        assert m["errors"][0] == pytest.approx(first, rel=1e-12)
        if m["converged"]:
            assert m["errors"][-1] < 1e-9, name
    sh = summary["right_shoulder"]
    assert len(sh["revolute_angles"]) == on_disk["models"]["revolute3"]["iterations"] + 1
    assert len(sh["ball_scaled_axis"]) == on_disk["models"]["ball"]["iterations"] + 1
    # the ball joint's last scaled axis is the target's
    np.testing.assert_allclose(
        lie.so3_exp(sh["ball_scaled_axis"][-1]), revolute_rotation(TARGET_RIGHT_SHOULDER), atol=1e-6
    )
    for f in (
        "error_vs_iterations.png",
        "revolute_angles.png",
        "ball_scaled_axis.png",
        "poses.png",
    ):
        assert (tmp_path / f).stat().st_size > 10_000


def test_partway_pose_follows_each_geodesic(setup):
    from scipy.spatial.transform import Rotation, Slerp

    start, target = convergence_poses(setup)
    np.testing.assert_allclose(
        partway_pose(start, target, 0.0).rotations, start.rotations, atol=1e-12
    )
    end = partway_pose(start, target, 1.0)
    np.testing.assert_allclose(end.rotations, target.rotations, atol=1e-12)
    np.testing.assert_allclose(end.root, target.root, atol=1e-12)
    f = 0.3
    mid = partway_pose(start, target, f)
    j = setup.ball.skeleton.index("RightArm")
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([start.rotations[j], target.rotations[j]]))
    np.testing.assert_allclose(mid.rotations[j], slerp([f]).as_matrix()[0], atol=1e-12)
    # the root moves on the screw from start to target: g_s expm(f logm(g_s^-1 g_t)), computed
    # here with scipy's matrix exponential and logarithm
    from scipy.linalg import expm, logm

    screw = start.root @ expm(f * np.real(logm(np.linalg.inv(start.root) @ target.root)))
    np.testing.assert_allclose(mid.root, screw, atol=1e-10)
    np.testing.assert_allclose(partway_pose(start, target, 0.0).root, start.root, atol=1e-12)
    np.testing.assert_allclose(
        mid.angles, start.angles + f * (target.angles - start.angles), atol=1e-15
    )


def test_grid_targets_follow_the_grid(setup):
    angles = grid_angles(10)
    assert angles.shape == (1000, 3)
    np.testing.assert_allclose(np.unique(angles), 2 * np.pi * np.arange(10) / 10)
    t = grid_target(setup, 123, angles[123])
    sk = setup.ball.skeleton
    np.testing.assert_allclose(
        t.rotations[sk.index("RightArm")], revolute_rotation(angles[123]), atol=1e-15
    )
    # reproducible, and different per target in the other parameters
    t2 = grid_target(setup, 123, angles[123])
    np.testing.assert_array_equal(t.root, t2.root)
    assert not np.allclose(grid_target(setup, 124, angles[124]).root, t.root)
    starts = grid_starts(setup)
    r = setup.variant.from_ball_pose(starts["non_orthogonal"])
    theta2 = r.angles[setup.variant.triples["RightArm"][1], 0]
    assert abs(theta2) > 0.5  # the first and third axes are far from orthogonal there


def test_small_grid_statistics_match_the_runs(tmp_path):
    summary = run_grid(tmp_path, workers=1, n=2, progress=False)
    for start in ("orthogonal", "non_orthogonal"):
        for name in ("ball", "revolute3"):
            s = summary["starts"][start][name]
            it = np.array(s["iterations"])
            conv = np.array(s["converged"])
            assert it.shape == (8,)
            assert np.all(it[~conv] == 50) and np.all(it <= 50)
            assert s["mean"] == pytest.approx(it.mean())
            assert s["median"] == pytest.approx(np.median(it))
            assert s["not_converged"] == int((~conv).sum())
    assert (tmp_path / "histogram_orthogonal.png").is_file()
    assert (tmp_path / "histogram_non_orthogonal.png").is_file()
