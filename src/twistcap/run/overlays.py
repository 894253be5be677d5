"""The run's plots and overlays, written when the tracking ends."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from twistcap.body.model import BodyModel
from twistcap.camera import CameraRig
from twistcap.native import release_free_memory
from twistcap.run.folder import RunFolder
from twistcap.run.record import FrameRecord
from twistcap.sources.base import FrameSource

if TYPE_CHECKING:
    from twistcap.run.options import RunOptions

OVERLAY_CAMERAS = 4  # the first this many cameras appear in the overlays


def write_figures(
    folder: RunFolder,
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    run: RunOptions,
    label: str,
    whole_frames: bool,
    overlays: bool = True,
) -> None:
    """The per-frame plots and, with ``overlays``, the overlay pictures and videos (they read
    the source's frames again): the views' whole frames side by side and one MP4 per camera
    with ``whole_frames`` (videos), squares around the person otherwise."""
    from twistcap.export.figures import plot_per_frame

    t = folder.records
    if not t:
        return
    E = t.column("joint_error_mm") if t.given("joint_error_mm")[0] else None
    residual_px = t.column("residual_px")
    plot_per_frame(
        folder.path / "plots", t.column("frame"), t.column("iterations"), t.column("rounds"),
        residual_px, t.column("iou"), rig.names,
        None if E is None else E.mean(axis=1), None if E is None else E.max(axis=1), label,
    )  # fmt: skip
    _plot_angles(folder, label)
    release_free_memory()  # the plots' whole-run arrays, before the overlays' images
    if overlays:
        worst = int(np.argmax(E.max(axis=1))) if E is not None else int(np.nanargmax(
            np.where(np.isfinite(residual_px), residual_px, -1)
        ))  # fmt: skip
        _write_overlays(folder, model, rig, source, run, label, whole_frames, worst)


def _plot_angles(folder: RunFolder, label: str) -> None:
    from twistcap.export.angle_plots import plot_angles

    values, _ = folder.anatomy.angles(folder.export_poses())
    frames, step = folder.input_clock()
    times_s = frames / (folder.fps * step)  # as angles.csv's
    plot_angles(folder.path / "plots", folder.anatomy, times_s, values, folder.angle_sigma(), label)


def _write_overlays(
    folder: RunFolder,
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    run: RunOptions,
    label: str,
    whole_frames: bool,
    worst: int,
) -> None:
    """The overlay stills (every ``overlay_every`` frames and the ``worst`` record) and, with
    ``overlay_video``, the MP4s of every frame."""
    import cv2

    from twistcap.export.figures import VideoWriter, side_by_side, tile

    recs = folder.records
    cams = list(range(min(OVERLAY_CAMERAS, len(rig))))
    stills = set(range(0, len(recs), max(1, run.overlay_every))) | {worst}
    overlays = folder.path / "overlays"
    video = VideoWriter(overlays / "overlay.mp4", folder.fps) if run.overlay_video else None
    per_camera = (
        [VideoWriter(overlays / f"{rig[c].name}.mp4", folder.fps) for c in cams]
        if run.overlay_video and whole_frames
        else []
    )
    try:
        for i, r in enumerate(recs):
            if video is None and i not in stills:
                continue
            tiles = _tiles(model, rig, source, cams, r, label, whole_frames)
            # whole frames side by side for real videos; squares around the person otherwise
            picture = side_by_side(tiles) if whole_frames else tile(tiles, size=400)
            if video is not None:
                video.write(picture)
            for writer, t in zip(per_camera, tiles, strict=False):
                writer.write(t)
            if i in stills:
                name = f"frame_{r.frame:05d}{'_worst' if i == worst else ''}.png"
                cv2.imwrite(str(overlays / name), picture)
                release_free_memory()  # a still's images are freed into a heap that keeps them
    finally:
        if video is not None:
            video.close()
        for writer in per_camera:
            writer.close()


def _tiles(
    model: BodyModel,
    rig: CameraRig,
    source: FrameSource,
    cams: list[int],
    r: FrameRecord,
    label: str,
    whole_frames: bool,
) -> list[NDArray[np.uint8]]:
    """Record ``r``'s fitted mesh over its silhouettes (and frames) in cameras ``cams``, at half
    resolution."""
    import cv2

    from twistcap.export.figures import overlay_view

    views = source.views(r.index)
    verts = model.vertices(r.pose)
    centres = model.joint_centres(r.pose)
    tiles = []
    for c in cams:
        cam = rig[c].scaled(0.5)
        m = views[c].mask
        mask = None
        if m is not None:
            mask = cv2.resize(m.full().astype(np.uint8), (cam.width, cam.height),
                              interpolation=cv2.INTER_NEAREST).astype(bool)  # fmt: skip
        img = source.image(r.index, c)
        if img is not None:
            img = cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        text = f"{label} frame {r.frame} / {cam.name}".strip()
        tiles.append(overlay_view(cam, verts, model.mesh.faces, centres, model.skeleton.parents,
                                  mask, img, text, crop=not whole_frames))  # fmt: skip
    return tiles
