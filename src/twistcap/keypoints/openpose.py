"""OpenPose-format keypoint files, the common interchange format of 2D detectors.

One JSON file per camera and frame, ``{"people": [{"pose_keypoints_2d": [x0, y0, c0, x1, ...]},
...]}``, BODY_25 order (:data:`twistcap.keypoints.sets.OPENPOSE_BODY25`), pixels of the image
(OpenPose, RTMPose exporters and Pose2Sim write this). A keypoint with confidence 0 was not
detected. When a file lists several people, the one whose confident keypoints span the largest
box is taken (the subject is usually the nearest person; the others are in the background).
"""

from __future__ import annotations

import glob

import numpy as np
from numpy.typing import NDArray

from twistcap.camera import CameraRig
from twistcap.keypoints.sets import OPENPOSE_BODY25, KeypointSet, no_detection
from twistcap.textfiles import natural_key, read_json

Array = NDArray[np.float64]


class KeypointFileError(ValueError):
    """A keypoint file that cannot be used; the message names the file."""


# an entry of "people" is a person with this many keypoints of this confidence (Pose2Sim's
# default likelihood threshold); fewer is a stray detection
MIN_PERSON_KEYPOINTS = 4
MIN_PERSON_CONFIDENCE = 0.3


def read_openpose_people(path: str, kset: KeypointSet = OPENPOSE_BODY25) -> list[Array]:
    """Every person's keypoints ``(K, 3)`` (x, y, confidence; NaN pixels where confidence is 0)
    in one OpenPose JSON file, as listed."""
    data = read_json(path, "OpenPose keypoint file", KeypointFileError)
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise KeypointFileError(f"{path}: expected an object with a list 'people'")
    K = len(kset)
    out = []
    for i, person in enumerate(people):
        flat = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(flat, list):
            raise KeypointFileError(f"{path}: people[{i}] has no list 'pose_keypoints_2d'")
        try:
            a = np.asarray(flat, dtype=np.float64)
        except (TypeError, ValueError):
            raise KeypointFileError(
                f"{path}: people[{i}].pose_keypoints_2d holds non-numbers"
            ) from None
        if a.size != 3 * K:
            raise KeypointFileError(
                f"{path}: people[{i}].pose_keypoints_2d has {a.size} numbers, {kset.name} needs "
                f"{3 * K} (x, y, confidence for {K} keypoints)"
            )
        kp = a.reshape(K, 3).copy()
        if not np.all(np.isfinite(kp)) or np.any(kp[:, 2] < 0) or np.any(kp[:, 2] > 1):
            raise KeypointFileError(
                f"{path}: people[{i}] has a non-finite number or a confidence outside [0, 1]"
            )
        kp[kp[:, 2] == 0, :2] = np.nan
        out.append(kp)
    return out


def _box_area(kp: Array) -> float:
    seen = kp[kp[:, 2] > 0]
    return float(np.prod(np.ptp(seen[:, :2], axis=0))) if len(seen) >= 2 else 0.0


def read_openpose_json(path: str, kset: KeypointSet = OPENPOSE_BODY25) -> Array:
    """The subject's keypoints ``(K, 3)`` (x, y, confidence) from one OpenPose JSON file;
    confidence 0 and NaN pixels where nothing was detected (also when nobody is in the file)."""
    people = read_openpose_people(path, kset)
    return max(people, key=_box_area) if people else no_detection(len(kset))


class OpenPoseFolders:
    """Per-camera OpenPose JSON files (one glob per camera, natural order), one file per frame
    of the input, read lazily; ``keypoints(k)`` is frame ``frames[k]`` in every camera."""

    keypoint_set: KeypointSet = OPENPOSE_BODY25

    def __init__(self, rig: CameraRig, patterns: dict[str, str], frames: list[int]) -> None:
        missing = [c for c in rig.names if c not in patterns]
        if missing:
            raise KeypointFileError(f"no keypoint files for camera(s) {missing}")
        self.rig = rig
        self.frames = list(frames)
        self.files = {c: sorted(glob.glob(patterns[c]), key=natural_key) for c in rig.names}
        need = max(self.frames) + 1
        short = {c: len(f) for c, f in self.files.items() if len(f) < need}
        if short:
            detail = ", ".join(f"{c}: {n} ({patterns[c]!r})" for c, n in short.items())
            raise KeypointFileError(
                f"the input has frames up to {need - 1}, but there are fewer keypoint files: {detail}"
            )

    def people(self, k: int) -> NDArray[np.int64]:
        """``(C,)`` how many people frame ``k``'s file lists per camera (each with at least
        :data:`MIN_PERSON_KEYPOINTS` keypoints of :data:`MIN_PERSON_CONFIDENCE`)."""
        return np.array([sum(int((p[:, 2] >= MIN_PERSON_CONFIDENCE).sum()) >= MIN_PERSON_KEYPOINTS for p in
                             read_openpose_people(self.files[c][self.frames[k]], self.keypoint_set))
                         for c in self.rig.names])  # fmt: skip

    def keypoints(self, k: int) -> Array:
        return np.stack(
            [
                read_openpose_json(self.files[c][self.frames[k]], self.keypoint_set)
                for c in self.rig.names
            ]
        )
