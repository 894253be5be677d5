"""BVH import: hierarchy, channel orders, frame time, forward kinematics against scipy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twistcap.synth.bvh import BvhError, load_bvh, parse_bvh

CMU = Path(__file__).parent / "data" / "cmu_131_01_first40.bvh"

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 3 -2 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -8 0
    }
  }
}
MOTION
Frames: 2
Frame Time: .0083333
1 2 3 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 90 0 30 0 0
"""


def reference_positions(motion, frame):
    """Independent FK: scipy intrinsic Euler angles in each joint's channel order."""
    cols = motion.channel_offsets()
    G = []
    for j, chans in enumerate(motion.channels):
        vals = motion.frames[frame, cols[j] : cols[j] + len(chans)]
        rot = [(c[0], v) for c, v in zip(chans, vals, strict=True) if c.endswith("rotation")]
        pos = np.zeros(3)
        for c, v in zip(chans, vals, strict=True):
            if c.endswith("position"):
                pos["XYZ".index(c[0])] += v
        R = Rotation.from_euler(
            "".join(a for a, _ in rot), [v for _, v in rot], degrees=True
        ).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = motion.offsets[j] + pos
        p = motion.parents[j]
        G.append(T if p < 0 else G[p] @ T)
    return np.array([g[:3, 3] for g in G])


def test_small_file_hierarchy_and_fk():
    m = parse_bvh(SMALL)
    assert m.names == ("Hips", "Spine", "Leg")
    assert m.parents.tolist() == [-1, 0, 0]
    assert m.frame_time == pytest.approx(0.0083333)
    assert m.channels[0] == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Xrotation",
        "Yrotation",
    )
    np.testing.assert_array_equal(m.end_sites[1], [0, 5, 0])
    P = m.world_positions()
    np.testing.assert_allclose(P[0], [[1, 2, 3], [1, 12, 3], [4, 0, 3]], atol=1e-12)
    # frame 1: the root turned 90 degrees about z: the spine's offset (0, 10, 0) -> (-10, 0, 0)
    np.testing.assert_allclose(P[1, 1], [1 - 10, 2, 3], atol=1e-12)
    np.testing.assert_allclose(P[1], reference_positions(m, 1), atol=1e-12)


def test_cmu_clip_against_scipy():
    m = load_bvh(CMU)
    assert len(m.names) == 31
    assert m.names[0] == "Hips" and "LeftShoulder" in m.names and "LeftCollar" in m.names
    assert m.n_frames == 40
    assert m.frame_time == pytest.approx(1 / 120, rel=1e-4)
    # two orders occur in this file (Z Y X and, for some joints, Z X Y): both must be honoured
    assert set(m.channels[1:]) == {
        ("Zrotation", "Yrotation", "Xrotation"),
        ("Zrotation", "Xrotation", "Yrotation"),
    }
    assert len(m.end_sites) == 7
    P = m.world_positions()
    for f in (0, 17, 39):
        np.testing.assert_allclose(P[f], reference_positions(m, f), atol=1e-9)
    # y is up in these files: head above hips above toes in every frame
    head, hips, toe = m.index("Head"), m.index("Hips"), m.index("LeftToe")
    assert np.all(P[:, head, 1] > P[:, hips, 1]) and np.all(P[:, hips, 1] > P[:, toe, 1])
    # scale multiplies every translation
    np.testing.assert_allclose(m.world_positions(scale=0.056), 0.056 * P, atol=1e-12)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("ROOT Hips\n{\n}\nMOTION\n", r"line 1: expected 'HIERARCHY'"),
        (
            SMALL.replace(
                "Zrotation Xrotation Yrotation\n    End", "Zrotation Xrotation Wrotation\n    End"
            ),
            r"line 9: unknown channel\(s\) \['Wrotation'\]",
        ),
        (SMALL.replace("Frames: 2", "Frames: 3"), r"'Frames: 3' but 2 frame lines follow"),
        (
            SMALL.replace("1 2 3 0 0 0 0 0 0 0 0 0", "1 2 3 0 0 0 0 0 0 0 0"),
            r"line 28: frame 0 has 11 values",
        ),
        (SMALL.replace("OFFSET 3 -2 0", "OFFSET 3 x 0"), r"line 17: expected a number, found 'x'"),
        (
            SMALL.replace("Frame Time: .0083333", "Frame Time: -1"),
            r"line 27: expected 'Frame Time: seconds'",
        ),
        (SMALL.replace("MOTION", "MOTON"), r"no 'MOTION' section"),
        (
            SMALL.replace("MOTION", "JOINT Extra\n{\n  OFFSET 0 0 0\n}\nMOTION"),
            r"only one ROOT is supported",
        ),
    ],
)
def test_bad_files_are_reported_with_the_line(text, message):
    with pytest.raises(BvhError, match=message):
        parse_bvh(text, "x.bvh")


def test_missing_file():
    with pytest.raises(BvhError, match="file not found"):
        load_bvh("/nonexistent/clip.bvh")
