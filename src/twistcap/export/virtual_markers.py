"""Virtual markers on the tracked body: joint centres and skin points, named as the markers of
an OpenSim marker set, for OpenSim's scaling and inverse kinematics.

Every marker is a point of the body model that moves rigidly with one segment (a joint centre,
or a skin vertex's rest position on the segment that carries it most), so its trajectory is
exact for the tracked motion and rigid on its segment, as a marker on a bone model is. The
default names are those of Pose2Sim's BlazePose marker set (``data/opensim/``); a marker set
that names a marker not defined here is refused, with the list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.solve import ModelPoints

Array = NDArray[np.float64]

_BACK, _FRONT, _DOWN = np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 0.0]), np.array([0, 0, -1.0])

# marker (without its side) -> ("joint", joint) or ("vertex", segment, direction)
_SIDED = {
    "Shoulder": ("joint", "Arm"),
    "Elbow": ("joint", "ForeArm"),
    "Wrist": ("joint", "Hand"),
    "Hip": ("joint", "UpLeg"),
    "Knee": ("joint", "Leg"),
    "Ankle": ("joint", "Foot"),
    "BigToe": ("vertex", "Foot", _FRONT),
    "Heel": ("vertex", "Foot", _BACK + _DOWN),
    "Thumb": ("vertex", "Hand", _FRONT + _DOWN),
    "Index": ("vertex", "Hand", _DOWN),
    "Pinky": ("vertex", "Hand", _BACK + _DOWN),
}
EYE_BAND_M = (0.02, 0.045)  # an eye's distance from the midline


class MarkerError(ValueError):
    """A marker set names markers the body does not have."""


@dataclass(frozen=True)
class VirtualMarkers:
    """``names`` ``(M,)`` and their model points."""

    names: tuple[str, ...]
    points: ModelPoints

    def positions(self, model: BodyModel, poses: list[Pose]) -> Array:
        """``(N, M, 3)`` world positions (metres) at ``poses``."""
        return np.array([self.points.positions(model.kinematics(p)) for p in poses])


def _extreme_vertex(model: BodyModel, segment: str, direction: Array) -> int:
    """The rest vertex carried mostly by ``segment`` that lies furthest along ``direction``."""
    j = model.skeleton.index(segment)
    V = model.mesh.vertices_rest
    idx = np.flatnonzero(model.mesh.weights[:, j] > 0.5)
    if idx.size == 0:
        raise MarkerError(f"segment {segment!r} carries no skin to put a marker on")
    return int(idx[np.argmax(V[idx] @ direction)])


def _eye(model: BodyModel, side: str) -> int:
    """The front-most head vertex at an eye's distance from the midline, on ``side``."""
    j = model.skeleton.index("Neck")
    V = model.mesh.vertices_rest
    x = V[:, 0] if side == "L" else -V[:, 0]
    nose = V[_extreme_vertex(model, "Neck", _FRONT)]
    keep = (model.mesh.weights[:, j] > 0.5) & (x >= EYE_BAND_M[0]) & (x <= EYE_BAND_M[1])
    keep &= V[:, 2] > nose[2] + 0.015
    idx = np.flatnonzero(keep)
    if idx.size == 0:
        raise MarkerError("the head carries no skin where the eyes are")
    return int(idx[np.argmax(V[idx] @ _FRONT)])


def _definition(model: BodyModel, name: str) -> tuple[str, int] | None:
    """``("joint", index)`` or ``("vertex", index)`` for marker ``name``, or ``None``."""
    sk = model.skeleton
    if name == "Nose":
        return "vertex", _extreme_vertex(model, "Neck", _FRONT)
    if name in ("LEye", "REye"):
        return "vertex", _eye(model, name[0])
    side = {"L": "Left", "R": "Right"}.get(name[:1])
    what = _SIDED.get(name[1:])
    if side is None or what is None or f"{side}{what[1]}" not in sk.names:
        return None
    if what[0] == "joint":
        return "joint", sk.index(f"{side}{what[1]}")
    return "vertex", _extreme_vertex(model, f"{side}{what[1]}", what[2])


def known_markers() -> list[str]:
    """The names a marker set may use (on a body with the default human's joints)."""
    return sorted(["Nose", "LEye", "REye"] + [s + k for k in _SIDED for s in "LR"])


def check_names(names: list[str]) -> None:
    """:class:`MarkerError` listing the ``names`` that are no virtual marker's."""
    missing = [n for n in names if n not in known_markers()]
    if missing:
        raise MarkerError(f"the body has no markers {missing}; it has {known_markers()}")


def virtual_markers(model: BodyModel, names: list[str]) -> VirtualMarkers:
    """The model points of the markers ``names``; :class:`MarkerError` lists those it cannot
    make."""
    defs = {n: _definition(model, n) for n in names}
    missing = [n for n, d in defs.items() if d is None]
    if missing:
        raise MarkerError(f"the body has no markers {missing}; it has {known_markers()}")
    rest, segs = [], []
    for n in names:
        kind, i = defs[n]  # type: ignore[misc]
        if kind == "joint":
            rest.append(model.skeleton.centres_rest[i])
            segs.append(i)
        else:
            rest.append(model.mesh.vertices_rest[i])
            segs.append(int(np.argmax(model.mesh.weights[i])))
    points = ModelPoints(np.array(rest), np.array(segs)[:, None], np.ones((len(names), 1)))
    return VirtualMarkers(tuple(names), points)
