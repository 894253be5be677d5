"""Limbs inside each other: the segments' least distance against a numerical minimisation, and
the check on the default human with one arm moved rigidly onto the other: inside when its
forearm's axis lies within the other's flesh, not when the two forearms only touch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from twistcap.body.poses import walk_pose
from twistcap.body.skinning import skin_vertices
from twistcap.track.limb_overlap import _radius, limb_bones, overlapping_limbs, segment_distance
from twistcap.track.limbs import limbs_of


def _least_distance(p0, p1, q0, q1) -> float:
    """The least distance by bounded minimisation from a grid of starts."""
    f = lambda x: np.linalg.norm(p0 + x[0] * (p1 - p0) - q0 - x[1] * (q1 - q0))  # noqa: E731
    starts = [(s, t) for s in (0.0, 0.5, 1.0) for t in (0.0, 0.5, 1.0)]
    return min(minimize(f, x0, bounds=[(0, 1), (0, 1)], method="L-BFGS-B").fun for x0 in starts)


def test_segment_distance_against_a_minimisation():
    rng = np.random.default_rng(3)
    cases = [rng.normal(size=(4, 3)) for _ in range(40)]
    p0, p1 = np.zeros(3), np.array([1.0, 0, 0])
    cases += [
        np.array([p0, p1, [0.2, 1, 0], [0.8, 1, 0]]),  # parallel, overlapping: 1
        np.array([p0, p1, [2, 1, 0], [3, 1, 0]]),  # parallel, apart: end to end
        np.array([p0, p0, [0.5, -1, 2], [0.5, 1, 2]]),  # a point and a segment
        np.array([p0, p0, [0, 3, 4], [0, 3, 4]]),  # two points: 5
        np.array([p0, p1, [0.5, -1, 0], [0.5, 1, 0]]),  # crossing: 0
    ]
    for p in cases:
        assert segment_distance(*p) == pytest.approx(_least_distance(*p), abs=1e-6)
    assert segment_distance(*cases[-2]) == pytest.approx(5.0)


def _right_arm_moved(human, pose, offset_m: float):
    """Joint centres and vertices with the right forearm moved rigidly onto the left one's
    axis, ``offset_m`` from it, perpendicular to both forearms; the radii of both forearms."""
    kin = human.kinematics(pose)
    centres, verts = kin.centres_world.copy(), skin_vertices(kin, human.mesh)
    sk, seg = human.skeleton, human.mesh.dominant_segment
    le, lw = centres[sk.index("LeftForeArm")], centres[sk.index("LeftHand")]
    re, rw = centres[sk.index("RightForeArm")], centres[sk.index("RightHand")]
    side = np.cross(lw - le, rw - re)
    move = (le + lw) / 2 - (re + rw) / 2 + offset_m * side / np.linalg.norm(side)
    right = limbs_of(human, ["RightArm"])[0].segments
    centres[right] += move
    verts[right[seg]] += move
    radii = [_radius(centres, verts, seg, b) for b in
             (limb_bones(human, limbs_of(human, [n])[0])[1] for n in ("LeftArm", "RightArm"))]  # fmt: skip
    return centres, verts, radii


def test_a_forearm_inside_the_other_and_forearms_that_touch(human):
    limbs = limbs_of(human)
    pose = walk_pose(human)
    kin = human.kinematics(pose)
    assert overlapping_limbs(human, limbs, kin.centres_world, skin_vertices(kin, human.mesh)) == ()
    _, _, (r_left, r_right) = _right_arm_moved(human, pose, 0.0)
    inside = 0.9 * max(r_left, r_right)
    centres, verts, _ = _right_arm_moved(human, pose, inside)
    assert overlapping_limbs(human, limbs, centres, verts) == ("LeftArm", "RightArm")
    touching = r_left + r_right
    centres, verts, _ = _right_arm_moved(human, pose, touching)
    assert overlapping_limbs(human, limbs, centres, verts) == ()
