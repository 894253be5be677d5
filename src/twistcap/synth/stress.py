"""The stress set's generated motions: each attacks one weakness of a silhouette tracker.

``turn`` (a full turn on the spot: every camera sees front, side and back), ``crouch`` (deep
squats: thighs and shanks fold onto each other), ``arms_crossing`` (in front of the chest, then
behind the back: the arms hide each other and the torso hides them), ``jumping_jacks`` (arms
overhead and legs apart, small hops), ``hop`` (two hops forward: take-off, flight, landing),
``kick`` (fast front kicks, one per leg: the fastest segment speeds) and ``hands_on_torso``
(hands on the hips, on the chest, arms against the sides: limbs merged into the torso's outline).

Each motion is a function of time giving the default human's joint targets; :func:`stress_motion`
turns them into poses with the feet planted (the planted foot keeps its place on the floor, the
lowest point of the body is on the floor or, in flight, above it). Conventions of the default
human: z up, the person faces -y, +x is the person's left.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twistcap import lie
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose

FPS = 60.0
# [studio] motions' names besides STRESS's: the BVH clip, the fast arm rotations, the whole set
CLIP, ARMS, STRESS_SET = "clip", "fast_arm_rotations", "stress"
Vector = tuple[float, float, float]
FORWARD, INWARD, UP = np.array([0.0, -1.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([0, 0, 1.0])


@dataclass
class Targets:
    """One instant of a motion, for the left side and mirrored for the right. Arms: the upper
    arm's direction as elevation from hanging straight down (rad) and azimuth (0 out to the
    side, pi/2 forward, pi across the body, -pi/2 backward), the elbow's flexion from straight,
    and the direction the forearm bends towards (x out, -y forward, z up, as the left arm sees
    it). Legs: hip flexion
    (forward) and abduction. Radians, metres."""

    arm_elevation: tuple[float, float] = (0.7, 0.7)
    arm_azimuth: tuple[float, float] = (0.0, 0.0)
    bend: tuple[Vector, Vector] = ((0.0, -1.0, 0.0), (0.0, -1.0, 0.0))
    elbow: tuple[float, float] = (0.2, 0.2)
    hip_flexion: tuple[float, float] = (0.0, 0.0)
    hip_abduction: tuple[float, float] = (0.0, 0.0)
    knee: tuple[float, float] = (0.0, 0.0)
    ankle: tuple[float | None, float | None] = (None, None)  # dorsiflexion; None: foot level
    trunk_flexion: float = 0.0
    pelvis_pitch: float = 0.0  # the whole body leaning forward about the hips
    yaw: float = 0.0  # the whole body turned about the vertical
    air_m: float = 0.0  # the lowest point of the body above the floor
    planted: str = "both"  # the foot (or both feet's midpoint) that keeps its place: "left" ...
    travel_m: tuple[float, float] = field(default=(0.0, 0.0))  # ... moved by this on the floor


def _ramp(t: float, t0: float, t1: float) -> float:
    """0 before ``t0``, 1 after ``t1``, a smooth step between."""
    s = float(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))
    return s * s * (3.0 - 2.0 * s)


def _pulse(t: float, t0: float, rise: float, hold: float, fall: float) -> float:
    """0, up to 1 over ``rise`` seconds from ``t0``, 1 for ``hold``, down over ``fall``."""
    return _ramp(t, t0, t0 + rise) - _ramp(t, t0 + rise + hold, t0 + rise + hold + fall)


def _both(v: Any) -> tuple[Any, Any]:
    return (v, v)


def _blend(a: np.ndarray, b: np.ndarray, s: float) -> Vector:
    v = (1.0 - s) * np.asarray(a) + s * np.asarray(b)
    return (float(v[0]), float(v[1]), float(v[2]))


def _turn(t: float) -> Targets:
    return Targets(yaw=2 * np.pi * _ramp(t, 1.0, 5.0), arm_elevation=_both(0.9),
                   arm_azimuth=_both(0.4), elbow=_both(0.5), knee=_both(0.1))  # fmt: skip


def _crouch(t: float) -> Targets:
    s = 0.5 - 0.5 * np.cos(2 * np.pi * max(t - 0.5, 0.0) / 2.5)  # two squats from t = 0.5 s
    return Targets(pelvis_pitch=0.35 * s, hip_flexion=_both(1.75 * s), knee=_both(1.95 * s),
                   trunk_flexion=0.2 * s,
                   arm_elevation=_both(0.7 + 0.8 * s), arm_azimuth=_both(1.5 * s))  # fmt: skip


def _arms_crossing(t: float) -> Targets:
    front = _pulse(t, 0.5, 0.8, 0.7, 0.6)  # crossed in front of the chest
    back = _pulse(t, 3.2, 0.8, 0.7, 0.6)  # and behind the back
    return Targets(
        arm_elevation=_both(0.25 + 1.3 * front + 0.35 * back),
        arm_azimuth=(2.3 * front - 2.2 * back, 2.0 * front - 2.0 * back),
        elbow=_both(0.2 + 1.1 * front + 1.0 * back),
        bend=_both(_blend(FORWARD, INWARD, front + back)),
    )


def _jumping_jacks(t: float) -> Targets:
    s = 0.5 - 0.5 * np.cos(2 * np.pi * max(t - 0.5, 0.0) / 1.1)  # 0 closed, 1 open
    hop = max(0.0, np.sin(2 * np.pi * max(t - 0.5, 0.0) / 0.55)) if t > 0.5 else 0.0
    return Targets(arm_elevation=_both(0.25 + 2.6 * s), elbow=_both(0.15),
                   hip_abduction=_both(0.3 * s), knee=_both(0.15 + 0.15 * hop),
                   air_m=0.06 * hop)  # fmt: skip


def _hop(t: float) -> Targets:
    """Two hops forward: a crouch, take-off, 0.4 s of flight, a landing that sinks and rises."""
    squat, air, forward = 0.0, 0.0, 0.0
    for take_off in (1.3, 3.3):
        squat += _pulse(t, take_off - 0.4, 0.3, 0.0, 0.1)  # countermovement
        tau = (t - take_off) / 0.4
        if 0.0 < tau < 1.0:
            air += 4 * 0.16 * tau * (1.0 - tau)
        squat += 1.3 * _pulse(t, take_off + 0.4, 0.08, 0.05, 0.5)  # the landing sinks
        forward += 0.35 * _ramp(t, take_off, take_off + 0.4)
    return Targets(pelvis_pitch=0.3 * squat, hip_flexion=_both(0.6 * squat),
                   knee=_both(1.1 * squat),
                   arm_elevation=_both(0.4 + 0.6 * squat), arm_azimuth=_both(-1.2 * squat),
                   air_m=air, travel_m=(0.0, -forward))  # fmt: skip


def _kick(t: float) -> Targets:
    """A fast front kick with each leg: the knee chambered, the leg snapped straight, back."""
    flex, knee, ankle, planted = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], "both"
    for side, t0 in ((1, 1.0), (0, 3.0)):  # the right leg first
        chamber = _pulse(t, t0, 0.15, 0.05, 0.35)
        snap = _pulse(t, t0 + 0.15, 0.1, 0.0, 0.1)
        flex[side] = 1.2 * chamber + 0.35 * snap
        knee[side] = 1.8 * chamber - 1.7 * snap
        ankle[side] = knee[side] - flex[side] - 0.5 * chamber  # the toes pointed
        if t0 - 0.1 < t < t0 + 0.7:
            planted = ("left", "right")[1 - side]
    return Targets(hip_flexion=(flex[0], flex[1]), knee=(knee[0], knee[1]), planted=planted,
                   ankle=(ankle[0], ankle[1]),
                   arm_elevation=_both(0.6), arm_azimuth=_both(0.8), elbow=_both(1.6))  # fmt: skip


def _hands_on_torso(t: float) -> Targets:
    hips = _pulse(t, 0.5, 0.6, 0.9, 0.5)  # hands on the hips, elbows out
    chest = _pulse(t, 2.7, 0.6, 0.9, 0.5)  # hands on the chest
    sides = _ramp(t, 4.8, 5.4)  # arms hanging against the sides
    return Targets(
        arm_elevation=_both(0.7 - 0.1 * hips - 0.45 * chest - 0.58 * sides),
        arm_azimuth=_both(-0.3 * hips + 1.2 * chest),
        elbow=_both(0.2 + 2.0 * hips + 2.0 * chest - 0.1 * sides),
        bend=_both(_blend(_blend(FORWARD, INWARD, hips), INWARD + FORWARD, chest)),
    )


STRESS: dict[str, tuple[Callable[[float], Targets], float]] = {
    "turn": (_turn, 6.0),
    "crouch": (_crouch, 5.5),
    "arms_crossing": (_arms_crossing, 6.0),
    "jumping_jacks": (_jumping_jacks, 5.0),
    "hop": (_hop, 5.5),
    "kick": (_kick, 5.0),
    "hands_on_torso": (_hands_on_torso, 6.0),
}  # name: (targets at time t, seconds)


def stress_frames(name: str) -> int:
    """How many frames motion ``name`` has at :data:`FPS`."""
    return round(STRESS[name][1] * FPS)


def stress_motion(model: BodyModel, name: str, n_frames: int | None = None) -> list[Pose]:
    """The first ``n_frames`` poses of motion ``name`` (default: all of it; beyond its end the
    last pose holds), at :data:`FPS`, feet planted."""
    targets, _ = STRESS[name]
    n = stress_frames(name) if n_frames is None else n_frames
    builder = _Builder(model)
    return [builder.pose(targets(min(k, stress_frames(name) - 1) / FPS)) for k in range(n)]


class _Builder:
    """Poses of the default human from :class:`Targets`."""

    def __init__(self, model: BodyModel) -> None:
        self.model = model
        sk = model.skeleton
        self.sk = sk
        self.ix = {n: sk.index(n) for n in sk.names}
        c = sk.centres_rest
        rest = model.joint_centres(Pose.identity(sk))
        self.arm_rest = _unit(c[self.ix["LeftForeArm"]] - c[self.ix["LeftArm"]])
        forearm = c[self.ix["LeftHand"]] - c[self.ix["LeftForeArm"]]
        self.bend_rest = _across(
            np.cross(sk.axes_rest[self.ix["LeftForeArm"], 0], forearm), self.arm_rest
        )  # where the forearm goes as the elbow flexes
        self.elbow_rest = float(np.arccos(self.arm_rest @ _unit(forearm)))  # the rest's bend
        self.hips = c[self.ix["Hips"]]
        self.feet_rest = rest[[self.ix["LeftFoot"], self.ix["RightFoot"]]]
        self.floor = float(model.vertices(Pose.identity(sk))[:, 2].min())

    def pose(self, tg: Targets) -> Pose:
        sk, ix = self.sk, self.ix
        rot = np.repeat(np.eye(3)[None], sk.n_joints, axis=0)
        ang = np.zeros((sk.n_joints, 2))
        for side, (arm, fore, up, leg, foot) in enumerate(_SIDES):
            mirror = np.array([1.0, -1.0, -1.0]) if side else np.ones(3)  # x -> -x
            aim = _arm_direction(tg.arm_elevation[side], tg.arm_azimuth[side])
            rot[ix[arm]] = _mirrored(self._arm(aim, np.asarray(tg.bend[side])), mirror)
            ang[ix[fore], 0] = tg.elbow[side] - self.elbow_rest
            hip = lie.so3_exp([-tg.hip_flexion[side], 0.0, 0.0]) @ lie.so3_exp(
                [0.0, -tg.hip_abduction[side], 0.0])  # fmt: skip
            rot[ix[up]] = _mirrored(hip, mirror)
            ang[ix[leg], 0] = tg.knee[side]
            ankle = tg.ankle[side]
            ang[ix[foot], 0] = 0.0 if ankle is None else ankle
        rot[ix["Spine"]] = lie.so3_exp([tg.trunk_flexion, 0.0, 0.0])
        turn = lie.so3_exp([0.0, 0.0, tg.yaw]) @ lie.so3_exp([tg.pelvis_pitch, 0.0, 0.0])
        root = lie.se3_from_rt(turn, self.hips - turn @ self.hips)  # about the hips
        G = self.model.kinematics(Pose(root, rot, ang)).G_world_segment  # the ankles move no shank
        for side, foot in enumerate(("LeftFoot", "RightFoot")):
            if tg.ankle[side] is None:
                j = ix[foot]
                ang[j, 0] = self._level(G[sk.parents[j], :3, :3], j)
        return self._planted(Pose(root, rot, ang), tg)

    def _level(self, shank: np.ndarray, j: int) -> float:
        """The angle of ankle ``j`` that keeps its foot's forward axis horizontal under the
        ``shank``'s world rotation: ``A cos a + B sin a + C = 0`` for the z part of ``shank
        exp(a w) f`` (Rodrigues), the root nearest the shank's own tilt."""
        w, f = shank.T @ np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])
        axis = self.sk.axes_rest[j, 0]
        C = (w @ axis) * (axis @ f)
        A, B = w @ f - C, w @ np.cross(axis, f)
        base, spread = np.arctan2(B, A), np.arccos(np.clip(-C / np.hypot(A, B), -1.0, 1.0))
        tilt = float(np.arctan2(-(shank @ f)[2], np.hypot(*(shank @ f)[:2])))
        return min((base - spread, base + spread), key=lambda a: abs(_wrap(a - tilt)))

    def _arm(self, aim: np.ndarray, bend: np.ndarray) -> np.ndarray:
        """The rotation taking the rest upper arm onto ``aim`` and the direction its forearm
        bends towards onto ``bend`` (its part across ``aim``)."""
        rest = np.stack([self.arm_rest, self.bend_rest, np.cross(self.arm_rest, self.bend_rest)])
        b = _across(bend, aim)
        return np.stack([aim, b, np.cross(aim, b)]).T @ rest

    def _planted(self, pose: Pose, tg: Targets) -> Pose:
        """``pose`` moved so that the planted foot (or the feet's midpoint) keeps its rest
        place on the floor, moved by ``travel_m``, and the body's lowest point is ``air_m``
        above the floor."""
        feet = self.model.joint_centres(pose)[[self.ix["LeftFoot"], self.ix["RightFoot"]]]
        which = {"left": [0], "right": [1], "both": [0, 1]}[tg.planted]
        shift = self.feet_rest[which].mean(axis=0) - feet[which].mean(axis=0)
        shift[:2] += tg.travel_m
        moved = lie.se3_from_rt(np.eye(3), [shift[0], shift[1], 0.0]) @ pose.root
        low = float(self.model.vertices(Pose(moved, pose.rotations, pose.angles))[:, 2].min())
        moved[2, 3] += self.floor + tg.air_m - low
        return Pose(moved, pose.rotations, pose.angles)


_SIDES = (
    ("LeftArm", "LeftForeArm", "LeftUpLeg", "LeftLeg", "LeftFoot"),
    ("RightArm", "RightForeArm", "RightUpLeg", "RightLeg", "RightFoot"),
)


def _arm_direction(elevation: float, azimuth: float) -> np.ndarray:
    """The left upper arm's direction (see :class:`Targets`)."""
    s = np.sin(elevation)
    return np.array([s * np.cos(azimuth), -s * np.sin(azimuth), -np.cos(elevation)])


def _mirrored(R: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """``R`` reflected through the sagittal plane when ``mirror`` is (1, -1, -1): its rotation
    vector's x part kept, y and z negated (the right side from the left)."""
    return lie.so3_exp(lie.so3_log(R) * mirror)


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _across(v: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The unit part of ``v`` perpendicular to the unit ``d``."""
    return _unit(v - (v @ d) * d)
