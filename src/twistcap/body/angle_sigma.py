"""How well each anatomical angle is determined: the solver's parameter covariance propagated
through the decomposition.

A frame's fit minimises ``sum_i w_i |r_i|^2`` over the pose update ``Delta``; with ``A^T A`` the
weighted normal matrix at the final pose and ``s^2`` the residual variance per scalar residual,
the update's covariance is ``s^2 (A^T A)^-1`` (:func:`parameter_covariance`). An angle ``f`` of
the pose then has variance ``J Sigma J^T``, ``J = df/dDelta`` taken by central differences in the
solver's own parametrisation (:func:`twistcap.body.kinematics.apply_update`) and, for a model
that is not the ball-joint one, through its conversion to it. Each angle depends on few
parameters (its own joint's), so the differences perturb many parameters at once, grouped so
that no two of a group move the same angle.

Directions the constraints do not determine get a very large variance rather than an infinite
one, and every angle's sigma is capped at ``SIGMA_CAP_DEG`` (a value that says "undetermined").
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from twistcap.body.anatomy import Anatomy
from twistcap.body.kinematics import apply_update
from twistcap.body.pose import Pose
from twistcap.body.skeleton import Skeleton

Array = NDArray[np.float64]

SIGMA_CAP_DEG = 180.0  # an angle this uncertain is undetermined
SIGMA_CAP_M = 10.0  # a translation this uncertain is undetermined
EIGEN_FLOOR = 1e-12  # eigenvalues of A^T A below this times the largest count as this
STEP = 1e-6  # the central differences' step (radians, metres)


def parameter_covariance(AtA: Array, weighted_sse: float, n_residuals: int) -> Array:
    """``(P, P)`` ``s^2 (A^T A)^-1`` with ``s^2 = weighted_sse / (n_residuals - P)``;
    undetermined directions get ``1 / (EIGEN_FLOOR * max eigenvalue)``, and with no more
    residuals than parameters (no estimate of ``s^2``) every direction is undetermined."""
    P = AtA.shape[0]
    if n_residuals <= P:
        return np.eye(P) / EIGEN_FLOOR
    s2 = weighted_sse / (n_residuals - P)
    lam, V = np.linalg.eigh(0.5 * (AtA + AtA.T))
    top = max(float(lam.max()), 1e-300)
    inv = 1.0 / np.maximum(lam, EIGEN_FLOOR * top)
    return s2 * (V * inv) @ V.T


class AngleSigma:
    """1-sigma of every angle of ``anatomy`` for poses of ``skeleton`` (the tracked model),
    made ball-joint poses by ``to_ball``."""

    def __init__(self, anatomy: Anatomy, skeleton: Skeleton,
                 to_ball: Callable[[Pose], Pose] = lambda p: p) -> None:  # fmt: skip
        self.anatomy, self.skeleton, self.to_ball = anatomy, skeleton, to_ball
        self.depends = self._sparsity()  # (A, P) bool: angle a moves with parameter p
        self.groups = _colour(self.depends)

    def _values(self, pose: Pose) -> Array:
        return self.anatomy.angles([self.to_ball(pose)])[0][0]

    def _differences(self, pose: Pose, delta: Array) -> Array:
        """``(A,)`` central difference of every angle along ``delta`` (over its step)."""
        up = self._values(apply_update(self.skeleton, pose, STEP * delta))
        down = self._values(apply_update(self.skeleton, pose, -STEP * delta))
        d = up - down
        deg = np.array([u == "deg" for u in self.anatomy.units])
        d[deg] = 180.0 - np.mod(180.0 - d[deg], 360.0)  # across the +-180 seam
        return d / (2 * STEP)

    def _sparsity(self) -> Array:
        """Which angle moves with which parameter, at a generic pose (every joint turned)."""
        rng = np.random.default_rng(0)
        sk = self.skeleton
        pose = apply_update(sk, Pose.identity(sk), rng.normal(0.0, 0.3, sk.n_dof))
        cols = [self._differences(pose, np.eye(sk.n_dof)[p]) for p in range(sk.n_dof)]
        return np.abs(np.array(cols).T) > 1e-9

    def jacobian(self, pose: Pose) -> Array:
        """``(A, P)`` the angles' derivatives with respect to the solver's update at ``pose``."""
        J = np.zeros(self.depends.shape)
        for group in self.groups:
            delta = np.zeros(self.skeleton.n_dof)
            delta[group] = 1.0
            d = self._differences(pose, delta)
            for p in group:
                J[self.depends[:, p], p] = d[self.depends[:, p]]
        return J

    @property
    def caps(self) -> Array:
        """``(A,)`` the sigma of an undetermined angle (and translation)."""
        return np.where(np.array(self.anatomy.units) == "deg", SIGMA_CAP_DEG, SIGMA_CAP_M)

    def sigmas(self, pose: Pose, covariance: Array | None) -> Array:
        """``(A,)`` 1-sigma of every angle (degrees; metres for translations), capped; all
        capped without a covariance (a frame without a fit)."""
        if covariance is None:
            return self.caps
        J = self.jacobian(pose)
        var = np.einsum("ap,pq,aq->a", J, covariance, J)
        return np.minimum(np.sqrt(np.maximum(var, 0.0)), self.caps)


def _colour(depends: NDArray[np.bool_]) -> list[list[int]]:
    """Parameters in groups such that no angle depends on two of one group (greedy)."""
    groups: list[list[int]] = []
    used: list[NDArray[np.bool_]] = []  # per group, the angles its parameters move
    for p in range(depends.shape[1]):
        rows = depends[:, p]
        for g, mask in enumerate(used):
            if not np.any(mask & rows):
                groups[g].append(p)
                used[g] = mask | rows
                break
        else:
            groups.append([p])
            used.append(rows.copy())
    return groups
