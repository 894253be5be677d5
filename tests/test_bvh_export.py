"""BVH export: round trip through our reader against forward kinematics, rest pose, orientation,
frame-by-frame writing and input errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twistcap import lie
from twistcap.body import JointKind, Pose
from twistcap.export.bvh import BvhWriter, bvh_frames, bvh_text, end_site_points, write_bvh
from twistcap.synth.bvh import load_bvh, parse_bvh

# The axis change written out independently of the module: ours (x, y, z) -> BVH (x, z, -y).
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def to_zup(p: np.ndarray) -> np.ndarray:
    """BVH (a, b, c) -> ours (a, -c, b), for ``(..., 3)`` arrays."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def random_poses(model, rng: np.random.Generator, n: int) -> list[Pose]:
    sk = model.skeleton
    J = sk.n_joints
    poses = []
    for _ in range(n):
        axis = rng.normal(size=(J, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        rot = lie.so3_exp(axis * rng.uniform(0.0, np.radians(120.0), size=(J, 1)))
        rot[sk.kinds != JointKind.BALL] = np.eye(3)
        ang = rng.uniform(-1.5, 1.5, size=(J, 2))
        ang[(sk.kinds != JointKind.SADDLE) & (sk.kinds != JointKind.REVOLUTE)] = 0.0
        ang[sk.kinds == JointKind.REVOLUTE, 1] = 0.0
        root = np.eye(4)
        root[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        root[:3, 3] = rng.uniform(-2.0, 2.0, size=3)
        poses.append(Pose(root, rot, ang))
    return poses


@pytest.mark.parametrize("scale", [1.0, 100.0])
def test_round_trip_matches_forward_kinematics(human, rng, scale):
    poses = random_poses(human, rng, 12)
    motion = parse_bvh(bvh_text(human, poses, fps=30.0, scale=scale))
    sk = human.skeleton
    assert motion.n_frames == 12
    assert motion.frame_time == pytest.approx(1.0 / 30.0, rel=1e-10)
    assert set(motion.names) == set(sk.names)
    cols = [motion.index(n) for n in sk.names]  # file order -> skeleton order
    for j, name in enumerate(sk.names):
        p = sk.parents[j]
        want = None if p < 0 else sk.names[p]
        got = motion.parents[motion.index(name)]
        assert (None if got < 0 else motion.names[got]) == want

    G_bvh = motion.world_transforms(scale=1.0 / scale)[:, cols]  # (N, J, 4, 4)
    for k, pose in enumerate(poses):
        kin = human.kinematics(pose)
        np.testing.assert_allclose(to_zup(G_bvh[k, :, :3, 3]), kin.centres_world, atol=1e-6)
        want_R = C @ kin.G_world_segment[:, :3, :3] @ C.T
        np.testing.assert_allclose(G_bvh[k, :, :3, :3], want_R, atol=1e-6)


def test_rest_pose_and_zero_channels(human):
    sk = human.skeleton
    q = sk.centres_rest
    motion = parse_bvh(bvh_text(human, [human.rest_pose()], fps=25.0))
    cols = [motion.index(n) for n in sk.names]
    # The rest pose is written as zero rotations and the root at its rest centre ...
    np.testing.assert_allclose(motion.frames[0, 3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(motion.frames[0, :3], [q[0, 0], q[0, 2], -q[0, 1]], atol=1e-8)
    np.testing.assert_allclose(to_zup(motion.world_positions()[0, cols]), q, atol=1e-8)
    # ... so all-zero channels are the model's rest pose, moved so the root is at the origin.
    zero = parse_bvh(bvh_text(human, [human.rest_pose()], fps=25.0))
    zero.frames[:] = 0.0
    np.testing.assert_allclose(to_zup(zero.world_positions()[0, cols]), q - q[0], atol=1e-8)


def test_orientation_y_up_left_at_plus_x(human):
    motion = parse_bvh(bvh_text(human, [human.rest_pose()], fps=25.0))
    P = motion.world_positions()[0]
    hips, neck = P[motion.index("Hips")], P[motion.index("Neck")]
    left, right = P[motion.index("LeftArm")], P[motion.index("RightArm")]
    assert neck[1] - hips[1] > 0.4  # the head is above the hips, along +y
    assert abs(neck[2] - hips[2]) < 0.1 and abs(neck[0] - hips[0]) < 1e-9
    assert left[0] > 0.1 and right[0] < -0.1  # the person's left is at +x
    # Facing +z: the toes (left foot end site) are in front of the ankle.
    assert motion.end_sites[motion.index("LeftFoot")][2] > 0.1


def test_end_sites_are_on_the_leaf_segments(human):
    sk = human.skeleton
    ends = end_site_points(human)
    leaves = {j for j in range(sk.n_joints) if j not in set(sk.parents.tolist())}
    assert set(ends) == leaves
    V = human.mesh.vertices_rest
    assert ends[sk.index("Neck")][2] == pytest.approx(V[:, 2].max(), abs=0.03)  # top of the head
    assert ends[sk.index("LeftFoot")][2] < 0.03  # the toe tip, near the floor
    hand = sk.index("LeftHand")
    assert ends[hand][0] > sk.centres_rest[hand][0]  # fingertips beyond the wrist


def test_flat_vectors_and_writer_match_bvh_text(human, rng, tmp_path):
    poses = random_poses(human, rng, 5)
    want = parse_bvh(bvh_text(human, poses, fps=50.0, scale=100.0))
    flat = np.stack([p.to_vector(human.skeleton) for p in poses])
    np.testing.assert_allclose(bvh_frames(human, flat, 100.0), want.frames, atol=1e-5)

    write_bvh(tmp_path / "all.bvh", human, poses, fps=50.0, scale=100.0)
    np.testing.assert_array_equal(load_bvh(tmp_path / "all.bvh").frames, want.frames)

    path = tmp_path / "stream.bvh"
    with BvhWriter(path, human, fps=50.0, scale=100.0) as w:
        assert load_bvh(path).n_frames == 0
        w.append(poses[0])
        assert load_bvh(path).n_frames == 1  # complete after every call
        w.extend(poses[1:])
    got = load_bvh(path)
    assert got.frame_time == want.frame_time
    np.testing.assert_allclose(got.frames, want.frames, atol=2e-6)


def test_a_motion_made_in_blocks_is_the_motion_made_at_once(human, rng, tmp_path, monkeypatch):
    import twistcap.export.bvh as bvh

    poses = random_poses(human, rng, 7)
    whole = bvh_text(human, poses, fps=50.0, scale=100.0)  # one block
    monkeypatch.setattr(bvh, "BLOCK_FRAMES", 3)  # blocks of 3, 3 and 1 frames
    assert bvh_text(human, poses, fps=50.0, scale=100.0) == whole
    write_bvh(tmp_path / "blocks.bvh", human, poses, fps=50.0, scale=100.0)
    assert (tmp_path / "blocks.bvh").read_text() == whole


def test_angles_are_unwrapped_across_frames(human):
    poses = []
    for k in range(10):  # the root turns 40 degrees a frame about the vertical
        root = np.eye(4)
        root[:3, :3] = Rotation.from_euler("z", 40.0 * k, degrees=True).as_matrix()
        poses.append(human.rest_pose().replace(root=root))
    rows = bvh_frames(human, poses)
    np.testing.assert_allclose(rows[:, 5], 40.0 * np.arange(10), atol=1e-9)  # Yrotation
    np.testing.assert_allclose(rows[:, 3:5], 0.0, atol=1e-9)
    path_rows = bvh_frames(human, poses[5:], previous=bvh_frames(human, poses[:5])[-1])
    np.testing.assert_allclose(path_rows, rows[5:], atol=1e-9)


def test_bad_input_messages(human):
    rest = human.rest_pose()
    with pytest.raises(ValueError, match="the pose list is empty"):
        bvh_text(human, [], fps=30.0)
    short = Pose(np.eye(4), np.tile(np.eye(3), (15, 1, 1)), np.zeros((15, 2)))
    with pytest.raises(ValueError, match=r"pose 1 has 15 joints but model .* has 16"):
        bvh_text(human, [rest, short], fps=30.0)
    with pytest.raises(ValueError, match=r"shape \(N, 39\), got an array of shape \(2, 38\)"):
        bvh_text(human, np.zeros((2, 38)), fps=30.0)
    for fps in (0.0, -24.0, float("nan")):
        with pytest.raises(ValueError, match="fps must be a positive finite number"):
            bvh_text(human, [rest], fps=fps)
    with pytest.raises(ValueError, match="scale must be a positive finite number"):
        bvh_text(human, [rest], fps=30.0, scale=0.0)
