"""The articulated, skinned body model (the paper's Section 3.3 and 3.4)."""

from twistcap.body.baseline import RevoluteVariant, three_revolute_variant
from twistcap.body.default import DEFAULT_MODEL_PATH, load_default_human
from twistcap.body.jacobian import point_jacobian, skinned_point_jacobian
from twistcap.body.kinematics import Kinematics, apply_update, forward_kinematics
from twistcap.body.model import BodyModel
from twistcap.body.model_file import ModelFileError, load_model, save_model
from twistcap.body.pose import Pose
from twistcap.body.skeleton import (
    DOF,
    JointKind,
    JointSpec,
    Skeleton,
    SkeletonError,
    build_skeleton,
)
from twistcap.body.skinning import SkinnedMesh, skin_vertices

__all__ = [
    "DEFAULT_MODEL_PATH",
    "DOF",
    "BodyModel",
    "JointKind",
    "JointSpec",
    "Kinematics",
    "ModelFileError",
    "Pose",
    "RevoluteVariant",
    "Skeleton",
    "SkeletonError",
    "SkinnedMesh",
    "apply_update",
    "build_skeleton",
    "forward_kinematics",
    "load_default_human",
    "load_model",
    "point_jacobian",
    "save_model",
    "skin_vertices",
    "skinned_point_jacobian",
    "three_revolute_variant",
]
