"""Calibration files: readers and writers of camera rigs, one module per format."""

from twistcap.calibration.opencv_json import (
    load_rig_json,
    rig_from_dict,
    rig_to_dict,
    save_rig_json,
)

__all__ = ["load_rig_json", "rig_from_dict", "rig_to_dict", "save_rig_json"]
