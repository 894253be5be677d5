"""Accuracy metrics against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twistcap.track.metrics import joint_errors_mm, mpjpe_mm, rotation_errors_deg, silhouette_iou


def test_joint_errors_and_mpjpe(rng):
    gt = rng.normal(size=(5, 16, 3))
    off = rng.normal(size=(5, 16, 3))
    off *= 0.01 / np.linalg.norm(off, axis=-1, keepdims=True)  # every joint 10 mm off
    np.testing.assert_allclose(joint_errors_mm(gt + off, gt), 10.0, rtol=1e-12)
    assert mpjpe_mm(gt + off, gt) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="equal shapes"):
        joint_errors_mm(gt[:, :3], gt)


def test_rotation_errors_match_scipy(rng):
    a = Rotation.random(20, random_state=1)
    b = Rotation.random(20, random_state=2)
    expected = np.degrees((a.inv() * b).magnitude())
    np.testing.assert_allclose(
        rotation_errors_deg(a.as_matrix(), b.as_matrix()), expected, atol=1e-9
    )


def test_iou():
    a = np.zeros((10, 10), bool)
    b = np.zeros((10, 10), bool)
    a[:, :6] = True
    b[:, 4:] = True
    assert silhouette_iou(a, b) == pytest.approx(20 / 100)
    assert silhouette_iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0
