"""Body proportions: a model made taller or shorter, with longer or shorter limb segments
(:func:`scaled_model`), or with thicker or thinner limbs and torso (:func:`thickened_model`).

The studio's body-model noise and subject fitting (:mod:`twistcap.keypoints.initialise`) both use
these. Every function is pure: the input model is not modified; joint axes, limits, faces and skin
weights are kept.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.body.skinning import SkinnedMesh

Array = NDArray[np.float64]


def check_amount(value: Any, name: str, positive: bool = False) -> float:
    """``value`` as a finite non-negative (or ``positive``) float; ``ValueError`` naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        need = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a finite {need} number, got {value!r}")
    return v


#: The arm and leg segments of the default model that :func:`scaled_model` can lengthen. Segment
#: ``s`` is the bone from joint ``s``'s centre to its (only) child's centre.
LIMB_SEGMENTS: tuple[str, ...] = (
    "LeftArm",  # upper arm: LeftArm -> LeftForeArm
    "LeftForeArm",  # forearm: LeftForeArm -> LeftHand
    "RightArm",
    "RightForeArm",
    "LeftUpLeg",  # thigh: LeftUpLeg -> LeftLeg
    "LeftLeg",  # shank: LeftLeg -> LeftFoot
    "RightUpLeg",
    "RightLeg",
)


def _limb_factors(model: BodyModel, limbs: Mapping[str, float] | float) -> dict[str, float]:
    names = model.skeleton.names
    if isinstance(limbs, Mapping):
        out = {}
        for name, f in limbs.items():
            if name not in LIMB_SEGMENTS:
                raise ValueError(
                    f"unknown limb segment {name!r}; expected one of {', '.join(LIMB_SEGMENTS)}"
                )
            if name not in names:
                raise ValueError(f"model {model.name!r} has no segment {name!r}")
            out[name] = check_amount(f, f"limb factor for {name!r}", positive=True)
        return out
    f = check_amount(limbs, "limbs", positive=True)
    present = [s for s in LIMB_SEGMENTS if s in names]
    if f != 1.0 and not present:
        raise ValueError(f"model {model.name!r} has none of the limb segments {LIMB_SEGMENTS}")
    return dict.fromkeys(present, f)


def scaled_model(
    model: BodyModel,
    overall: float = 1.0,
    limbs: Mapping[str, float] | float = 1.0,
    along_bone: bool = True,
) -> BodyModel:
    """A body model with other proportions: longer or shorter limb segments, then a uniform scale.

    Limb factors (``limbs``: one factor for every segment of :data:`LIMB_SEGMENTS`, or a mapping
    from some of those names to factors) scale the bone of segment ``s`` -- from joint ``s``'s
    centre ``q_s`` to its child's ``q_c`` -- by ``f_s``: every joint below ``s`` moves by
    ``d_s = (f_s - 1) (q_c - q_s)``, and the moves of several scaled segments on a chain add up
    (``T_j``, the translation of joint ``j`` and of segment ``j``). The root, the torso and every
    other chain keep their centres. A vertex moves by the skin-weighted sum over its segments
    ``k`` of ``T_k + tau_k d_k``, where ``tau_k`` is the vertex's position along bone ``k``
    (projection onto ``q_s -> q_c`` as a fraction of its length, clipped to ``[0, 1]``): the
    scaled segment's own flesh is stretched along the bone, so the displacement is continuous
    from one segment to the next (at the elbow ``tau = 1`` on the upper arm meets ``T = d`` on
    the forearm) and the mesh stays smooth. ``along_bone=False`` drops the ``tau_k d_k`` term
    (segments are only translated, the stretch then happens where the skin weights blend). The
    legs are scaled from the hips down, so a leg factor moves the feet off the floor plane by
    the change in leg length.

    The uniform scale ``overall`` is then about the floor point under the root,
    ``(q_root_x, q_root_y, min z of the input rest mesh)``, so the feet stay on the floor and
    :attr:`BodyModel.height` is multiplied by ``overall`` (when the limbs are unchanged).

    Joint axes and limits, faces and skin weights are unchanged (uniform scaling and translation
    keep directions). Factors of exactly 1 return the input's vertices bit for bit.

    Args:
        model: the model to change (not modified).
        overall: uniform scale factor (> 0).
        limbs: limb-length factor(s) (> 0).
        along_bone: stretch the scaled segments' flesh along their bones (see above).

    Returns:
        A new :class:`BodyModel`; ``meta["scaled"]`` records the factors.
    """
    s_overall = check_amount(overall, "overall", positive=True)
    factors = _limb_factors(model, limbs)
    sk = model.skeleton
    q = sk.centres_rest
    X = model.mesh.vertices_rest

    scaled = [(sk.index(n), f) for n, f in factors.items() if f != 1.0]
    new_q = q.copy()
    new_X = X.copy()
    if scaled:
        new_q, new_X = _lengthened_limbs(model, scaled, along_bone)
    if s_overall != 1.0:
        new_q, new_X = _scaled_about_floor(q, X, new_q, new_X, s_overall)
    if not (np.all(np.isfinite(new_q)) and np.all(np.isfinite(new_X))):
        raise ValueError("the scale factors give non-finite geometry")
    entry = {"overall": s_overall, "limbs": dict(factors), "along_bone": along_bone}
    return _with_geometry(model, new_q, new_X, entry)


def _limb_bones(model: BodyModel, seg: NDArray[np.int64]) -> tuple[Array, Array]:
    """The ``(S, 3)`` bones of the limb segments ``seg`` ``(S,)`` (each to its only child) and
    their ``(S,)`` squared lengths (checked: one child, non-zero length)."""
    sk = model.skeleton
    q = sk.centres_rest
    child = np.empty_like(seg)
    for i, s in enumerate(seg):
        kids = np.flatnonzero(sk.parents == s)
        if kids.size != 1:
            raise ValueError(
                f"segment {sk.names[s]!r} has {kids.size} child joints; a limb segment needs "
                "exactly one (its bone ends there)"
            )
        child[i] = kids[0]
    bone = q[child] - q[seg]  # (S, 3)
    length2 = np.einsum("sa,sa->s", bone, bone)
    if np.any(length2 <= 0.0):
        bad = sk.names[int(seg[np.argmin(length2)])]
        raise ValueError(f"segment {bad!r} has a bone of zero length")
    return bone, length2


def _lengthened_limbs(
    model: BodyModel, scaled: list[tuple[int, float]], along_bone: bool
) -> tuple[Array, Array]:
    """``(J, 3)`` joint centres and ``(V, 3)`` vertices with the ``scaled`` (segment, factor)
    bones lengthened (see :func:`scaled_model`)."""
    sk = model.skeleton
    q = sk.centres_rest
    X = model.mesh.vertices_rest
    Wt = model.mesh.weights
    J = sk.n_joints
    seg = np.array([s for s, _ in scaled], dtype=np.int64)
    bone, length2 = _limb_bones(model, seg)
    f = np.array([fac for _, fac in scaled])
    d = np.zeros((J, 3))
    d[seg] = (f - 1.0)[:, None] * bone
    strictly_below = sk.chain_mask & ~np.eye(J, dtype=bool)  # [j, s]: s is above j
    T = strictly_below.astype(np.float64) @ d  # (J, 3)
    new_q = q + T
    disp = Wt @ T
    if along_bone:
        tau = np.einsum("vsa,sa->vs", X[:, None, :] - q[seg][None], bone) / length2
        disp = disp + (Wt[:, seg] * np.clip(tau, 0.0, 1.0)) @ d[seg]
    return new_q, X + disp


def _scaled_about_floor(
    q: Array, X: Array, new_q: Array, new_X: Array, s_overall: float
) -> tuple[Array, Array]:
    """``new_q`` and ``new_X`` scaled by ``s_overall`` about the floor point under the root of
    the input's centres ``q`` and vertices ``X``."""
    floor = np.array([q[0, 0], q[0, 1], X[:, 2].min()])
    return floor + s_overall * (new_q - floor), floor + s_overall * (new_X - floor)


def _with_geometry(
    model: BodyModel, new_q: Array, new_X: Array, entry: dict[str, Any]
) -> BodyModel:
    """A copy of ``model`` with joint centres ``new_q`` and vertices ``new_X``, ``meta["scaled"]``
    set to ``entry``."""
    sk = model.skeleton
    skeleton = dataclasses.replace(
        sk,
        kinds=sk.kinds.copy(),
        parents=sk.parents.copy(),
        centres_rest=new_q,
        axes_rest=sk.axes_rest.copy(),
        limits=sk.limits.copy(),
    )
    mesh = SkinnedMesh(new_X, model.mesh.faces.copy(), model.mesh.weights.copy())
    meta = dict(model.meta)
    meta["scaled"] = entry
    return BodyModel(model.name, skeleton, mesh, meta)


def _bone_child(model: BodyModel, j: int) -> int | None:
    """The child whose centre ends segment ``j``'s bone: its only child, or, for a segment with
    several (the pelvis, the chest), the one that continues the spine (the child nearest above
    the segment's axis in the rest pose, i.e. with the largest rise); ``None`` for a leaf."""
    sk = model.skeleton
    kids = np.flatnonzero(sk.parents == j)
    if kids.size == 0:
        return None
    if kids.size == 1:
        return int(kids[0])
    rise = sk.centres_rest[kids, 2] - sk.centres_rest[j, 2]
    return int(kids[np.argmax(rise)])


def head_vertices(model: BodyModel) -> NDArray[np.bool_]:
    """``(V,)`` the vertices skinned to the head alone: to the leaf segment that ends the spine
    (the bones' chain from the root, :func:`_bone_child`), with weight 1 (no clothes reach
    them, and :func:`thickened_model` leaves them alone)."""
    j = 0
    while (child := _bone_child(model, j)) is not None:
        j = child
    return model.mesh.weights[:, j] >= 1.0 - 1e-9


def thickened_model(model: BodyModel, girth: float) -> BodyModel:
    """A body model whose limbs and torso are ``girth`` times as thick (lengths unchanged).

    Each vertex moves away from the bones it is skinned to: for every influence ``k`` (weight
    ``w_k``), ``p_k`` is the vertex's foot on the line of segment ``k``'s bone (joint centre to
    the child that ends it, see :func:`_bone_child`) and the vertex moves by
    ``sum_k w_k (girth - 1) (v - p_k)``: perpendicular to the bones, so no flesh moves along
    them (also beyond a bone's ends, e.g. the buttocks below the pelvis's bone). Leaf segments
    (hands, feet, the head) have no bone and keep their size; where their weights blend with a
    limb's the change fades out, so the mesh stays smooth. ``girth = 1`` returns the input's
    vertices bit for bit.
    """
    g = check_amount(girth, "girth", positive=True)
    X = model.mesh.vertices_rest
    new_X = X.copy()
    if g != 1.0:
        sk = model.skeleton
        q = sk.centres_rest
        W = model.mesh.weights
        disp = np.zeros_like(X)
        for j in range(sk.n_joints):
            child = _bone_child(model, j)
            sel = np.flatnonzero(W[:, j] > 0)
            if child is None or sel.size == 0:
                continue
            axis = (q[child] - q[j]) / np.linalg.norm(q[child] - q[j])
            rel = X[sel] - q[j]
            radial = rel - np.outer(rel @ axis, axis)  # perpendicular to the bone's line
            disp[sel] += W[sel, j, None] * (g - 1.0) * radial
        new_X = X + disp
    mesh = SkinnedMesh(new_X, model.mesh.faces.copy(), model.mesh.weights.copy())
    meta = dict(model.meta)
    meta["girth"] = g * float(model.meta.get("girth", 1.0))
    return BodyModel(model.name, model.skeleton, mesh, meta)
