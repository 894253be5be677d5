"""Camera rigs as OpenCV-style JSON.

::

    {"cameras": [
        {"name": "cam00", "width": 1000, "height": 1000,
         "K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]],
         "dist": [k1, k2, p1, p2, k3],
         "R": [[...], [...], [...]],      # world-to-camera rotation, or "rvec": [3] (Rodrigues)
         "t": [tx, ty, tz]}               # world-to-camera translation, metres: x_cam = R X + t
    ]}

Errors name the file, the camera and the field.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from twistcap import lie
from twistcap.camera import Camera, CameraRig
from twistcap.textfiles import read_json


def number_field(table: dict[str, Any], key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    """``table[key]`` as a finite float array of ``shape``, or a ``ValueError`` naming
    ``where`` and the key (shared by the readers of JSON and TOML calibrations)."""
    if key not in table:
        raise ValueError(f"{where}: missing {key!r}")
    try:
        a = np.asarray(table[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key!r} must hold numbers") from None
    if a.shape != shape:
        raise ValueError(f"{where}: {key!r} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: {key!r} holds NaN or infinite values")
    return a


def rig_from_dict(data: dict[str, Any], where: str = "<calibration>") -> CameraRig:
    """A rig from the JSON structure of the module docstring."""
    cams = data.get("cameras") if isinstance(data, dict) else None
    if not isinstance(cams, list) or not cams:
        raise ValueError(f"{where}: expected a non-empty list under 'cameras'")
    out = []
    for i, cam in enumerate(cams):
        name = str(cam.get("name", f"cam{i:02d}")) if isinstance(cam, dict) else f"#{i}"
        w = f"{where}: camera {name!r}"
        if not isinstance(cam, dict):
            raise ValueError(f"{w}: expected an object")
        K = number_field(cam, "K", (3, 3), w)
        dist = np.asarray(cam.get("dist", [0.0] * 5), dtype=np.float64).ravel()
        if "R" in cam:
            R = number_field(cam, "R", (3, 3), w)
        elif "rvec" in cam:
            R = lie.so3_exp(number_field(cam, "rvec", (3,), w))
        else:
            raise ValueError(f"{w}: needs 'R' (3x3) or 'rvec' (3)")
        t = number_field(cam, "t", (3,), w)
        try:
            width, height = int(cam["width"]), int(cam["height"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{w}: needs integer 'width' and 'height'") from None
        try:
            out.append(Camera(name, K, dist, R, t, width, height))
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None
    try:
        return CameraRig(tuple(out))
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def rig_to_dict(rig: CameraRig) -> dict[str, Any]:
    return {
        "cameras": [
            {
                "name": c.name,
                "width": c.width,
                "height": c.height,
                "K": c.K.tolist(),
                "dist": c.dist.tolist(),
                "R": c.R_cam_world.tolist(),
                "t": c.t_cam_world.tolist(),
            }
            for c in rig
        ]
    }


def load_rig_json(path: str | Path) -> CameraRig:
    return rig_from_dict(read_json(path, "calibration file"), str(path))


def save_rig_json(path: str | Path, rig: CameraRig) -> None:
    Path(path).write_text(json.dumps(rig_to_dict(rig), indent=1) + "\n")
