"""The covariance of a fitted pose from the final normal equations of its fit."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from twistcap.body.angle_sigma import parameter_covariance
from twistcap.body.kinematics import forward_kinematics
from twistcap.body.pose import Pose
from twistcap.body.skeleton import Skeleton
from twistcap.solve.constraints import LineConstraints
from twistcap.solve.system import normal_equations

Array = NDArray[np.float64]


def pose_covariance(skeleton: Skeleton, pose: Pose, lines: LineConstraints) -> Array:
    """``(P, P)`` the covariance of ``pose`` in the solver's update parameters: ``s^2
    (A^T A)^-1`` at ``pose``, ``s^2`` the weighted squared distances to ``lines`` over their
    scalar residuals less ``P`` (two per line, one per tangent plane; weighted constraints
    only)."""
    ne = normal_equations(skeleton, forward_kinematics(skeleton, pose), lines)
    w = lines.weights
    planes = np.any(lines.tangents() != 0.0, axis=1)
    n_residuals = int(np.sum(np.where(planes, 1, 2)[w > 0]))
    return parameter_covariance(ne.AtA, float(np.sum(w * ne.distances**2)), n_residuals)
