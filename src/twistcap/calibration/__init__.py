"""Calibration files: readers and writers of camera rigs, one module per format, and
:func:`load_calibration`, which detects the format from the file."""

from __future__ import annotations

from pathlib import Path

from twistcap.calibration.opencv_json import (
    load_rig_json,
    rig_from_dict,
    rig_to_dict,
    save_rig_json,
)
from twistcap.calibration.qualisys import load_qualisys
from twistcap.camera import CameraRig

FORMATS = {"opencv-json": load_rig_json, "qualisys": load_qualisys}


def detect_format(path: str | Path) -> str:
    """``"opencv-json"`` or ``"qualisys"`` from the file's first bytes."""
    p = Path(path)
    try:
        head = p.read_bytes()[:512].lstrip()
    except FileNotFoundError:
        raise ValueError(f"{p}: calibration file not found") from None
    if head.startswith(b"{"):
        return "opencv-json"
    if head.startswith(b"<") and b"<calibration" in p.read_bytes()[:4096]:
        return "qualisys"
    raise ValueError(f"{p}: unknown calibration format (known: {sorted(FORMATS)})")


def load_calibration(path: str | Path, fmt: str | None = None) -> CameraRig:
    """The rig of a calibration file in ``fmt`` (detected when ``None``)."""
    fmt = fmt or detect_format(path)
    if fmt not in FORMATS:
        raise ValueError(f"unknown calibration format {fmt!r} (known: {sorted(FORMATS)})")
    return FORMATS[fmt](path)


__all__ = [
    "FORMATS",
    "detect_format",
    "load_calibration",
    "load_qualisys",
    "load_rig_json",
    "rig_from_dict",
    "rig_to_dict",
    "save_rig_json",
]
