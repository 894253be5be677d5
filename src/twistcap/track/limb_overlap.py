"""Limbs inside each other: a fit no body can take, and so a lost limb that the silhouettes
cannot show. Where the forearms cross in front of the body, ICP can put one arm's forearm into
the other's: the body then explains every silhouette pixel and holds its own pixels inside
them, and the image checks of :mod:`twistcap.track.limb_check` see nothing wrong.

Each limb's bones run from a joint to its child (upper arm, forearm; thigh, shank), each with
the radius of its flesh: the median distance of the segment's vertices from the bone's line,
on the posed mesh. Two limbs overlap when a bone of one comes nearer a bone of the other than
the larger of their radii: then one bone's axis lies inside the other's flesh. Limbs that
touch (arms crossed, knees together) keep their axes the sum of the radii apart.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.track.limbs import Limb

Array = NDArray[np.float64]

MIN_BONE_M = 0.01  # joints nearer than this (a revolute chain's stacked joints) make no bone


def segment_distance(p0: Array, p1: Array, q0: Array, q1: Array) -> float:
    """The least distance between the segments ``p0``-``p1`` and ``q0``-``q1`` (points (3,)),
    the closed form of the closest points with both parameters clamped to [0, 1]."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    eps = 1e-12
    if a <= eps and e <= eps:
        return float(np.linalg.norm(r))
    if a <= eps:
        s, t = 0.0, float(np.clip(f / e, 0.0, 1.0))
    else:
        c = float(d1 @ r)
        if e <= eps:
            s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
            elif t > 1.0:
                s, t = float(np.clip((b - c) / a, 0.0, 1.0)), 1.0
    return float(np.linalg.norm(p0 + s * d1 - (q0 + t * d2)))


def limb_bones(model: BodyModel, limb: Limb) -> list[tuple[int, int]]:
    """``(joint, child)`` pairs of ``limb`` whose joint carries vertices (the bone's flesh)."""
    parents = model.skeleton.parents
    owned = np.bincount(model.mesh.dominant_segment, minlength=len(parents))
    return [(int(parents[c]), int(c)) for c in np.flatnonzero(limb.segments)
            if parents[c] >= 0 and limb.segments[parents[c]] and owned[parents[c]]]  # fmt: skip


def _radius(centres_world: Array, verts_world: Array, seg: NDArray[np.int64],
            bone: tuple[int, int]) -> float:  # fmt: skip
    """The median distance of bone ``bone``'s joint's vertices from the bone's line."""
    a, b = centres_world[bone[0]], centres_world[bone[1]]
    axis = (b - a) / np.linalg.norm(b - a)
    rel = verts_world[seg == bone[0]] - a
    return float(np.median(np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)))


def overlapping_limbs(model: BodyModel, limbs: Sequence[Limb], centres_world: Array,
                      verts_world: Array) -> tuple[str, ...]:  # fmt: skip
    """The limbs of ``limbs`` that lie inside another one (see the module docstring), on the
    posed joint centres ``(J, 3)`` and vertices ``(V, 3)``."""
    seg = model.mesh.dominant_segment
    bones = []  # per limb: (start, end, radius) of each bone
    for limb in limbs:
        own = []
        for j, c in limb_bones(model, limb):
            if np.linalg.norm(centres_world[c] - centres_world[j]) > MIN_BONE_M:
                own.append((centres_world[j], centres_world[c],
                            _radius(centres_world, verts_world, seg, (j, c))))  # fmt: skip
        bones.append(own)
    inside = np.zeros(len(limbs), dtype=bool)
    for i in range(len(limbs)):
        for k in range(i + 1, len(limbs)):
            if any(segment_distance(a0, a1, b0, b1) < max(ra, rb)
                   for a0, a1, ra in bones[i] for b0, b1, rb in bones[k]):  # fmt: skip
                inside[i] = inside[k] = True
    return tuple(limb.name for limb, x in zip(limbs, inside, strict=True) if x)
