"""Pose estimation from 2D-3D correspondences by Plücker lines (the paper's Sections 3.2-3.4)."""

from twistcap.solve.constraints import (
    CorrespondenceError,
    LineConstraints,
    ModelPoints,
    lines_from_pixels,
    lines_through_points,
    pixel_rays,
)
from twistcap.solve.covariance import pose_covariance
from twistcap.solve.solver import SolveResult, SolverOptions, solve_pose
from twistcap.solve.system import dense_system, normal_equations, segment_forms

__all__ = [
    "CorrespondenceError",
    "LineConstraints",
    "ModelPoints",
    "SolveResult",
    "SolverOptions",
    "dense_system",
    "lines_from_pixels",
    "lines_through_points",
    "normal_equations",
    "pixel_rays",
    "pose_covariance",
    "segment_forms",
    "solve_pose",
]
