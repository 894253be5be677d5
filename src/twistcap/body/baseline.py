"""The paper's baseline: every ball joint replaced by three concatenated revolute joints meeting at
its centre (Eq. 17), ``R = exp(theta1 w1) exp(theta2 w2) exp(theta3 w3)``, on identical geometry.

The three revolute joints of ball joint ``NAME`` are ``NAME.r1``, ``NAME.r2``, ``NAME.r3`` (in
chain order); ``NAME.r3`` carries the original segment and its skin weights, the first two carry
nothing. Their rest axes are the rows of ``axes`` (default: the world axes in ``axis_order``,
mutually orthogonal in the rest pose). With orthogonal axes the chain is singular (gimbal lock) at
``theta2 = +-pi/2``, where the current ``w1`` and ``w3`` are parallel.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie
from twistcap.body.model import BodyModel
from twistcap.body.pose import Pose
from twistcap.body.skeleton import JointKind, JointSpec, Skeleton, build_skeleton
from twistcap.body.skinning import SkinnedMesh

Array = NDArray[np.float64]

_BASIS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def axes_from_order(axis_order: str) -> Array:
    """``(3, 3)`` rows: the world axes named by ``axis_order`` (e.g. ``"xyz"``, ``"zxy"``)."""
    order = axis_order.lower()
    if len(order) != 3 or any(c not in _BASIS for c in order):
        raise ValueError(f"axis_order must be three letters from x, y, z, got {axis_order!r}")
    if order[0] == order[1] or order[1] == order[2]:
        raise ValueError(f"axis_order {axis_order!r}: consecutive axes must differ")
    return np.array([_BASIS[c] for c in order])


def revolute_rotation(theta: ArrayLike, axis_order: str = "xyz") -> Array:
    """``exp(t1 a1) exp(t2 a2) exp(t3 a3)`` for the world axes of ``axis_order`` (Eq. 17): the
    rotation of three concatenated revolute joints with the default axes."""
    t = np.asarray(theta, dtype=np.float64)
    R = np.eye(3)
    for angle, axis in zip(t, axes_from_order(axis_order), strict=True):
        R = R @ lie.so3_exp(angle * axis)
    return R


def mirrored_angles(theta: ArrayLike) -> Array:
    """Three-revolute angles (x, y, z axes) mirrored through the sagittal plane (x -> -x): a
    rotation about x keeps its angle, those about y and z change sign. Left arm from right arm."""
    t = np.asarray(theta, dtype=np.float64)
    return np.array([t[0], -t[1], -t[2]])


@dataclass(frozen=True)
class RevoluteVariant:
    """The baseline model and how its joints map to the ball-joint model's.

    Attributes:
        model: the three-revolute model.
        ball_model: the model it was made from.
        triples: for each ball joint name, the indices of its three revolute joints in
            ``model.skeleton``.
        joint_map: ``(J_ball,)`` index in ``model.skeleton`` of each ball-model joint's segment.
    """

    model: BodyModel
    ball_model: BodyModel
    triples: dict[str, tuple[int, int, int]]
    joint_map: NDArray[np.int64]

    def to_ball_pose(self, pose: Pose) -> Pose:
        """The ball-model pose with the same geometry (exact: ``R = R1 R2 R3``)."""
        sk_b = self.ball_model.skeleton
        sk_r = self.model.skeleton
        rot = np.tile(np.eye(3), (sk_b.n_joints, 1, 1))
        ang = np.zeros((sk_b.n_joints, 2))

        for jb, name in enumerate(sk_b.names):
            kind = JointKind(sk_b.kinds[jb])
            if kind is JointKind.BALL:
                i1, i2, i3 = self.triples[name]
                R = np.eye(3)
                for i in (i1, i2, i3):
                    R = R @ lie.so3_exp(sk_r.axes_rest[i, 0] * pose.angles[i, 0])
                rot[jb] = R
            elif kind is not JointKind.ROOT:
                ang[jb] = pose.angles[self.joint_map[jb]]
        return Pose(pose.root, rot, ang)

    def from_ball_pose(self, pose: Pose) -> Pose:
        """A three-revolute pose with the same geometry. Needs each triple's axes to be signed
        world axes (as :func:`axes_from_order` gives); the Euler decomposition picks
        ``theta2`` in ``[-pi/2, pi/2]`` for orders of three different axes (Tait-Bryan, e.g.
        ``"xyz"``) and in ``[0, pi]`` for orders like ``"xyx"`` (scipy's conventions)."""
        sk_b = self.ball_model.skeleton
        sk_r = self.model.skeleton
        ang = np.zeros((sk_r.n_joints, 2))
        for jb, name in enumerate(sk_b.names):
            kind = JointKind(sk_b.kinds[jb])
            if kind is JointKind.BALL:
                idx = self.triples[name]
                axes = sk_r.axes_rest[list(idx), 0]
                seq, signs = euler_sequence(axes, name)
                # deferred import: scipy.spatial costs ~0.3 s to import
                from scipy.spatial.transform import Rotation

                eul = Rotation.from_matrix(pose.rotations[jb]).as_euler(seq)
                ang[list(idx), 0] = eul * signs
            elif kind is not JointKind.ROOT:
                ang[self.joint_map[jb]] = pose.angles[jb]
        rot = np.tile(np.eye(3), (sk_r.n_joints, 1, 1))
        return Pose(pose.root, rot, ang)


def euler_sequence(axes: Array, name: str) -> tuple[str, Array]:
    """The scipy Euler sequence (intrinsic, e.g. ``"XYZ"``) and the signs ``(3,)`` of three
    revolute axes ``(3, 3)`` that are signed world axes; ``ValueError`` naming joint ``name``
    otherwise."""
    seq = ""
    signs = np.ones(3)
    for i, a in enumerate(axes):
        k = int(np.argmax(np.abs(a)))
        if abs(abs(a[k]) - 1.0) > 1e-12:
            raise ValueError(
                f"joint {name!r}: axis {i} is not a world axis; no Euler decomposition"
            )
        seq += "XYZ"[k]
        signs[i] = np.sign(a[k])
    return seq, signs


def three_revolute_variant(
    model: BodyModel,
    axis_order: str = "xyz",
    axes: Mapping[str, ArrayLike] | None = None,
) -> RevoluteVariant:
    """Build the baseline model from a ball-joint model.

    Args:
        model: a model with ball joints.
        axis_order: order of the world axes used for every ball joint (default ``"xyz"``:
            ``R = exp(t1 x) exp(t2 y) exp(t3 z)``, singular at ``t2 = +-pi/2``).
        axes: optional per-joint ``(3, 3)`` rows of rest axes that override ``axis_order``
            (e.g. non-orthogonal ones).
    """
    sk = model.skeleton
    default_axes = axes_from_order(axis_order)
    overrides = {k: np.asarray(v, dtype=np.float64) for k, v in (axes or {}).items()}
    unknown = [k for k in overrides if k not in sk.names or sk.kinds[sk.index(k)] != JointKind.BALL]
    if unknown:
        raise ValueError(f"axes given for joints that are not ball joints: {unknown}")
    specs: list[JointSpec] = []
    for s in sk.specs():
        if s.kind is not JointKind.BALL:
            parent = s.parent
            if parent is not None and sk.kinds[sk.index(parent)] == JointKind.BALL:
                parent = f"{parent}.r3"
            specs.append(JointSpec(s.name, s.kind, parent, s.centre, s.axes, s.limits))
            continue
        A = overrides.get(s.name, default_axes)
        if A.shape != (3, 3):
            raise ValueError(f"joint {s.name!r}: axes must be (3, 3), got {A.shape}")
        parent = s.parent
        if parent is not None and sk.kinds[sk.index(parent)] == JointKind.BALL:
            parent = f"{parent}.r3"
        for i in range(3):
            nm = f"{s.name}.r{i + 1}"
            axis = (tuple(float(c) for c in A[i]),)
            specs.append(JointSpec(nm, JointKind.REVOLUTE, parent, s.centre, axis, None))
            parent = nm
    new_sk: Skeleton = build_skeleton(specs)
    joint_map = np.array(
        [
            new_sk.index(f"{n}.r3") if sk.kinds[j] == JointKind.BALL else new_sk.index(n)
            for j, n in enumerate(sk.names)
        ],
        dtype=np.int64,
    )
    W = np.zeros((model.mesh.n_vertices, new_sk.n_joints))
    W[:, joint_map] = model.mesh.weights
    mesh = SkinnedMesh(model.mesh.vertices_rest, model.mesh.faces, W)
    triples = {
        n: (new_sk.index(f"{n}.r1"), new_sk.index(f"{n}.r2"), new_sk.index(f"{n}.r3"))
        for j, n in enumerate(sk.names)
        if sk.kinds[j] == JointKind.BALL
    }
    meta = dict(model.meta)
    meta["variant"] = f"three revolute joints per ball joint, axis order {axis_order}"
    new_model = BodyModel(f"{model.name}-revolute3", new_sk, mesh, meta)
    return RevoluteVariant(new_model, model, triples, joint_map)
