"""Every person in a view (``twistcap people``) on the recording: per camera frame, the search
for every person (the whole image, then tiles with the found people painted over) beside one
MediaPipe inference on the whole image (the one-person segmentation's cost, measured on the same
images in the same run), and the grouping of one frame's detections across the four views."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2

RECORDING = Path(__file__).parents[1] / "examples" / "pose2sim-demo"
FRAMES = (0, 40, 80)


def bench_people(report: Callable[..., None], measure: Callable[..., tuple[float, float]]) -> None:
    from twistcap.keypoints.mediapipe_pose import MediaPipePose, mediapipe_available

    if not mediapipe_available():
        print("people benchmarks skipped: the video extra (mediapipe) is not installed")
        return
    from twistcap.app.inputs import open_calibration
    from twistcap.config import load_config
    from twistcap.keypoints.people import associate
    from twistcap.keypoints.people_detect import PeopleDetector, tile_origins

    cfg = load_config(RECORDING / "track.toml")
    rig, _ = open_calibration(cfg, "bench")
    images = []
    for cam in rig.names:
        video = cv2.VideoCapture(cfg.input.cameras[cam].video)
        for f in FRAMES:
            video.set(cv2.CAP_PROP_POS_FRAMES, f)
            ok, image = video.read()
            assert ok, (cam, f)
            images.append(image)
        video.release()
    one, every = MediaPipePose(still=True), PeopleDetector()
    try:
        b_one, _ = measure(lambda: [one.process(im) for im in images], repeat=3)
        best, med = measure(lambda: [every.detect(im) for im in images], repeat=3)
        found = [every.detect(im) for im in images]
    finally:
        one.close()
        every.close()
    n = len(images)
    H, W = images[0].shape[:2]
    report(f"every person in a view, recording {W}x{H}, per camera frame", best / n, med / n,
           baseline=b_one / n,
           note=f"baseline: one MediaPipe inference on the whole image; {len(tile_origins(H, W))} "
           f"tiles; {sum(map(len, found)) / n:.1f} people found per view")  # fmt: skip
    per_frame = [[found[c * len(FRAMES) + k] for c in range(len(rig))] for k in range(len(FRAMES))]
    kps = [[[d.keypoints for d in dets] for dets in frame] for frame in per_frame]
    best, med = measure(lambda: [associate(rig, k) for k in kps], repeat=5)
    report(f"people grouped across the {len(rig)} views, per frame", best / len(FRAMES),
           med / len(FRAMES))  # fmt: skip
