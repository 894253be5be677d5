"""People across views and time: each view's detections grouped into people by the
consistency of their triangulations, the groups of successive frames linked into identities,
and the likely subject among them.

* **Across views.** Two detections in two cameras are the same person when the landmarks they
  share (``MIN_SHARED`` at least, both confident), triangulated from those two views, reproject
  within ``SAME_PERSON_PX`` (median) of both, the second detection's sides as they are or
  swapped (all, legs or arms: detectors confuse them). Groups grow from the most consistent
  pair on; two groups merge when they share no camera and every pair across them is
  consistent (complete linkage), so one wrong pair cannot chain two people together. A
  detection consistent with no other view is nobody that can be placed, and is left out.
  A group whose stature comes out under ``MIN_STATURE_M`` or over ``MAX_STATURE_M`` is not a
  person. Two views check only the epipolar geometry: two cameras that each see a different
  person, and no one else, can agree by chance.
* **Across time.** A person's group at the next frame is the one whose body centre (the hips'
  midpoint) is nearest to where it was last placed, within ``LINK_M`` plus ``MAX_SPEED_M_S``
  times the time since; nearest pairs first, one group per person. Someone unseen for more
  than ``MAX_GAP_S`` gets a new identity.
* **The likely subject**: the person seen in the most views through the most frames, and of
  those the nearest to the capture volume's centre (the point nearest to every camera's
  optical axis).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from twistcap.calibration.person import NOSE_TO_STATURE, SOLE_KEYPOINTS
from twistcap.camera import CameraRig
from twistcap.keypoints.sets import MEDIAPIPE_POSE, SWAP_PARTS
from twistcap.keypoints.triangulate import triangulate

Array = NDArray[np.float64]

MIN_CONFIDENCE = 0.5  # a landmark counts in a pair when both views see it this confidently
MIN_SHARED = 6  # landmarks two detections must share to be compared
SAME_PERSON_PX = 40.0  # median two-view reprojection error of one person (triangulate's outliers)
LINK_M = 0.3  # a person's centre moves at most this far between frames...
MAX_SPEED_M_S = 3.0  # ...plus this speed times the time since it was last placed
MAX_GAP_S = 2.0  # a person unseen for longer is someone new when found again
MIN_STATURE_M, MAX_STATURE_M = 0.5, 2.5  # a group of another height is not a person
SEARCH_EVERY = 10  # input frames from one search for people to the next (and the last frame)
_NAMES = MEDIAPIPE_POSE.names
_HIPS = [_NAMES.index("left_hip"), _NAMES.index("right_hip")]
_NOSE = _NAMES.index("nose")
_SOLES = [_NAMES.index(n) for n in SOLE_KEYPOINTS if n in _NAMES]


@dataclass(frozen=True)
class Group:
    """One person at one frame: which detection of which camera, and the landmarks
    triangulated from them (``points (33, 3)``, world metres, NaN where too few views)."""

    members: dict[int, int]
    points: Array

    @property
    def centre(self) -> Array:
        """The hips' midpoint; the mean of the triangulated landmarks when a hip was not
        triangulated; NaN when none was."""
        hips = self.points[_HIPS].mean(axis=0)
        if np.isfinite(hips).all():
            return np.asarray(hips)
        known = self.points[np.isfinite(self.points).all(axis=1)]
        return np.asarray(known.mean(axis=0)) if len(known) else np.full(3, np.nan)

    @property
    def height_m(self) -> float:
        """Stature from the nose's height above the lowest sole landmark (z up), NaN when
        either is missing."""
        soles = self.points[_SOLES, 2]
        if np.isnan(self.points[_NOSE, 2]) or np.all(np.isnan(soles)):
            return float("nan")
        return float((self.points[_NOSE, 2] - np.nanmin(soles)) / NOSE_TO_STATURE)


def pair_px(rig: CameraRig, a: int, kp_a: Array, b: int, kp_b: Array) -> float:
    """Median reprojection error (px) of the landmarks that detections ``kp_a (K, 3)`` of camera
    ``a`` and ``kp_b`` of camera ``b`` share, triangulated from those two views; the smallest
    over ``kp_b`` as it is and with its sides swapped (all, the arms', the legs': detectors
    confuse them in a person seen from behind or the side); inf when they share fewer than
    ``MIN_SHARED``."""
    return min(_two_view_px(rig, a, kp_a, b, v) for v in _sides(kp_b))


def _sides(kp: Array) -> list[Array]:
    """A detection as it is, then with its sides swapped (all, legs, arms)."""
    return [kp, *(kp[MEDIAPIPE_POSE.mirrored_part(part)] for part in SWAP_PARTS)]


def _unswapped(rig: CameraRig, detections: dict[int, Array]) -> Array:
    """``(C, K, 3)`` a group's detections, each with its sides as the group's most confident
    one has them (zero confidence in the cameras not in it)."""
    ref = max(detections, key=lambda c: float(detections[c][:, 2].sum()))
    kp = np.zeros((len(rig), len(_NAMES), 3))
    for c, det in detections.items():
        kp[c] = (
            det
            if c == ref
            else min(_sides(det), key=lambda v: _two_view_px(rig, ref, detections[ref], c, v))
        )
    return kp


def _two_view_px(rig: CameraRig, a: int, kp_a: Array, b: int, kp_b: Array) -> float:
    shared = (kp_a[:, 2] >= MIN_CONFIDENCE) & (kp_b[:, 2] >= MIN_CONFIDENCE)
    if shared.sum() < MIN_SHARED:
        return float("inf")
    kp = np.zeros((len(rig), kp_a.shape[0], 3))
    kp[a, shared], kp[b, shared] = kp_a[shared], kp_b[shared]
    err = triangulate(rig, kp, MIN_CONFIDENCE, outlier_px=None).reprojection_px
    both = err[[a, b]][:, shared]
    return float(np.median(both)) if np.isfinite(both).all() else float("inf")


def associate(rig: CameraRig, detections: list[list[Array]]) -> list[Group]:
    """The people of one frame from ``detections[c]``, camera ``c``'s detections' landmarks
    ``(K, 3)``: each group has two cameras at least."""
    nodes = [(c, i) for c, dets in enumerate(detections) for i in range(len(dets))]
    error: dict[tuple[int, int], float] = {}
    for u, (a, i) in enumerate(nodes):
        for v, (b, j) in enumerate(nodes[u + 1 :], start=u + 1):
            if a != b:
                error[u, v] = error[v, u] = pair_px(rig, a, detections[a][i], b, detections[b][j])
    groups: list[set[int]] = [{u} for u in range(len(nodes))]
    for (u, v), e in sorted(error.items(), key=lambda item: item[1]):
        if u > v or e > SAME_PERSON_PX:
            continue
        gu = next(g for g in groups if u in g)
        gv = next(g for g in groups if v in g)
        cameras_u, cameras_v = {nodes[x][0] for x in gu}, {nodes[x][0] for x in gv}
        if gu is gv or cameras_u & cameras_v:
            continue
        if all(error[x, y] <= SAME_PERSON_PX for x in gu for y in gv):
            groups.remove(gv)
            gu |= gv
    out = []
    for g in groups:
        if len(g) < 2:
            continue
        members = dict(sorted(nodes[x] for x in g))
        kp = _unswapped(rig, {c: detections[c][i] for c, i in members.items()})
        group = Group(members, triangulate(rig, kp, MIN_CONFIDENCE).points)
        if not MIN_STATURE_M <= group.height_m <= MAX_STATURE_M and np.isfinite(group.height_m):
            continue
        out.append(group)
    return out


@dataclass
class Person:
    """One identity over the frames: its groups by frame."""

    id: int
    groups: dict[int, Group] = field(default_factory=dict)

    @property
    def view_frames(self) -> int:
        """Views summed over the frames it was found in."""
        return sum(len(g.members) for g in self.groups.values())

    def last_placed(self) -> tuple[int, Array] | None:
        """The last frame the person's centre was triangulated in, and the centre there."""
        for frame in sorted(self.groups, reverse=True):
            if np.isfinite(self.groups[frame].centre).all():
                return frame, self.groups[frame].centre
        return None

    def floor_distance_m(self, point: Array) -> float:
        """The distance on the floor (x, y) from the mean centre to ``point``; inf when the
        person was never placed."""
        c = np.array([g.centre for g in self.groups.values()])
        c = c[np.isfinite(c).all(axis=1)]
        return float(np.linalg.norm(c.mean(axis=0)[:2] - point[:2])) if len(c) else float("inf")


def link(people: list[Person], frame: int, groups: list[Group], fps: float) -> list[int]:
    """Add one frame's ``groups`` to ``people`` (new people for those linked to nobody) and
    return the person id of each group."""
    pairs = []
    for p, person in enumerate(people):
        last = person.last_placed()
        if last is None or (frame - last[0]) / fps > MAX_GAP_S:
            continue
        reach = LINK_M + MAX_SPEED_M_S * (frame - last[0]) / fps
        for g, group in enumerate(groups):
            d = float(np.linalg.norm(group.centre - last[1]))
            if d <= reach:  # a group without a centre links to nobody
                pairs.append((d, p, g))
    ids = [-1] * len(groups)
    taken: set[int] = set()
    for _, p, g in sorted(pairs):
        if ids[g] < 0 and p not in taken:
            ids[g] = people[p].id
            taken.add(p)
            people[p].groups[frame] = groups[g]
    for g, group in enumerate(groups):
        if ids[g] < 0:
            people.append(Person(len(people) + 1, {frame: group}))
            ids[g] = people[-1].id
    return ids


def default_subject(people: list[Person], centre: Array) -> int:
    """The id of the person in the most views through the most frames, nearest ``centre`` on
    the floor among equals."""
    if not people:
        raise ValueError("nobody was found in two views at once")
    return min(people, key=lambda p: (-p.view_frames, p.floor_distance_m(centre))).id


def first_placed(person: Person) -> tuple[int, Array] | None:
    """The first frame the person's centre was triangulated in, and the centre there."""
    for frame in sorted(person.groups):
        if np.isfinite(person.groups[frame].centre).all():
            return frame, person.groups[frame].centre
    return None


def choose_subject(
    people: list[Person], rule: str | int | tuple[float, float], centre: Array,
    mask_px: dict[int, float],
) -> int:  # fmt: skip
    """The subject's id by ``rule``: ``"likely"`` (:func:`default_subject`), ``"largest"``
    (the largest mean mask in ``mask_px``, pixels per detection), ``"centre"`` or a floor
    point ``(x, y)`` (m): the person nearest to it (the capture ``centre`` for ``"centre"``)
    at the first frame anyone was placed, or an id. ``ValueError`` names what is missing."""
    if not people:
        raise ValueError("nobody was found in two views at once")
    ids = [p.id for p in people]
    if isinstance(rule, int):
        if rule not in ids:
            raise ValueError(f"person {rule} is not among the people found: {ids}")
        return rule
    if rule == "likely":
        return default_subject(people, centre)
    if rule == "largest":
        return max(people, key=lambda p: (mask_px.get(p.id, 0.0), -p.id)).id
    point = np.asarray(centre if rule == "centre" else rule, dtype=np.float64)
    placed = {p.id: first_placed(p) for p in people}
    starts = [fp[0] for fp in placed.values() if fp is not None]
    if not starts:
        raise ValueError("nobody was placed on the floor (no hips triangulated)")
    at_start = [
        (pid, fp[1]) for pid, fp in placed.items() if fp is not None and fp[0] == min(starts)
    ]
    return min(at_start, key=lambda e: (float(np.linalg.norm(e[1][:2] - point[:2])), e[0]))[0]
