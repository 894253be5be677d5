"""Anatomical angles: the Z-X-Y decomposition against scipy, the conventions' signs by what the
joints do (forward kinematics), the mirror between sides, the singularity, and the sigmas against
Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.test_kinematics import random_pose
from twistcap import lie
from twistcap.body.anatomy import GIMBAL_MARGIN_DEG, anatomy_of, cardan_zxy
from twistcap.body.angle_sigma import AngleSigma, parameter_covariance
from twistcap.body.baseline import three_revolute_variant
from twistcap.body.kinematics import apply_update
from twistcap.body.pose import Pose
from twistcap.body.poses import t_pose
from twistcap.camera import studio_ring
from twistcap.solve import (
    ModelPoints,
    SolverOptions,
    lines_from_pixels,
    pose_covariance,
    solve_pose,
)


@pytest.fixture(scope="module")
def anatomy(human):
    return anatomy_of(human)


def test_cardan_zxy_is_scipys_intrinsic_zxy(rng):
    R = Rotation.random(500, random_state=1)
    a, b, c = cardan_zxy(R.as_matrix())
    np.testing.assert_allclose(np.stack([a, b, c], 1), R.as_euler("ZXY"), atol=1e-9)


def test_cardan_zxy_at_gimbal_lock_gives_a_value_that_rebuilds_the_rotation():
    R = Rotation.from_euler("ZXY", [[0.3, np.pi / 2, 0.4], [-1.0, -np.pi / 2, 0.2]]).as_matrix()
    a, b, c = cardan_zxy(R)
    assert np.all(np.isfinite([a, b, c]))
    np.testing.assert_allclose(c, 0.0)
    back = Rotation.from_euler("ZXY", np.stack([a, b, c], 1)).as_matrix()
    np.testing.assert_allclose(back, R, atol=1e-7)


def _with_rotation(human, pose, name, R):
    rot = pose.rotations.copy()
    rot[human.skeleton.index(name)] = R
    return pose.replace(rotations=rot)


def test_hip_and_shoulder_angles_are_the_cardan_angles_put_in(human, anatomy):
    """A joint turned by Rz(a) Rx(b) Ry(c) in its anatomical frames reads (a, b, c) on the right
    and (a, -b, -c) on the left (mirrored)."""
    rest = human.rest_pose()
    abc = np.radians([25.0, -12.0, 30.0])
    for name, prefix, side, signs in (("RightUpLeg", "hip", "r", (1, 1, 1)),
                                      ("LeftUpLeg", "hip", "l", (1, -1, -1)),
                                      ("RightArm", "shoulder", "r", (1, 1, 1))):  # fmt: skip
        cardan = next(c for c in anatomy._cardans if c.joint == human.skeleton.index(name))
        Rrel = Rotation.from_euler("ZXY", abc).as_matrix()
        rest_rel = cardan.parent_frame.T @ cardan.child_frame  # the rest's own angles
        L = cardan.parent_frame @ Rrel @ rest_rel @ cardan.child_frame.T
        # read relative to the rest: R_rel = Rrel @ rest_rel, so compare with that
        want = np.degrees(Rotation.from_matrix(Rrel @ rest_rel).as_euler("ZXY")) * signs
        values, _ = anatomy.angles([_with_rotation(human, rest, name, L)])
        cols = [
            anatomy.column[f"{prefix}_{k}_{side}"] for k in ("flexion", "adduction", "rotation")
        ]
        np.testing.assert_allclose(values[0, cols], want, atol=1e-9)


def test_signs_mean_what_the_table_says(human, anatomy):
    """Positive flexion swings the knee forward (hip), the ankle backward (knee), the wrist
    forward (elbow) and the toes up (ankle), seen in the posed joint centres and vertices."""
    sk = human.skeleton
    rest = human.rest_pose()

    def moved(pose, joint):
        return (
            human.joint_centres(pose)[sk.index(joint)] - human.joint_centres(rest)[sk.index(joint)]
        )

    flex = lie.so3_exp(np.array([-0.3, 0.0, 0.0]))  # about -x (the subject's right): flexion
    hip = _with_rotation(human, rest, "LeftUpLeg", flex)
    assert anatomy.angles([hip])[0][0, anatomy.column["hip_flexion_l"]] > 10
    assert moved(hip, "LeftLeg")[1] < -0.05  # the knee forward (-y)
    for hinge, distal, axis_sign in (("LeftLeg", "LeftFoot", 1), ("RightForeArm", "RightHand", -1)):
        j = sk.index(hinge)
        h = next(h for h in anatomy._hinges if h.joint == j)
        ang = rest.angles.copy()
        ang[j, 0] = 0.4 * h.sign
        pose = rest.replace(angles=ang)
        name = {"LeftLeg": "knee_flexion_l", "RightForeArm": "elbow_flexion_r"}[hinge]
        got = anatomy.angles([pose])[0][0, anatomy.column[name]]
        base = anatomy.angles([rest])[0][0, anatomy.column[name]]
        assert got - base == pytest.approx(np.degrees(0.4))
        assert axis_sign * moved(pose, distal)[1] > 0.02  # knee: ankle back; elbow: wrist forward
    j = sk.index("RightFoot")
    s = next(s for s in anatomy._saddles if s.joint == j)
    ang = rest.angles.copy()
    ang[j, 0] = 0.3 * s.signs[0]
    toes = human.mesh.weights[:, j] > 0.5
    up = human.vertices(rest.replace(angles=ang))[toes, 2] - human.vertices(rest)[toes, 2]
    assert up.mean() > 0.005
    assert (
        anatomy.angles([rest.replace(angles=ang)])[0][0, anatomy.column["ankle_dorsiflexion_r"]] > 0
    )


def test_a_mirrored_pose_swaps_the_sides_angles(human, anatomy, rng):
    """The ball joints of a pose mirrored through the sagittal plane (x -> -x) give the other
    side's values, with the trunk's bending and rotation negated."""
    sk = human.skeleton
    M = np.diag([-1.0, 1.0, 1.0])
    pose = random_pose(sk, rng, max_angle=0.8)
    pose = pose.replace(angles=np.zeros_like(pose.angles), root=np.eye(4))
    rot = pose.rotations.copy()
    for j, n in enumerate(sk.names):
        other = n.replace("Left", "#").replace("Right", "Left").replace("#", "Right")
        rot[sk.index(other)] = M @ pose.rotations[j] @ M
    mirrored = pose.replace(rotations=rot)
    a = anatomy.angles([pose])[0][0]
    b = anatomy.angles([mirrored])[0][0]
    for i, n in enumerate(anatomy.names):
        if n.startswith(("hip", "shoulder")):
            other = n[:-1] + ("r" if n.endswith("l") else "l")
            assert b[anatomy.column[other]] == pytest.approx(a[i], abs=1e-9), n
        elif n.startswith(("lumbar", "thorax", "neck")):
            sign = 1 if n.endswith("extension") else -1
            assert b[i] == pytest.approx(sign * a[i], abs=1e-9), n


def test_the_t_pose_is_flagged_near_the_shoulders_singularity_and_has_values(human, anatomy):
    values, flags = anatomy.angles([t_pose(human)])
    assert np.all(np.isfinite(values))
    groups = {g for g, on in zip(anatomy.cardan_groups, flags[0], strict=True) if on}
    assert groups == {"shoulder_l", "shoulder_r"}
    assert abs(values[0, anatomy.column["shoulder_adduction_l"]]) > 90 - GIMBAL_MARGIN_DEG


def test_both_models_read_the_same_angles(human, rng):
    variant = three_revolute_variant(human)
    anatomy = anatomy_of(human)
    pose = random_pose(human.skeleton, rng, max_angle=0.6)
    rev = variant.from_ball_pose(pose)
    np.testing.assert_allclose(anatomy.angles([variant.to_ball_pose(rev)])[0],
                               anatomy.angles([pose])[0], atol=1e-9)  # fmt: skip
    with pytest.raises(ValueError, match="ball-joint form"):
        anatomy_of(variant.model)


def test_parameter_covariance_matches_the_scatter_of_least_squares(rng):
    """s^2 (A^T A)^-1 against the covariance of repeated weighted fits with known noise."""
    A = rng.normal(size=(200, 4))
    w = rng.uniform(0.5, 2.0, 200)
    x_true = rng.normal(size=4)
    sigma = 0.3
    fits, predicted = [], []
    for _ in range(2000):
        b = A @ x_true + rng.normal(0, sigma, 200) / np.sqrt(w)
        Aw, bw = A * np.sqrt(w)[:, None], b * np.sqrt(w)
        x = np.linalg.lstsq(Aw, bw, rcond=None)[0]
        sse = float(np.sum((Aw @ x - bw) ** 2))
        fits.append(x)
        predicted.append(parameter_covariance(Aw.T @ Aw, sse, 200))
    empirical = np.cov(np.array(fits).T)
    mean = np.mean(predicted, axis=0)
    np.testing.assert_allclose(np.diag(mean), np.diag(empirical), rtol=0.1)
    # an entry of a covariance from n draws scatters by about sqrt(2 / n) of the variances
    np.testing.assert_allclose(mean, empirical, atol=4 * np.sqrt(2 / 2000) * mean.max())


@pytest.mark.parametrize("model_kind", ["ball", "revolute"])
def test_angle_sigmas_match_monte_carlo_through_the_decomposition(human, rng, model_kind):
    """Updates drawn from a covariance, applied, decomposed: the angles' spread is the sigma."""
    variant = three_revolute_variant(human)
    tracked = human if model_kind == "ball" else variant.model
    to_ball = (lambda p: p) if model_kind == "ball" else variant.to_ball_pose
    sk = tracked.skeleton
    pose = random_pose(human.skeleton, rng, max_angle=0.5)
    pose = pose if model_kind == "ball" else variant.from_ball_pose(pose)
    G = rng.normal(size=(sk.n_dof, sk.n_dof))
    cov = 1e-5 * (G @ G.T / sk.n_dof + np.eye(sk.n_dof))
    sig = AngleSigma(anatomy_of(human), sk, to_ball)
    predicted = sig.sigmas(pose, cov)
    draws = rng.multivariate_normal(np.zeros(sk.n_dof), cov, size=3000)
    base = sig.anatomy.angles([to_ball(pose)])[0][0]
    values = np.array([sig.anatomy.angles([to_ball(apply_update(sk, pose, d))])[0][0]
                       for d in draws])  # fmt: skip
    spread = (values - base).std(axis=0)
    np.testing.assert_allclose(predicted, spread, rtol=0.08)


def test_pose_covariance_predicts_the_scatter_of_fits_to_noisy_pixels(human, rng):
    """Pixels of the model's vertices with Gaussian noise in eight cameras, fitted again and
    again: the sigmas from each fit's normal equations against the angles' spread over fits."""
    rig = studio_ring(8)
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh)
    truth = random_pose(sk, rng, max_angle=0.4).replace(root=np.eye(4))
    X = human.vertices(truth)
    ids = rng.choice(X.shape[0], 600, replace=False)
    sig = AngleSigma(anatomy_of(human), sk)
    values, sigmas = [], []
    for _ in range(40):
        pi, ci, px = [], [], []
        for c, cam in enumerate(rig):
            p, _ = cam.project(X[ids])
            pi.append(ids)
            ci.append(np.full(ids.size, c))
            px.append(p + rng.normal(0, 2.0, p.shape))
        lines = lines_from_pixels(rig, pts, np.concatenate(pi), np.concatenate(ci),
                                  np.concatenate(px))  # fmt: skip
        fit = solve_pose(sk, truth, lines, SolverOptions(max_iterations=20)).pose
        values.append(sig.anatomy.angles([fit])[0][0])
        sigmas.append(sig.sigmas(fit, pose_covariance(sk, fit, lines)))
    spread = np.array(values).std(axis=0)
    mean_sigma = np.mean(sigmas, axis=0)
    ratio = spread[3:] / mean_sigma[3:]
    assert 0.7 < np.median(ratio) < 1.3, ratio
    assert np.all((ratio > 0.4) & (ratio < 2.0)), dict(
        zip(sig.anatomy.names[3:], ratio.round(2), strict=True)
    )


def test_a_pose_the_constraints_do_not_determine_gets_the_cap(human):
    sk = human.skeleton
    sig = AngleSigma(anatomy_of(human), sk)
    AtA = np.eye(sk.n_dof)
    hand = sk.dof_offsets[sk.index("LeftHand")]
    AtA[hand, hand] = 0.0  # nothing holds the left wrist's first angle
    cov = parameter_covariance(AtA, 1.0, 1000)
    s = sig.sigmas(Pose.identity(sk), cov)
    assert s[sig.anatomy.column["wrist_flexion_l"]] == 180.0
    assert s[sig.anatomy.column["knee_flexion_l"]] < 180.0
