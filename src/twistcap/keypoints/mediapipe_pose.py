"""Person segmentation and 33 body landmarks per image from MediaPipe Pose (the ``video`` extra).

MediaPipe 0.10.14's legacy pose solution carries its models inside the wheel, so it runs offline.
One :class:`MediaPipePose` per camera: in video mode (``smooth=True``) it tracks the person from
frame to frame and must see the camera's frames in order; :meth:`reset` starts over (the source
does that whenever it jumps). It follows one person, the one it detects first, so a second person
in the background of a view is left out of the mask as long as the tracked one stays in view.

The mask is MediaPipe's segmentation probability above ``mask_threshold``, cleaned as the
background-subtraction masks are (:func:`twistcap.silhouette.masks.clean_mask`). Landmarks are
pixels in the image's coordinates (pixel (0, 0) is the centre of the top-left pixel) with
MediaPipe's visibility as confidence; a landmark outside the image gets confidence 0.
"""

from __future__ import annotations

import contextlib
import functools
import os
import warnings
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.keypoints.sets import MEDIAPIPE_POSE, no_detection
from twistcap.native import native_output_silenced
from twistcap.silhouette.masks import clean_mask

Image = NDArray[np.uint8]
Mask = NDArray[np.bool_]
Array = NDArray[np.float64]

INSTALL_HINT = "person segmentation needs the video extra: pip install 'twistcap[video]'"


def mediapipe_available() -> bool:
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        return False
    return True


def _import_pose_solution() -> Any:
    os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ logging: errors only
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        # TensorFlow Lite's and absl's notices precede absl's own log set-up: silenced
        with native_output_silenced(2), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from mediapipe.python.solutions import pose
    except ImportError as e:
        raise RuntimeError(f"{INSTALL_HINT} ({e})") from None
    return pose


# The threads of the pool each MediaPipe graph schedules its nodes on (None: MediaPipe's
# default, up to one per core). A batch worker owns one core and sets 1 (:func:`graph_threads`).
# A module global, not a context variable: the read-ahead thread makes the detectors, and
# threads do not inherit a context; one worker process runs one trial at a time.
_graph_threads: int | None = None


@contextlib.contextmanager
def graph_threads(n: int) -> Iterator[None]:
    """The graphs made inside schedule their nodes on ``n`` threads, for a process that owns
    ``n`` cores. (Their models' XNNPACK pools are one thread already, MediaPipe's default off
    mobile platforms.)"""
    global _graph_threads
    if n < 1:
        raise ValueError(f"graph_threads: n must be at least 1, got {n}")
    before, _graph_threads = _graph_threads, n
    try:
        yield
    finally:
        _graph_threads = before


def set_graph_threads(graph: Any, n: int) -> None:
    """Give the default executor of ``graph`` (a ``CalculatorGraphConfig``) ``n`` threads."""
    from mediapipe.framework.thread_pool_executor_pb2 import ThreadPoolExecutorOptions

    default = next((e for e in graph.executor if not e.name), None) or graph.executor.add()
    default.options.Extensions[ThreadPoolExecutorOptions.ext].num_threads = n


@functools.cache
def _pose_class() -> type[Any]:
    """MediaPipe's ``Pose`` with its graph's threads set to :data:`_graph_threads` (MediaPipe
    has no public setting for them: the graph's configuration is edited before it is built)."""
    pose_module = _import_pose_solution()

    class Pose(pose_module.Pose):  # type: ignore[misc, name-defined]
        def _initialize_graph_interface(self, *args: Any, **kwargs: Any) -> Any:
            graph = super()._initialize_graph_interface(*args, **kwargs)
            if _graph_threads is not None:
                set_graph_threads(graph, _graph_threads)
            return graph

    return Pose


# MediaPipe's settings besides the model: the mask's threshold, video mode (the person tracked
# across frames) and the detection confidence, as MediaPipe recommends them.
MASK_THRESHOLD = 0.5
SMOOTH = True
MIN_DETECTION_CONFIDENCE = 0.5
# MediaPipe's full model, the one its wheel carries: the lite (0) and heavy (2) ones are
# downloaded at their first use, and twistcap downloads nothing at run time
MODEL_COMPLEXITY = 1


def detector_key() -> dict[str, Any]:
    """The detector's settings, as the cache of its detections records them (a change
    recomputes)."""
    return {"detector": "mediapipe_pose", "model_complexity": MODEL_COMPLEXITY,
            "mask_threshold": MASK_THRESHOLD, "smooth": SMOOTH,
            "min_detection_confidence": MIN_DETECTION_CONFIDENCE}  # fmt: skip


class MediaPipePose:
    """Mask and landmarks of the person in one camera's frames; ``still``: each image on its
    own (MediaPipe's static image mode, no tracking), for images that are not a video's frames
    in order."""

    def __init__(self, still: bool = False) -> None:
        self._still = still
        self._pose_type = _pose_class()
        self._pose: Any = None
        self._quiet = contextlib.ExitStack()
        self.reset()

    def reset(self) -> None:
        if self._pose is not None:
            self._pose.close()
        # silent from here to the end of the first frame: the graph's threads print their
        # start-up notices in between
        self._quiet.close()
        self._quiet = contextlib.ExitStack()
        self._quiet.enter_context(native_output_silenced(2))
        try:
            self._pose = self._pose_type(
                static_image_mode=self._still or not SMOOTH,
                model_complexity=MODEL_COMPLEXITY,
                enable_segmentation=True,
                smooth_segmentation=SMOOTH and not self._still,
                min_detection_confidence=MIN_DETECTION_CONFIDENCE,
            )
        except BaseException:
            self._quiet.close()
            raise

    def release_stderr(self) -> None:
        """Give stderr back now (it is silenced from a reset to the end of the next frame)."""
        self._quiet.close()

    def close(self) -> None:
        self._quiet.close()
        if self._pose is not None:
            self._pose.close()
            self._pose = None

    def process(self, frame_bgr: Image) -> tuple[Mask, Array]:
        """The person's mask ``(H, W)`` (all False when nobody is detected) and landmarks
        ``(33, 3)`` (x, y in pixels, confidence; NaN pixels and confidence 0 when nobody is
        detected)."""
        if frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            raise ValueError(f"expected a colour image (H, W, 3), got {frame_bgr.shape}")
        H, W = frame_bgr.shape[:2]
        rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
        try:
            with warnings.catch_warnings():  # protobuf's deprecation notice
                warnings.simplefilter("ignore", UserWarning)
                result = self._pose.process(rgb)
        finally:
            self._quiet.close()  # stderr back after the first frame
        kp = no_detection(len(MEDIAPIPE_POSE))
        if result.pose_landmarks is None or result.segmentation_mask is None:
            return np.zeros((H, W), bool), kp
        for i, lm in enumerate(result.pose_landmarks.landmark):
            x, y = lm.x * W - 0.5, lm.y * H - 0.5
            inside = -0.5 <= x <= W - 0.5 and -0.5 <= y <= H - 0.5
            kp[i] = (x, y, float(np.clip(lm.visibility, 0.0, 1.0)) if inside else 0.0)
        mask = clean_mask(np.asarray(result.segmentation_mask) > MASK_THRESHOLD)
        return mask, kp
