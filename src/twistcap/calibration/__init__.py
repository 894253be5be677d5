"""Calibration files: readers and writers of camera rigs, one module per format, and
:func:`load_calibration`, which detects the format from the file."""

from __future__ import annotations

from pathlib import Path

from twistcap.calibration.easymocap import load_easymocap, save_easymocap
from twistcap.calibration.opencv_json import (
    load_rig_json,
    rig_from_dict,
    rig_to_dict,
    save_rig_json,
)
from twistcap.calibration.qualisys import load_qualisys
from twistcap.calibration.toml_anipose import load_toml_calibration, save_toml_calibration
from twistcap.camera import CameraRig

FORMATS = {
    "opencv-json": load_rig_json,
    "qualisys": load_qualisys,
    "toml": load_toml_calibration,
    "easymocap": load_easymocap,
}
WRITERS = {"opencv-json": save_rig_json, "toml": save_toml_calibration, "easymocap": save_easymocap}


def detect_format(path: str | Path) -> str:
    """The format of a calibration from the file's first bytes: ``"opencv-json"``,
    ``"qualisys"`` (XML), ``"toml"`` (Pose2Sim / Anipose) or ``"easymocap"`` (a folder with
    ``intri.yml``, or that file)."""
    p = Path(path)
    if p.is_dir() or p.name in ("intri.yml", "extri.yml"):
        if (p if p.is_dir() else p.parent).joinpath("intri.yml").exists():
            return "easymocap"
    try:
        data = p.read_bytes()[:4096]
    except (FileNotFoundError, IsADirectoryError):
        raise ValueError(f"{p}: calibration file not found") from None
    head = data.lstrip()
    if head.startswith(b"{"):
        return "opencv-json"
    if head.startswith(b"<") and b"<calibration" in data:
        return "qualisys"
    if b"matrix" in data and (head.startswith(b"[") or b"\n[" in data):
        return "toml"
    raise ValueError(f"{p}: unknown calibration format (known: {sorted(FORMATS)})")


def save_calibration(path: str | Path, rig: CameraRig, fmt: str) -> None:
    """Write ``rig`` in ``fmt`` (``opencv-json``, ``toml`` or ``easymocap``: a folder)."""
    if fmt not in WRITERS:
        raise ValueError(f"cannot write calibration format {fmt!r} (writable: {sorted(WRITERS)})")
    WRITERS[fmt](path, rig)


def load_calibration(
    path: str | Path,
    fmt: str | None = None,
    image_sizes: dict[str, tuple[int, int]] | None = None,
) -> CameraRig:
    """The rig of a calibration file in ``fmt`` (detected when ``None``). ``image_sizes``
    (camera name -> (width, height)) supplies the sizes EasyMocap files may lack."""
    fmt = fmt or detect_format(path)
    if fmt not in FORMATS:
        raise ValueError(f"unknown calibration format {fmt!r} (known: {sorted(FORMATS)})")
    if fmt == "easymocap":
        return load_easymocap(path, image_sizes)
    return FORMATS[fmt](path)


__all__ = [
    "FORMATS",
    "WRITERS",
    "detect_format",
    "load_calibration",
    "load_easymocap",
    "load_qualisys",
    "load_rig_json",
    "load_toml_calibration",
    "rig_from_dict",
    "rig_to_dict",
    "save_calibration",
    "save_easymocap",
    "save_rig_json",
    "save_toml_calibration",
]
