"""Qualisys calibrations (``.qca.txt``, XML): one ``<camera>`` per camera.

Conventions (of QTM's export, checked on the Pose2Sim demo recording):

* ``intrinsic``: focal lengths, principal point and skew are in 1/64 pixel; the principal point
  is relative to the sensor, so the ``fov_video`` left/top offsets are subtracted; the image is
  ``right - left + 1`` by ``bottom - top + 1`` pixels. Distortion: ``radialDistortion1/2/3`` and
  ``tangentalDistortion1/2`` [sic] become OpenCV's ``(k1, k2, p1, p2, k3)``.
* ``transform``: ``x, y, z`` is the camera centre in the world, millimetres; ``r11 .. r33`` read
  row by row are the world-to-camera rotation of a camera whose y and z axes point up and
  backwards, so OpenCV's is ``R = diag(1, -1, -1) R_qualisys`` and ``t = -R centre`` (metres).
* The camera's name is its ``serial``.

Errors name the file and the camera.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from twistcap.camera import Camera, CameraRig

FLIP_YZ = np.diag([1.0, -1.0, -1.0])


def _float(el: ET.Element, key: str, where: str) -> float:
    v = el.get(key)
    if v is None:
        raise ValueError(f"{where}: <{el.tag}> has no {key!r}")
    try:
        x = float(v)
    except ValueError:
        raise ValueError(f"{where}: <{el.tag}> {key}={v!r} is not a number") from None
    if not math.isfinite(x):
        raise ValueError(f"{where}: <{el.tag}> {key}={v!r} is not a finite number")
    return x


def load_qualisys(path: str | Path) -> CameraRig:
    """The rig of a Qualisys ``.qca.txt`` calibration (see the module docstring)."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise ValueError(f"{p}: calibration file not found") from None
    except ET.ParseError as e:
        raise ValueError(f"{p}: not a Qualisys calibration (XML: {e})") from None
    cams = root.findall("./cameras/camera")
    if root.tag != "calibration" or not cams:
        raise ValueError(f"{p}: not a Qualisys calibration (no <calibration><cameras><camera>)")
    out = []
    for i, cam in enumerate(cams):
        name = cam.get("serial") or f"camera{i + 1}"
        where = f"{p}: camera {name!r}"
        fov, tr, intr = cam.find("fov_video"), cam.find("transform"), cam.find("intrinsic")
        if fov is None or tr is None or intr is None:
            raise ValueError(f"{where}: needs <fov_video>, <transform> and <intrinsic>")
        left, top = _float(fov, "left", where), _float(fov, "top", where)
        width = int(_float(fov, "right", where) - left + 1)
        height = int(_float(fov, "bottom", where) - top + 1)
        fx = _float(intr, "focalLengthU", where) / 64.0
        fy = _float(intr, "focalLengthV", where) / 64.0
        cx = _float(intr, "centerPointU", where) / 64.0 - left
        cy = _float(intr, "centerPointV", where) / 64.0 - top
        skew = float(intr.get("skew", "0")) / 64.0
        K = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        dist = [
            float(intr.get(k, "0"))
            for k in ("radialDistortion1", "radialDistortion2", "tangentalDistortion1",
                      "tangentalDistortion2", "radialDistortion3")
        ]  # fmt: skip
        Rq = np.array([[_float(tr, f"r{a}{b}", where) for b in "123"] for a in "123"])
        centre = np.array([_float(tr, k, where) for k in "xyz"]) / 1000.0
        R = FLIP_YZ @ Rq
        try:
            out.append(Camera(name, K, dist, R, -R @ centre, width, height))
        except ValueError as e:
            raise ValueError(f"{p}: {e}") from None
    return CameraRig(tuple(out))
