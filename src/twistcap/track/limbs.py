"""The limbs of a body model: the four chains that can be lost and found again (arms from the
shoulder, legs from the hip), each with its root's parameters and the segments it carries."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel

LIMB_ROOTS = ("LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg")


@dataclass(frozen=True)
class Limb:
    """A limb of a skeleton: ``name`` (its root joint in the ball model), ``joints`` its root's
    joints (one ball joint, or three revolute joints in order), ``dofs`` their parameters,
    ``segments`` ``(J,)`` bool, the segments it carries, and ``middle`` the joint after the root
    (elbow or knee; -1 when the root has no child)."""

    name: str
    joints: NDArray[np.int64]
    dofs: NDArray[np.int64]
    segments: NDArray[np.bool_]
    middle: int


def limbs_of(model: BodyModel, names: Sequence[str] | None = None) -> list[Limb]:
    """The limbs ``names`` (default ``LIMB_ROOTS``) of ``model`` (a ball-joint model or its
    three-revolute variant, whose joints are named ``<name>.r1`` ... ``<name>.r3``); names the
    model lacks are skipped."""
    sk = model.skeleton
    out = []
    for name in LIMB_ROOTS if names is None else names:
        joints = [j for j, n in enumerate(sk.names) if n == name or n.startswith(name + ".r")]
        if not joints:
            continue
        dofs = np.concatenate([sk.dof_offsets[j] + np.arange(sk.dofs[j]) for j in joints]).astype(
            np.int64
        )
        segments = sk.chain_mask[:, joints[0]].copy()  # the root's subtree
        children = np.flatnonzero(sk.parents == joints[-1])
        middle = int(children[0]) if children.size else -1
        out.append(Limb(name, np.array(joints, np.int64), dofs, segments, middle))
    return out
