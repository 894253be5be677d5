"""The Plücker-line solver: the moment-based normal equations against the explicit A, recovery of
random poses from exact correspondences, gimbal lock, damping, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_kinematics import random_pose
from twistcap import lie
from twistcap.body import (
    JointKind,
    Pose,
    forward_kinematics,
    point_jacobian,
    three_revolute_variant,
)
from twistcap.body.kinematics import transform_rest_points
from twistcap.camera import studio_ring
from twistcap.solve import (
    CorrespondenceError,
    ModelPoints,
    SolverOptions,
    dense_system,
    lines_from_pixels,
    lines_through_points,
    normal_equations,
    segment_forms,
    solve_pose,
)
from twistcap.solve.system import constraint_jacobians

RIG = studio_ring()


@pytest.fixture(scope="module")
def revolute(human):
    return three_revolute_variant(human)


def test_segment_forms_reproduce_the_point_jacobian(human, rng):
    sk = human.skeleton
    pose = random_pose(sk, rng)
    kin = forward_kinematics(sk, pose)
    segs = rng.integers(0, sk.n_joints, size=50)
    X = rng.normal(size=(50, 3))
    C, D = segment_forms(sk, kin)
    J = C[segs] - lie.hat_so3(X) @ D[segs]
    np.testing.assert_allclose(J, point_jacobian(sk, kin, X, segs), atol=1e-14)


@pytest.mark.parametrize("kind", ["skinned", "rigid", "joints"])
def test_normal_equations_equal_the_explicit_system(human, rng, kind):
    sk = human.skeleton
    if kind == "skinned":
        pts = ModelPoints.from_mesh(
            human.mesh, rng.choice(human.mesh.n_vertices, 400, replace=False)
        )
    elif kind == "rigid":
        v = rng.choice(human.mesh.n_vertices, 400, replace=False)
        pts = ModelPoints.rigid(human.mesh.vertices_rest[v], human.mesh.dominant_segment[v])
    else:
        pts = ModelPoints.joint_centres(sk)
    start, target = random_pose(sk, rng), random_pose(sk, rng)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    lines = type(lines)(lines.points, lines.point_index, lines.n, lines.m,
                        rng.uniform(0.1, 2.0, len(lines)), lines.camera)  # fmt: skip
    kin = forward_kinematics(sk, start)
    ne = normal_equations(sk, kin, lines)
    A, b = dense_system(sk, kin, lines)
    scale = np.abs(A.T @ A).max()
    np.testing.assert_allclose(ne.AtA, A.T @ A, atol=1e-12 * scale)
    np.testing.assert_allclose(ne.Atb, A.T @ b, atol=1e-12 * np.abs(A.T @ b).max())
    # and the distances are the point-to-line distances
    X = pts.positions(kin)[lines.point_index]
    np.testing.assert_allclose(
        ne.distances, lie.point_line_distance(X, lines.n, lines.m), atol=1e-14
    )


def test_explicit_rows_are_hat_n_times_the_jacobian(human, rng):
    """Each correspondence gives three equations of rank two."""
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh, [10, 500, 3000])
    lines = lines_through_points(
        RIG, pts, pts.positions(forward_kinematics(sk, random_pose(sk, rng)))
    )
    kin = forward_kinematics(sk, random_pose(sk, rng))
    A, _ = dense_system(sk, kin, lines)
    for i in range(len(lines)):
        block = A[3 * i : 3 * i + 3]
        assert np.linalg.matrix_rank(block, tol=1e-10) == 2
        np.testing.assert_allclose(lines.n[i] @ block, 0.0, atol=1e-13)  # rows are normal to n
    Jx = constraint_jacobians(sk, kin, lines)
    np.testing.assert_allclose(A[:3], lie.hat_so3(lines.n[0]) @ Jx[0], atol=1e-14)


def perturbed(skeleton, pose, rng, max_angle):
    """``pose`` with every joint moved by up to ``max_angle`` (ball joints and the root by a
    random rotation of that angle or less, angles by at most that much, the root by up to 0.3 m)."""
    rot = pose.rotations.copy()
    ang = pose.angles.copy()
    for j in range(skeleton.n_joints):
        k = JointKind(skeleton.kinds[j])
        if k is JointKind.BALL:
            axis = rng.normal(size=3)
            rot[j] = lie.so3_exp(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle)) @ rot[j]
        elif k is JointKind.SADDLE:
            ang[j] += rng.uniform(-max_angle, max_angle, 2)
        elif k is JointKind.REVOLUTE:
            ang[j, 0] += rng.uniform(-max_angle, max_angle)
    axis = rng.normal(size=3)
    dR = lie.so3_exp(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle))
    root = lie.se3_from_rt(dR, rng.uniform(-0.3, 0.3, 3)) @ pose.root
    return Pose(root, rot, ang)


def pose_errors(skeleton, a: Pose, b: Pose) -> tuple[float, float]:
    """Largest rotation error (rad; geodesic for rotations, wrapped for angles) and translation
    error (m) between two poses."""
    rot_err = [np.linalg.norm(lie.so3_log(a.root[:3, :3].T @ b.root[:3, :3]))]
    for j in skeleton.joints_of_kind(JointKind.BALL):
        rot_err.append(np.linalg.norm(lie.so3_log(a.rotations[j].T @ b.rotations[j])))
    d = a.angles - b.angles
    rot_err.append(np.abs(np.angle(np.exp(1j * d))).max())
    return float(max(rot_err)), float(np.abs(a.root[:3, 3] - b.root[:3, 3]).max())


def _targets(skeleton, rng, n, max_angle=1.0):
    out = []
    for _ in range(n):
        p = random_pose(skeleton, rng, max_angle=max_angle)
        out.append(p.replace(root=lie.se3_from_rt(p.root[:3, :3], rng.uniform(-0.5, 0.5, 3))))
    return out


def test_ball_model_recovers_random_poses_from_starts_within_90_degrees(human, rng):
    """Every joint (root included) off by up to 90 degrees at once. Released down the chain
    (schedule "chain"); all at once, plain Gauss-Newton falls into local minima in about half of
    such starts (a limb twisted by half a turn), see the solver's docstring."""
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh)
    opts = SolverOptions(step="gauss-newton", max_iterations=50, schedule="chain")
    for target in _targets(sk, rng, 3):
        lines = lines_through_points(RIG, pts, human.vertices(target))
        for _ in range(2):
            start = perturbed(sk, target, rng, np.pi / 2)
            res = solve_pose(sk, start, lines, opts)
            rot, trans = pose_errors(sk, res.pose, target)
            assert res.converged
            assert rot < 1e-6 and trans < 1e-6, (rot, trans, res.iterations)


def test_revolute_model_recovers_random_poses_away_from_gimbal_lock(human, revolute, rng):
    sk = revolute.model.skeleton
    pts = ModelPoints.from_mesh(revolute.model.mesh)
    opts = SolverOptions(step="gauss-newton", max_iterations=50, schedule="chain")
    for target_b in _targets(human.skeleton, rng, 3, max_angle=0.9):
        # theta2 = the Euler decomposition's middle angle; targets and starts keep it within
        # 0.9 + 0.5 rad of zero, so at least 0.17 rad away from the lock at pi/2
        target = revolute.from_ball_pose(target_b)
        lines = lines_through_points(RIG, pts, revolute.model.vertices(target))
        start = perturbed(sk, target, rng, 0.5)
        res = solve_pose(sk, start, lines, opts)
        rot, trans = pose_errors(sk, res.pose, target)
        assert res.converged
        assert rot < 1e-6 and trans < 1e-6, (rot, trans, res.iterations)


def test_both_linear_solvers_take_the_same_steps(human, rng):
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh, np.arange(0, human.mesh.n_vertices, 7))
    target = random_pose(sk, rng)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    start = perturbed(sk, target, rng, 0.6)
    res = {
        ls: solve_pose(
            sk,
            start,
            lines,
            SolverOptions(step="gauss-newton", linear_solver=ls, record_poses=True),
        )
        for ls in ("normal", "qr")
    }
    assert res["normal"].iterations == res["qr"].iterations
    np.testing.assert_allclose(res["normal"].errors[:4], res["qr"].errors[:4], rtol=1e-6)


def test_gimbal_lock_two_columns_of_A_coincide_and_an_axis_is_lost(human, revolute):
    """The revolute model at theta2 = pi/2: the columns of A for theta1 and theta3 coincide, A
    loses rank, and the lost direction of rotation is a1 x a2; the ball joint at the same
    geometry keeps all three."""
    sk = revolute.model.skeleton
    i1, i2, i3 = revolute.triples["RightArm"]
    pose = Pose.identity(sk)
    ang = pose.angles.copy()
    ang[[i1, i2, i3], 0] = (0.3, np.pi / 2, -0.4)
    pose = pose.replace(angles=ang)
    arm = [sk.index(n) for n in ("RightArm.r3", "RightForeArm", "RightHand")]
    v = np.flatnonzero(np.isin(revolute.model.mesh.dominant_segment, arm))
    pts = ModelPoints.from_mesh(revolute.model.mesh, v)
    kin = forward_kinematics(sk, pose)
    lines = lines_through_points(RIG, pts, pts.positions(kin) + [0.01, -0.02, 0.005])
    A, _ = dense_system(sk, kin, lines)
    o = sk.dof_offsets
    c1, c2, c3 = A[:, o[i1]], A[:, o[i2]], A[:, o[i3]]
    a1, a3 = kin.axes_world[i1, 0], kin.axes_world[i3, 0]
    np.testing.assert_allclose(c1, np.sign(a1 @ a3) * c3, atol=1e-14 * np.abs(c1).max())
    s = np.linalg.svd(np.stack([c1, c2, c3], axis=1), compute_uv=False)
    assert s[2] / s[0] < 1e-14  # rank 2: one rotation is lost
    # the lost direction: no combination of the three joint rates rotates about a1 x a2
    a2 = kin.axes_world[i2, 0]
    reachable = np.stack([a1, a2, a3], axis=1)
    lost = np.cross(a1, a2)
    assert np.linalg.matrix_rank(reachable, tol=1e-12) == 2
    np.testing.assert_allclose(lost @ reachable, 0.0, atol=1e-15)
    # the ball joint at the same geometry keeps full rank
    pose_b = revolute.to_ball_pose(pose)
    kin_b = forward_kinematics(human.skeleton, pose_b)
    pts_b = ModelPoints.from_mesh(human.mesh, v)
    lines_b = lines_through_points(RIG, pts_b, pts_b.positions(kin_b) + [0.01, -0.02, 0.005])
    A_b, _ = dense_system(human.skeleton, kin_b, lines_b)
    jb = human.skeleton.index("RightArm")
    ob = human.skeleton.dof_offsets[jb]
    sb = np.linalg.svd(A_b[:, ob : ob + 3], compute_uv=False)
    assert sb[2] / sb[0] > 1e-2
    # and the solver reports the condition number of A per iteration
    res = solve_pose(sk, pose, lines, SolverOptions(step="gauss-newton", max_iterations=2))
    assert res.conditions.shape == (res.iterations,)
    assert res.conditions[0] > 1e8


def test_joints_without_correspondences_stay_put(human, rng):
    """Constraints on the legs and pelvis only: both steps leave the unconstrained joints where
    they started, and the pose stays finite."""
    sk = human.skeleton
    legs = [
        sk.index(n)
        for n in ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")
    ]
    v = np.flatnonzero(
        np.isin(human.mesh.dominant_segment, legs) & (human.mesh.weights[:, legs].sum(1) == 1.0)
    )
    pts = ModelPoints.from_mesh(human.mesh, v)
    target = random_pose(sk, rng, max_angle=0.5)
    start = perturbed(sk, target, rng, 0.4)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    free = [sk.index(n) for n in ("LeftArm", "RightArm", "Neck")]
    for step in ("gauss-newton", "levenberg-marquardt"):
        res = solve_pose(sk, start, lines, SolverOptions(step=step))
        assert np.all(np.isfinite(res.pose.to_vector(sk)))
        np.testing.assert_allclose(res.pose.rotations[free], start.rotations[free], atol=1e-9)
        assert res.errors[-1] < 1e-8


def test_levenberg_marquardt_never_increases_the_objective(revolute, rng):
    """LM accepts a step only if the weighted sum of squared distances does not grow."""
    from twistcap.solve.system import point_line_distances

    sk = revolute.model.skeleton
    pts = ModelPoints.from_mesh(
        revolute.model.mesh, np.arange(0, revolute.model.mesh.n_vertices, 5)
    )
    target = random_pose(sk, rng, max_angle=3.0)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    opts = SolverOptions(step="levenberg-marquardt", record_poses=True)
    res = solve_pose(sk, Pose.identity(sk), lines, opts)
    sse = [
        float((point_line_distances(forward_kinematics(sk, p), lines) ** 2).sum())
        for p in res.poses
    ]
    assert len(sse) == res.iterations + 1
    assert np.all(np.diff(sse) <= 0)


def test_every_reported_error_is_the_error_at_that_iterates_pose(human, rng):
    """The errors, the last one included (which is measured without the normal equations, as no
    linearisation follows it), are the mean distances at the recorded poses, bit for bit; and
    a solve cut off after k steps takes the same first k steps as a longer one."""
    from twistcap.solve.system import point_line_distances

    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh, np.arange(0, human.mesh.n_vertices, 7))
    target = random_pose(sk, rng, max_angle=0.8)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    start = perturbed(sk, target, rng, 0.5)
    for step in ("levenberg-marquardt", "gauss-newton"):
        for cap in (1, 2, 3, 50):
            opts = SolverOptions(step=step, max_iterations=cap, record_poses=True)
            res = solve_pose(sk, start, lines, opts)
            assert res.iterations <= cap and len(res.poses) == res.iterations + 1
            for p, e in zip(res.poses, res.errors, strict=True):
                d = point_line_distances(forward_kinematics(sk, p), lines)
                assert e == float(d.mean()), (step, cap)
            if cap < 50:
                assert res.iterations == cap, (step, cap)
                longer = solve_pose(sk, start, lines, SolverOptions(step=step, max_iterations=50))
                np.testing.assert_array_equal(res.errors, longer.errors[: cap + 1])


def test_levenberg_marquardt_stops_at_a_stationary_point_with_noisy_data(human, rng):
    """With noise and outliers the mean distance and the sum of squares disagree; LM must stop
    where the gradient of the sum of squares vanishes, as plain Gauss-Newton does."""
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh, np.arange(0, human.mesh.n_vertices, 10))
    target = random_pose(sk, rng, max_angle=0.6)
    X = pts.positions(forward_kinematics(sk, target)) + rng.normal(scale=0.01, size=(len(pts), 3))
    out = rng.random(len(pts)) < 0.1
    X[out] += rng.normal(scale=0.2, size=(int(out.sum()), 3))
    lines = lines_through_points(RIG, pts, X)
    start = perturbed(sk, target, rng, 0.3)
    for step in ("levenberg-marquardt", "gauss-newton"):
        res = solve_pose(sk, start, lines, SolverOptions(step=step, max_iterations=100))
        assert res.converged, step
        ne = normal_equations(sk, forward_kinematics(sk, res.pose), lines)
        assert np.abs(ne.Atb).max() < 1e-6 * np.abs(ne.AtA).max(), step


def test_levenberg_marquardt_qr_path_takes_the_same_steps(human, rng):
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh, np.arange(0, human.mesh.n_vertices, 9))
    target = random_pose(sk, rng, max_angle=0.6)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    start = perturbed(sk, target, rng, 0.4)
    r_n = solve_pose(sk, start, lines, SolverOptions(linear_solver="normal"))
    r_q = solve_pose(sk, start, lines, SolverOptions(linear_solver="qr"))
    assert r_n.iterations == r_q.iterations
    np.testing.assert_allclose(r_n.errors[:5], r_q.errors[:5], rtol=1e-6)


def test_line_constraints_need_unit_directions(human):
    pts = ModelPoints.joint_centres(human.skeleton)
    lines = lines_through_points(RIG, pts, pts.points_rest + 0.01)
    with pytest.raises(CorrespondenceError, match="unit directions"):
        type(lines)(
            lines.points, lines.point_index, 2 * lines.n, lines.m, lines.weights, lines.camera
        )


def test_bad_correspondences_give_clear_errors(human):
    pts = ModelPoints.joint_centres(human.skeleton)
    good = dict(point_index=np.array([0, 1, 2]), camera_index=np.array([0, 1, 7]),
                pixels=np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]]))  # fmt: skip

    def call(**kw):
        return lines_from_pixels(RIG, pts, **{**good, **kw})

    assert len(call()) == 3
    with pytest.raises(CorrespondenceError, match=r"pixels: correspondence 1 is NaN"):
        call(pixels=np.array([[10.0, 20.0], [np.nan, 40.0], [50.0, 60.0]]))
    with pytest.raises(
        CorrespondenceError,
        match=r"camera_index: correspondence 2 names camera 8, but the rig has 8",
    ):
        call(camera_index=np.array([0, 1, 8]))
    with pytest.raises(CorrespondenceError, match="there are no correspondences"):
        call(
            point_index=np.array([], dtype=int),
            camera_index=np.array([], dtype=int),
            pixels=np.zeros((0, 2)),
        )
    with pytest.raises(
        CorrespondenceError, match=r"pixels has shape \(2, 2\) but point_index has 3 entries"
    ):
        call(pixels=np.zeros((2, 2)))
    with pytest.raises(
        CorrespondenceError, match=r"camera_index has shape \(2,\) but point_index has 3"
    ):
        call(camera_index=np.array([0, 1]))
    with pytest.raises(
        CorrespondenceError, match=r"point_index: correspondence 0 names model point 99"
    ):
        call(point_index=np.array([99, 1, 2]))
    with pytest.raises(CorrespondenceError, match=r"weights: correspondence 1 is -1.0"):
        call(weights=np.array([1.0, -1.0, 1.0]))
    lines = call(weights=np.zeros(3))
    with pytest.raises(CorrespondenceError, match="all correspondence weights are zero"):
        solve_pose(human.skeleton, Pose.identity(human.skeleton), lines)


def test_constraints_are_grouped_per_point_as_np_unique_groups_them(human, rng):
    from twistcap.solve.system import _unique_points, group_lines

    for n_points, M in ((1, 1), (5, 40), (4001, 9000), (4001, 3)):
        idx = rng.integers(0, n_points, size=M)
        uid, slot = _unique_points(idx, n_points)
        ref_uid, ref_slot = np.unique(idx, return_inverse=True)
        np.testing.assert_array_equal(uid, ref_uid)
        np.testing.assert_array_equal(slot, ref_slot)
        assert uid.dtype == slot.dtype == np.int64
    # the sums per point against a plain loop
    pts = ModelPoints.joint_centres(human.skeleton)
    lines = lines_through_points(RIG, pts, pts.points_rest + 0.01)
    lines = lines.subset(rng.permutation(len(lines))[: len(lines) // 2])
    g = group_lines(lines)
    for u, p in enumerate(g.point_ids):
        rows = lines.point_index == p
        n, w = lines.n[rows], lines.weights[rows]
        P = (w[:, None, None] * (np.eye(3) - n[:, :, None] * n[:, None, :])).sum(axis=0)
        np.testing.assert_allclose(g.Pbar[u], P, atol=1e-12)
        np.testing.assert_allclose(
            g.cbar[u], (w[:, None] * np.cross(n, lines.m[rows])).sum(axis=0), atol=1e-12
        )
    # a constraint about a point the model does not have is named, not read out of bounds
    bad = type(lines)(
        lines.points, np.r_[lines.point_index[:-1], len(pts)], lines.n, lines.m,
        lines.weights, lines.camera,
    )  # fmt: skip
    with pytest.raises(
        CorrespondenceError, match=rf"constraint {len(lines) - 1} is about model point {len(pts)}"
    ):
        group_lines(bad)


def test_rigid_points_follow_transform_rest_points(human, rng):
    sk = human.skeleton
    pose = random_pose(sk, rng)
    kin = forward_kinematics(sk, pose)
    segs = rng.integers(0, sk.n_joints, 20)
    X = rng.normal(size=(20, 3))
    np.testing.assert_allclose(
        ModelPoints.rigid(X, segs).positions(kin), transform_rest_points(kin, X, segs), atol=1e-15
    )


def test_joint_limits_keep_every_iterate_inside(human, rng):
    """With joint limits, hinge angles never leave the model's limits, and a target beyond a
    limit is met at the limit; ball joints stay unlimited."""
    from twistcap.solve.solver import clamp_to_limits

    sk = human.skeleton
    j = sk.index("LeftForeArm")
    lo, hi = sk.limits[sk.dof_offsets[j]]
    assert np.isfinite(lo) and np.isfinite(hi)
    target = Pose.identity(sk)
    ang = target.angles.copy()
    ang[j, 0] = lo - 0.3  # hyperextended beyond the limit
    target = target.replace(angles=ang)
    v = np.flatnonzero(
        np.isin(human.mesh.dominant_segment, [sk.index("LeftForeArm"), sk.index("LeftHand")])
    )
    pts = ModelPoints.from_mesh(human.mesh, v)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    start = Pose.identity(sk)
    for step in ("gauss-newton", "levenberg-marquardt"):
        opts = SolverOptions(step=step, joint_limits=True, record_poses=True)
        res = solve_pose(sk, start, lines, opts)
        for p in res.poses:
            assert np.array_equal(clamp_to_limits(sk, p).angles, p.angles)
    # the damped step walks down to the bound and stops there, at the constrained minimum
    assert res.converged
    assert res.pose.angles[j, 0] == pytest.approx(lo)
    free = solve_pose(sk, start, lines, SolverOptions(step="gauss-newton"))
    wrapped = np.angle(np.exp(1j * (free.pose.angles[j, 0] - (lo - 0.3))))
    assert abs(wrapped) < 1e-6  # unlimited, it reaches the target (possibly a turn away)
    # clamping leaves in-range angles alone
    inside = Pose.identity(sk)
    assert np.array_equal(clamp_to_limits(sk, inside).angles, inside.angles)


def test_lines_through_points_pass_through_them_and_name_bad_input(human):
    pts = ModelPoints.from_mesh(human.mesh)
    targets = human.vertices(human.rest_pose())
    lines = lines_through_points(RIG, pts, targets)
    assert len(lines) == len(RIG) * len(pts)  # every camera sees every point of the studio
    X = targets[lines.point_index]
    assert lie.point_line_distance(X, lines.n, lines.m).max() < 1e-9
    # each ray leaves its own camera's centre
    for c, cam in enumerate(RIG):
        sel = lines.camera == c
        d = lie.point_line_distance(np.broadcast_to(cam.centre_world, X[sel].shape), lines.n[sel],
                                    lines.m[sel])  # fmt: skip
        assert d.max() < 1e-12
    bad = targets.copy()
    bad[7, 1] = np.nan
    with pytest.raises(CorrespondenceError, match="point 7 is NaN"):
        lines_through_points(RIG, pts, bad)
    with pytest.raises(CorrespondenceError, match="weights must be"):
        lines_through_points(RIG, pts, targets, weights=np.ones(3))
    w = np.ones(len(pts))
    w[0] = -1.0
    with pytest.raises(CorrespondenceError, match="finite and >= 0"):
        lines_through_points(RIG, pts, targets, weights=w)


def _with_random_tangents(lines, rng, fraction=0.7):
    """``lines`` with a random unit tangent perpendicular to ``n`` on ``fraction`` of them."""
    t = np.cross(lines.n, rng.normal(size=lines.n.shape))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    t[rng.random(len(lines)) > fraction] = 0.0
    return type(lines)(lines.points, lines.point_index, lines.n, lines.m, lines.weights,
                       lines.camera, t)  # fmt: skip


def test_tangent_planes_normal_equations_equal_the_explicit_system_and_plane_distances(human, rng):
    """A constraint with a tangent t asks for the point on the plane of its line and t: the
    distances are point-to-plane distances (closed form: |b . (X - c)| with b = n x t and c on
    the line), and the moments give the explicit system's A^T A and A^T b."""
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh, rng.choice(human.mesh.n_vertices, 400, replace=False))
    target, start = random_pose(sk, rng), random_pose(sk, rng)
    lines = lines_through_points(RIG, pts, pts.positions(forward_kinematics(sk, target)))
    lines = _with_random_tangents(lines, rng)
    kin = forward_kinematics(sk, start)
    ne = normal_equations(sk, kin, lines)
    A, b = dense_system(sk, kin, lines)
    np.testing.assert_allclose(ne.AtA, A.T @ A, atol=1e-12 * np.abs(A.T @ A).max())
    np.testing.assert_allclose(ne.Atb, A.T @ b, atol=1e-12 * np.abs(A.T @ b).max())
    X = pts.positions(kin)[lines.point_index]
    c = np.cross(lines.n, lines.m)  # the line's point nearest the origin
    has = np.linalg.norm(lines.tangent, axis=1) > 0
    normal = np.cross(lines.n, lines.tangent)
    plane = np.abs(np.einsum("ij,ij->i", normal, X - c))
    line = lie.point_line_distance(X, lines.n, lines.m)
    np.testing.assert_allclose(ne.distances[has], plane[has], atol=1e-14)
    np.testing.assert_allclose(ne.distances[~has], line[~has], atol=1e-14)
    # each constrained row block has rank one, and b is the residual's part off the tangent
    i = int(np.flatnonzero(has)[0])
    assert np.linalg.matrix_rank(A[3 * i : 3 * i + 3], tol=1e-10) == 1


def test_tangent_planes_recover_a_pose_that_sits_on_every_plane(human, rng):
    """Every ray through a target vertex, moved 5 cm along its random tangent: the target lies
    on every plane but on no line. With the tangents the solver recovers it from a start 0.3 rad
    off per joint; the same lines without their tangents do not."""
    sk = human.skeleton
    pts = ModelPoints.from_mesh(human.mesh)
    target = _targets(sk, rng, 1, max_angle=0.8)[0]
    lines = _with_random_tangents(
        lines_through_points(RIG, pts, human.vertices(target)), rng, fraction=1.0
    )
    anchor = human.vertices(target)[lines.point_index] + 0.05 * lines.tangent
    slid = type(lines)(lines.points, lines.point_index, lines.n, np.cross(anchor, lines.n),
                       lines.weights, lines.camera, lines.tangent)  # fmt: skip
    start = perturbed(sk, target, rng, 0.3)
    opts = SolverOptions(step="gauss-newton", max_iterations=50)
    res = solve_pose(sk, start, slid, opts)
    rot, trans = pose_errors(sk, res.pose, target)
    assert res.converged
    assert rot < 1e-6 and trans < 1e-6, (rot, trans, res.iterations)
    as_rays = type(lines)(slid.points, slid.point_index, slid.n, slid.m, slid.weights, slid.camera)
    rot, trans = pose_errors(sk, solve_pose(sk, start, as_rays, opts).pose, target)
    assert rot > 1e-3 or trans > 1e-3


def test_lines_from_pixels_turn_image_tangents_into_world_tangents(human, rng):
    """The world tangent of a pixel's line projects back along the image tangent, is unit and
    perpendicular to the ray; zero image tangents give zero rows; bad tangents are named."""
    pts = ModelPoints.joint_centres(human.skeleton)
    M = 6
    cam_idx = np.arange(M) % len(RIG)
    px = rng.uniform(200, 800, (M, 2))
    ang = rng.uniform(0, 2 * np.pi, M)
    tpx = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    tpx[2] = 0.0
    lines = lines_from_pixels(RIG, pts, np.arange(M), cam_idx, px, tangents_px=tpx)
    t = lines.tangent
    np.testing.assert_allclose(np.linalg.norm(t[[0, 1, 3, 4, 5]], axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(t[2], 0.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, lines.n), 0.0, atol=1e-12)
    for i in (0, 1, 3, 4, 5):
        cam = RIG[int(cam_idx[i])]
        P = cam.centre_world + 3.0 * lines.n[i]  # on the ray
        moved, _ = cam.project((P + 1e-4 * t[i])[None])
        d = moved[0] - px[i]
        np.testing.assert_allclose(d / np.linalg.norm(d), tpx[i], atol=1e-5)
    with pytest.raises(CorrespondenceError, match="tangents_px"):
        lines_from_pixels(RIG, pts, np.arange(M), cam_idx, px, tangents_px=tpx[:3])
    bad = tpx.copy()
    bad[4, 1] = np.nan
    with pytest.raises(CorrespondenceError, match="tangents_px: correspondence 4"):
        lines_from_pixels(RIG, pts, np.arange(M), cam_idx, px, tangents_px=bad)
    with pytest.raises(CorrespondenceError, match="perpendicular"):
        type(lines)(lines.points, lines.point_index, lines.n, lines.m, lines.weights,
                    lines.camera, lines.n.copy())  # fmt: skip
    nan = t.copy()
    nan[3, 0] = np.nan
    with pytest.raises(CorrespondenceError, match="tangent: constraint 3 is not finite"):
        type(lines)(lines.points, lines.point_index, lines.n, lines.m, lines.weights,
                    lines.camera, nan)  # fmt: skip
    # through a lens with strong distortion the world tangent still leads along the image one
    c0 = RIG[0]
    bent = type(c0)(c0.name, c0.K, np.array([-0.35, 0.12, 0.001, -0.001, 0.0]), c0.R_cam_world,
                    c0.t_cam_world, c0.width, c0.height)  # fmt: skip
    lines = lines_from_pixels(
        type(RIG)((bent,)), pts, np.arange(M), np.zeros(M, np.int64), px, tangents_px=tpx
    )
    for i in (0, 1, 3, 4, 5):
        P = bent.centre_world + 3.0 * lines.n[i]
        moved, _ = bent.project((P + 1e-5 * lines.tangent[i])[None])
        d = moved[0] - px[i]
        np.testing.assert_allclose(d / np.linalg.norm(d), tpx[i], atol=1e-4)
