"""Ground truth of a sequence (the studio's, or true joint centres from a CSV file) and the errors
measured against it: joint position errors and segment rotation errors."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twistcap import lie

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GroundTruth:
    """Per-frame truth: ``joints_world`` ``(N, J, 3)`` metres and ``rotations_world``
    ``(N, J, 3, 3)`` segment rotations from the rest pose, in a model's joint order; ``angles``
    ``(N, A)`` the true pose's anatomical angles (:mod:`twistcap.body.anatomy`) when known."""

    joints_world: Array
    rotations_world: Array | None  # None: positions only
    angles: Array | None = None


def joint_errors_mm(estimated: ArrayLike, truth: ArrayLike) -> Array:
    """``(N, J)`` distances in millimetres between estimated and true joint positions
    ``(N, J, 3)`` (metres)."""
    e = np.asarray(estimated, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    if e.shape != t.shape or e.shape[-1] != 3:
        raise ValueError(
            f"joint arrays must have equal shapes (N, J, 3), got {e.shape} and {t.shape}"
        )
    return 1000.0 * np.linalg.norm(e - t, axis=-1)


def rotation_errors_deg(estimated: ArrayLike, truth: ArrayLike) -> Array:
    """``(...)`` geodesic angles in degrees between rotation matrices ``(..., 3, 3)``."""
    Re = np.asarray(estimated, dtype=np.float64)
    Rt = np.asarray(truth, dtype=np.float64)
    return np.degrees(np.linalg.norm(lie.so3_log(np.swapaxes(Re, -1, -2) @ Rt), axis=-1))


def angle_errors(estimated: Array, truth: Array, units: Sequence[str]) -> Array:
    """``(..., A)`` estimated minus true angles, degrees wrapped to (-180, 180] (metres as
    they are for the translations)."""
    d = np.asarray(estimated, dtype=np.float64) - np.asarray(truth, dtype=np.float64)
    deg = np.array([u == "deg" for u in units])
    d[..., deg] = 180.0 - np.mod(180.0 - d[..., deg], 360.0)
    return d


def read_joints_csv(path: str | Path, names: Sequence[str], frames: Sequence[int]) -> GroundTruth:
    """True joint centres of the input frames ``frames`` from a file in ``joints.csv``'s format
    (``frame,joint,x,y,z``, metres), in the order of ``names``; ``ValueError`` naming the file,
    and the line or the first frame and joint it lacks."""
    p = Path(path)
    rows: dict[int, dict[str, list[float]]] = {}
    try:
        with open(p, newline="") as f:
            for line, r in enumerate(csv.DictReader(f), start=2):
                try:
                    xyz = [float(r["x"]), float(r["y"]), float(r["z"])]
                    rows.setdefault(int(r["frame"]), {})[r["joint"]] = xyz
                except (KeyError, TypeError, ValueError):
                    raise ValueError(
                        f"{p}: line {line}: expected columns frame,joint,x,y,z with numbers"
                    ) from None
                if not all(np.isfinite(xyz)):
                    raise ValueError(f"{p}: line {line}: x, y, z must be finite, got {xyz}")
    except FileNotFoundError:
        raise ValueError(f"{p}: ground-truth file not found") from None
    missing = [(k, n) for k in frames for n in names if n not in rows.get(k, {})]
    if missing:
        k, n = missing[0]
        raise ValueError(f"{p}: no row for frame {k}, joint {n!r} ({len(missing)} rows missing)")
    return GroundTruth(np.array([[rows[k][n] for n in names] for k in frames]), None)
