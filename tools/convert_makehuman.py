"""Convert the MakeHuman CC0 base mesh and its CMU-named rig into twistcap's default human.

Run once (needs the ``convert`` extra for the decimation)::

    .venv/bin/pip install -e '.[convert]'
    .venv/bin/python tools/convert_makehuman.py ../shared/data/makehuman src/twistcap/data

Input (see the source folder's README): ``base.obj`` (decimetres, y up, facing +z, A-pose),
``rig.cmu_mb.json`` (bones with head/tail given by ``joint-*`` vertex groups) and
``weights.cmu_mb.json`` (per-bone vertex weights over all 19,158 vertices).

Output: ``default_human.json`` with ``default_human.full.npz`` (the ``body`` group, 13,380
vertices) and ``default_human.decimated.npz`` (quadric decimation to about 4,000 vertices, skin
weights taken from the nearest full-mesh vertex), in metres, z up, facing -y, feet on z = 0 and the
pelvis over the origin, in the rig's rest pose (the A-pose of the mesh).

The rig's 31 bones are reduced to 16 tracking joints; small bones are folded into their parents
with their skin weights merged (``FOLD`` below).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from twistcap.body.model_file import save_model
from twistcap.body.skeleton import JointKind, JointSpec, build_skeleton
from twistcap.body.skinning import SkinnedMesh

# Tracking joint -> the rig bones whose skin weights it takes (first = the bone whose head is
# the joint centre).
FOLD: dict[str, list[str]] = {
    "Hips": ["Hips", "LHipJoint", "RHipJoint"],
    "LowerBack": ["LowerBack"],
    "Spine": ["Spine", "Spine1", "LeftShoulder", "RightShoulder"],
    "Neck": ["Neck", "Neck1", "Head"],
    **{
        f"{side}{part}": [f"{side}{part}"]
        for side in ("Left", "Right")
        for part in ("Arm", "ForeArm", "UpLeg", "Leg")
    },
    "LeftHand": ["LeftHand", "LeftFingerBase", "LeftHandFinger1", "LThumb"],
    "RightHand": ["RightHand", "RightFingerBase", "RightHandFinger1", "RThumb"],
    "LeftFoot": ["LeftFoot", "LeftToeBase"],
    "RightFoot": ["RightFoot", "RightToeBase"],
}

# name, kind, parent, joint-* group of the centre
JOINTS: list[tuple[str, JointKind, str | None, str]] = [
    ("Hips", JointKind.ROOT, None, "joint-pelvis"),
    ("LowerBack", JointKind.BALL, "Hips", "joint-spine-4"),
    ("Spine", JointKind.BALL, "LowerBack", "joint-spine-2"),
    ("Neck", JointKind.BALL, "Spine", "joint-neck"),
    ("LeftArm", JointKind.BALL, "Spine", "joint-l-shoulder"),
    ("LeftForeArm", JointKind.REVOLUTE, "LeftArm", "joint-l-elbow"),
    ("LeftHand", JointKind.SADDLE, "LeftForeArm", "joint-l-hand"),
    ("RightArm", JointKind.BALL, "Spine", "joint-r-shoulder"),
    ("RightForeArm", JointKind.REVOLUTE, "RightArm", "joint-r-elbow"),
    ("RightHand", JointKind.SADDLE, "RightForeArm", "joint-r-hand"),
    ("LeftUpLeg", JointKind.BALL, "Hips", "joint-l-upper-leg"),
    ("LeftLeg", JointKind.REVOLUTE, "LeftUpLeg", "joint-l-knee"),
    ("LeftFoot", JointKind.SADDLE, "LeftLeg", "joint-l-ankle"),
    ("RightUpLeg", JointKind.BALL, "Hips", "joint-r-upper-leg"),
    ("RightLeg", JointKind.REVOLUTE, "RightUpLeg", "joint-r-knee"),
    ("RightFoot", JointKind.SADDLE, "RightLeg", "joint-r-ankle"),
]

# Anatomical ranges (radians). Elbow and knee flexion are measured from full extension here
# and shifted by the rest pose's own bend below, since the model's angles are zero at rest.
LIMITS = {
    "ForeArm": [(-0.1, 2.6)],  # slight hyperextension to 150 degrees of flexion
    "Leg": [(-0.1, 2.4)],  # knee: to 140 degrees
    "Hand": [(-1.3, 1.3), (-0.6, 0.6)],  # flexion/extension, radial/ulnar deviation
    "Foot": [(-0.9, 0.4), (-0.5, 0.5)],  # plantar/dorsiflexion, inversion/eversion
}

FORWARD = np.array([0.0, -1.0, 0.0])  # the converted figure faces -y
UP = np.array([0.0, 0.0, 1.0])
TARGET_DECIMATED_VERTICES = 4000


def read_obj(path: Path) -> tuple[np.ndarray, dict[str, list[list[int]]]]:
    verts: list[list[float]] = []
    groups: dict[str, list[list[int]]] = {}
    current = "default"
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("g "):
            current = line.split(maxsplit=1)[1].strip()
        elif line.startswith("f "):
            idx = [int(tok.split("/")[0]) - 1 for tok in line.split()[1:]]
            groups.setdefault(current, []).append(idx)
    return np.array(verts), groups


def to_world(p_dm: np.ndarray) -> np.ndarray:
    """MakeHuman (decimetres, y up, facing +z) -> twistcap (metres, z up, facing -y)."""
    p = np.asarray(p_dm) * 0.1
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def decimate(V: np.ndarray, F: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification

    reduction = 1.0 - target / V.shape[0]
    Vd, Fd = fast_simplification.simplify(V.astype(np.float32), F.astype(np.int32), reduction)
    return np.asarray(Vd, dtype=np.float64), np.asarray(Fd, dtype=np.int64)


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "source", type=Path, help="folder with base.obj, rig.cmu_mb.json, weights.cmu_mb.json"
    )
    ap.add_argument("out", type=Path, help="output folder (src/twistcap/data)")
    args = ap.parse_args()

    V_all, groups = read_obj(args.source / "base.obj")
    weights_doc = json.loads((args.source / "weights.cmu_mb.json").read_text())["weights"]

    def group_centre(name: str) -> np.ndarray:
        idx = np.unique(np.concatenate([np.array(f) for f in groups[name]]))
        return to_world(V_all[idx].mean(axis=0))

    quads = np.array(groups["body"])
    body_idx = np.unique(quads)
    remap = -np.ones(V_all.shape[0], dtype=np.int64)
    remap[body_idx] = np.arange(body_idx.size)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    F = remap[tris]
    V = to_world(V_all[body_idx])

    # Feet on the floor, pelvis over the origin.
    pelvis = group_centre("joint-pelvis")
    offset = np.array([pelvis[0], pelvis[1], V[:, 2].min()])
    V = V - offset

    def centre(name: str) -> np.ndarray:
        return group_centre(name) - offset

    if signed_volume(V, F) < 0:
        F = F[:, ::-1]

    # Skin weights, folded.
    names = [j[0] for j in JOINTS]
    W_all = np.zeros((V_all.shape[0], len(names)))
    bone_to_joint = {b: names.index(j) for j, bones in FOLD.items() for b in bones}
    missing = set(weights_doc) - set(bone_to_joint)
    if missing:
        raise SystemExit(f"bones without a tracking joint: {sorted(missing)}")
    for bone, pairs in weights_doc.items():
        arr = np.array(pairs, dtype=np.float64)
        np.add.at(W_all, (arr[:, 0].astype(np.int64), bone_to_joint[bone]), arr[:, 1])
    W = W_all[body_idx]
    sums = W.sum(axis=1)
    if np.any(sums <= 0):
        raise SystemExit(f"{int((sums <= 0).sum())} body vertices have no skin weight")
    W /= sums[:, None]

    # Joint specs with axes.
    ends = {
        "LeftForeArm": "joint-l-hand",
        "RightForeArm": "joint-r-hand",
        "LeftHand": "joint-l-finger-3-1",
        "RightHand": "joint-r-finger-3-1",
        "LeftLeg": "joint-l-ankle",
        "RightLeg": "joint-r-ankle",
        "LeftFoot": "joint-l-toe-3-1",
        "RightFoot": "joint-r-toe-3-1",
    }
    specs = []
    for name, kind, parent, grp in JOINTS:
        c = centre(grp)
        axes: tuple[tuple[float, ...], ...] = ()
        limits = None
        if kind in (JointKind.REVOLUTE, JointKind.SADDLE):
            d = unit(centre(ends[name]) - c)
            side = "l" if name.startswith("Left") else "r"
            if name.endswith("ForeArm"):
                # The A-pose elbow is bent: the hinge is normal to upper arm and forearm, signed
                # so that a positive angle bends it further (flexion).
                upper = unit(c - centre(f"joint-{side}-shoulder"))
                a1 = unit(np.cross(upper, d))
            elif name.endswith("Hand"):
                # Flexion about the across-palm line (index to little finger knuckles),
                # deviation about the palm normal.
                across = centre(f"joint-{side}-finger-2-1") - centre(f"joint-{side}-finger-5-1")
                a1 = unit(across - d * (d @ across))
            elif name.endswith("Leg"):
                a1 = unit(np.cross(d, -FORWARD))  # knee flexion: the shank swings back
            else:  # ankle: dorsiflexion lifts the toes
                a1 = unit(np.cross(d, UP))
            if kind is JointKind.SADDLE:
                a2 = unit(np.cross(d, a1)) if name.endswith("Hand") else d
                a2 = unit(a2 - a1 * (a1 @ a2))
                axes = (tuple(a1), tuple(a2))
            else:
                axes = (tuple(a1),)
            limits = tuple(next(v for k, v in LIMITS.items() if name.endswith(k)))
            if kind is JointKind.REVOLUTE:
                # the rest pose is already bent by `rest_bend` (the A-pose elbow by ~35 degrees)
                proximal = "shoulder" if name.endswith("ForeArm") else "upper-leg"
                upper = unit(c - centre(f"joint-{side}-{proximal}"))
                rest_bend = float(np.arccos(np.clip(upper @ d, -1.0, 1.0)))
                limits = tuple((lo - rest_bend, hi - rest_bend) for lo, hi in limits)
        specs.append(JointSpec(name, kind, parent, tuple(c), axes, limits))  # type: ignore[arg-type]
    skeleton = build_skeleton(specs)
    order = [names.index(n) for n in skeleton.names]
    W = W[:, order]
    full = SkinnedMesh(V, F, W)

    Vd, Fd = decimate(V, F, TARGET_DECIMATED_VERTICES)
    if signed_volume(Vd, Fd) < 0:
        Fd = Fd[:, ::-1]
    _, nearest = cKDTree(V).query(Vd)
    decimated = SkinnedMesh(Vd, Fd, W[nearest])

    meta = {
        "source": "MakeHuman/MPFB base mesh (3dobjs/base.obj, group 'body') with the "
        "rigs/standard/rig.cmu_mb.json rig and weights, converted by tools/convert_makehuman.py",
        "licence": "CC0 1.0 (the MakeHuman assets); see LICENSE.default_human.md",
        "rest_pose": "the rig's rest pose: the A-pose of the MakeHuman base mesh",
        "folded_bones": FOLD,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    save_model(
        args.out / "default_human.json",
        "default_human",
        skeleton,
        {"full": full, "decimated": decimated},
        default_mesh="decimated",
        meta=meta,
    )
    print(f"full: {V.shape[0]} vertices, {F.shape[0]} triangles")
    print(f"decimated: {Vd.shape[0]} vertices, {Fd.shape[0]} triangles")
    print(
        f"height: {V[:, 2].max() - V[:, 2].min():.3f} m; {skeleton.n_joints} joints, {skeleton.n_dof} DoF"
    )


if __name__ == "__main__":
    main()
