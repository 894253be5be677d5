"""Pictures of a run: per-frame plots (matplotlib PNG) and overlays of the projected model on the
silhouettes or video frames (like the paper's Fig. 2c and 9), as PNGs and an MP4.

Overlay colours: the image (or, without one, the observed silhouette in grey), the model's
rendered silhouette tinted green where it agrees with the observed one and red where it sticks
out, the observed silhouette's uncovered part tinted blue, the model's outline in yellow and its
skeleton in white with red joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from twistcap.camera import Camera
from twistcap.render.raster import rasterize
from twistcap.render.shaded import draw_skeleton
from twistcap.silhouette.views import CroppedMask, union_box

Array = NDArray[np.float64]
Image = NDArray[np.uint8]


def overlay_view(
    camera: Camera,
    vertices_world: Array,
    faces: NDArray[np.int64],
    joints_world: Array,
    parents: NDArray[np.int64],
    mask: NDArray[np.bool_] | None,
    image: Image | None = None,
    label: str = "",
    crop: bool = False,
) -> Image:
    """``(H, W, 3)`` BGR overlay of the model ``vertices_world`` ``(V, 3)`` in ``camera`` over the
    observed ``mask`` ``(H, W)`` (``None``: the camera had none) and/or ``image``; with ``crop``
    only the square around the person."""
    H, W = camera.height, camera.width
    if image is not None:
        out = np.ascontiguousarray(image, dtype=np.uint8).copy()
        if out.ndim == 2:
            out = cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
    else:
        out = np.full((H, W, 3), 30, dtype=np.uint8)
        if mask is not None:
            out[mask] = 110
    r = rasterize(camera, vertices_world, faces, crop=True)
    model_px = CroppedMask(r.mask, r.origin, (W, H)).tight()
    box = union_box(model_px, None if mask is None else CroppedMask.from_full(mask))
    if box is not None:  # only the box around the model and the silhouette changes
        u0, v0 = max(box[0] - 1, 0), max(box[1] - 1, 0)  # a pixel of margin for the outline
        u1, v1 = min(box[2] + 1, W), min(box[3] + 1, H)
        model = model_px.region((u0, v0), (v1 - v0, u1 - u0))
        seen = mask[v0:v1, u0:u1] if mask is not None else np.zeros_like(model)
        roi = out[v0:v1, u0:u1]
        tint = np.zeros_like(roi)
        tint[model & seen] = (60, 200, 60)
        tint[model & ~seen] = (50, 50, 230)
        tint[~model & seen] = (220, 120, 40)
        sel = model | seen
        roi[sel] = (0.45 * roi[sel] + 0.55 * tint[sel]).astype(np.uint8)
        contours, _ = cv2.findContours(model.astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_NONE, offset=(u0, v0))  # fmt: skip
        cv2.drawContours(out, contours, -1, (0, 230, 255), 1, cv2.LINE_AA)
    draw_skeleton(out, camera, joints_world, parents)
    if crop and box is not None:
        out = _crop_square(out, box)
    if label:
        scale = out.shape[1] / 700
        cv2.putText(
            out, label, (10, int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale,
            (255, 255, 255), max(1, round(1.5 * scale)), cv2.LINE_AA,
        )  # fmt: skip
    return out


def _crop_square(img: Image, box: tuple[int, int, int, int], margin: float = 0.12) -> Image:
    """The square of ``img`` around ``box`` ``(u0, v0, u1, v1)`` (with a margin), inside the
    image."""
    H, W = img.shape[:2]
    first_u, first_v, last_u, last_v = box[0], box[1], box[2] - 1, box[3] - 1
    cu, cv = (first_u + last_u) / 2, (first_v + last_v) / 2
    side = (1 + 2 * margin) * max(last_u - first_u, last_v - first_v, 16)
    side = int(min(side, H, W))
    u0 = int(np.clip(round(cu - side / 2), 0, W - side))
    v0 = int(np.clip(round(cv - side / 2), 0, H - side))
    return img[v0 : v0 + side, u0 : u0 + side]


def tile(views: Sequence[Image], size: int = 400, columns: int = 2) -> Image:
    """Views resized to ``size`` x ``size`` and laid out in a grid of ``columns``."""
    if not views:
        raise ValueError("no views to tile")
    small = [cv2.resize(v, (size, size), interpolation=cv2.INTER_AREA) for v in views]
    rows = -(-len(small) // columns)
    blank = np.zeros_like(small[0])
    small += [blank] * (rows * columns - len(small))
    return np.concatenate(
        [np.concatenate(small[r * columns : (r + 1) * columns], axis=1) for r in range(rows)], 0
    )


def side_by_side(views: Sequence[Image], height: int = 720) -> Image:
    """Views scaled to ``height`` (aspect kept) and placed in one row."""
    if not views:
        raise ValueError("no views to place")
    row = [
        cv2.resize(
            v, (round(v.shape[1] * height / v.shape[0]), height), interpolation=cv2.INTER_AREA
        )
        for v in views
    ]
    return np.concatenate(row, axis=1)


class VideoWriter:
    """An MP4 (``mp4v``) written frame by frame; the size is fixed by the first frame."""

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self._writer: cv2.VideoWriter | None = None

    def write(self, frame: Image) -> None:
        if self._writer is None:
            h, w = frame.shape[:2]
            self._writer = cv2.VideoWriter(
                str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h)
            )
            if not self._writer.isOpened():
                raise OSError(f"{self.path}: OpenCV cannot write an MP4 video here")
        self._writer.write(frame)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None


def finish_figure(
    fig, ax, path: Path, xlabel: str, ylabel: str, title: str,
    legend: dict | None = None, dpi: int = 120, grid_which: str = "major",
) -> None:  # fmt: skip
    """Label ``ax``, add a grid and a legend (``legend``: its keyword arguments), lay out, write
    ``path`` and close ``fig``: the ending every plot of the project shares."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which=grid_which, alpha=0.3)
    ax.legend(**(legend or {}))
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_per_frame(
    out_dir: Path,
    frames: NDArray[np.int64],
    iterations: NDArray[np.int64],
    rounds: NDArray[np.int64],
    residual_px: Array,
    iou: Array,
    camera_names: Sequence[str],
    mpjpe_mm: Array | None = None,
    max_joint_mm: Array | None = None,
    title: str = "",
) -> list[Path]:
    """``error_per_frame.png``, ``iterations_per_frame.png`` and ``iou_per_frame.png`` in
    ``out_dir``; ``iou`` is ``(N, C)``."""
    out_dir.mkdir(parents=True, exist_ok=True)

    def save(fig, ax, name: str, ylabel: str, what: str, legend: dict) -> Path:
        path = out_dir / name
        finish_figure(fig, ax, path, "frame", ylabel, f"{title} {what}".strip(), legend, dpi=110)
        return path

    fig, ax = plt.subplots(figsize=(8, 3.6))
    if mpjpe_mm is not None and max_joint_mm is not None:
        ax.plot(frames, mpjpe_mm, color="tab:blue", label="mean joint error (MPJPE)")
        ax.plot(frames, max_joint_mm, color="tab:red", lw=0.8, label="worst joint")
        ax.axhline(100, color="grey", ls=":", lw=0.8, label="100 mm")
        ylabel = "error against ground truth [mm]"
    else:
        ax.plot(frames, residual_px, color="tab:blue", label="mean match distance")
        ylabel = "silhouette match distance [px]"
    paths = [save(fig, ax, "error_per_frame.png", ylabel, "error per frame", {"fontsize": 8})]

    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(frames, iterations, color="tab:purple", label="solver iterations")
    ax.plot(frames, rounds, color="tab:green", label="ICP matching rounds")
    paths.append(save(fig, ax, "iterations_per_frame.png", "count", "iterations per frame",
                      {"fontsize": 8}))  # fmt: skip

    fig, ax = plt.subplots(figsize=(8, 3.2))
    for c, name in enumerate(camera_names):
        ax.plot(frames, iou[:, c], lw=0.9, label=name)
    ax.set_ylim(min(0.5, float(np.nanmin(iou)) if np.isfinite(iou).any() else 0.5), 1.0)
    paths.append(save(fig, ax, "iou_per_frame.png", "silhouette IoU",
                      "model silhouette against the observed one", {"fontsize": 7, "ncol": 4}))  # fmt: skip
    return paths
