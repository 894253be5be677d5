"""Pose2Sim / Anipose calibrations (TOML): one ``[cam_N]`` table per camera with ``name``,
``size = [width, height]``, ``matrix`` (3x3 K), ``distortions`` (k1, k2, p1, p2[, k3]),
``rotation`` (Rodrigues vector, world to camera) and ``translation`` (world to camera, in the
file's units: metres for Pose2Sim; pass ``units_per_metre=1000`` for a file in millimetres).
Other tables (``[metadata]``) are ignored; ``fisheye = true`` is refused (not supported).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twistcap import lie
from twistcap.calibration.opencv_json import number_field
from twistcap.camera import Camera, CameraRig
from twistcap.textfiles import read_toml


def load_toml_calibration(path: str | Path, units_per_metre: float = 1.0) -> CameraRig:
    """The rig of a Pose2Sim / Anipose TOML calibration (see the module docstring)."""
    p = Path(path)
    data = read_toml(p, "calibration file")
    tables = [(k, v) for k, v in data.items() if isinstance(v, dict) and "matrix" in v]
    if not tables:
        raise ValueError(f"{p}: no camera tables (with 'matrix') in this TOML file")
    cams = []
    for key, t in tables:
        name = str(t.get("name", key))
        where = f"{p}: [{key}]"
        if t.get("fisheye", False):
            raise ValueError(f"{where}: fisheye cameras are not supported")
        w, h = number_field(t, "size", (2,), where)
        dist = np.asarray(t.get("distortions", [0.0] * 4), dtype=np.float64).ravel()
        if dist.size not in (4, 5):
            raise ValueError(f"{where}: 'distortions' must hold 4 or 5 values")
        R = lie.so3_exp(number_field(t, "rotation", (3,), where))
        tr = number_field(t, "translation", (3,), where) / units_per_metre
        K = number_field(t, "matrix", (3, 3), where)
        try:
            cams.append(Camera(name, K, dist, R, tr, round(w), round(h)))
        except ValueError as e:
            raise ValueError(f"{p}: {e}") from None
    return CameraRig(tuple(cams))


def toml_calibration_text(rig: CameraRig) -> str:
    """The rig as Pose2Sim / Anipose TOML (metres)."""

    def vec(a: np.ndarray) -> str:
        return "[ " + ", ".join(repr(float(x)) for x in np.ravel(a)) + ",]"

    out = []
    for i, c in enumerate(rig):
        out += [
            f"[cam_{i + 1:02d}]",
            f'name = "{c.name}"',
            f"size = [ {float(c.width)}, {float(c.height)},]",
            "matrix = [ " + ", ".join(vec(row) for row in c.K) + ",]",
            f"distortions = {vec(c.dist[:4] if c.dist[4] == 0 else c.dist)}",
            f"rotation = {vec(lie.so3_log(c.R_cam_world))}",
            f"translation = {vec(c.t_cam_world)}",
            "fisheye = false",
            "",
        ]
    out += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    return "\n".join(out)


def save_toml_calibration(path: str | Path, rig: CameraRig) -> None:
    Path(path).write_text(toml_calibration_text(rig))
