"""Outlines: the contour of a binary mask, and the model's outline at a pose — the mesh vertices
that are actually on the boundary of the rendered silhouette (Section 3.1), not rim vertices
hidden behind the body."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap.camera import Camera
from twistcap.synth.raster import Raster, rasterize

Array = NDArray[np.float64]


def boundary_pixels(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """``(N, 2)`` pixels ``(u, v)`` of the mask that touch the background (4-neighbourhood, the
    image border counting as background), in row-major order."""
    m = np.asarray(mask, dtype=bool)
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    cols = np.flatnonzero(m.any(axis=0))
    v0, v1, u0, u1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    crop = m[v0:v1, u0:u1]  # the work is on the silhouette's bounding box only
    padded = np.pad(crop, 1, constant_values=False)
    inner = (
        padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    )  # all four neighbours inside
    v, u = np.nonzero(crop & ~inner)
    return np.stack([u + u0, v + v0], axis=1).astype(np.int64)


def mask_contours(mask: NDArray[np.bool_]) -> list[NDArray[np.int64]]:
    """Outer contours of the mask's connected regions (OpenCV, every boundary pixel), each
    ``(N, 2)`` pixels ``(u, v)``, largest first."""
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = [c[:, 0, :].astype(np.int64) for c in contours]
    out.sort(key=len, reverse=True)
    return out


def model_outline(
    camera: Camera,
    vertices_world: Array,
    faces: NDArray[np.int64],
    raster: Raster | None = None,
    raster_camera: Camera | None = None,
    pixels: Array | None = None,
    raster_pixels: Array | None = None,
) -> tuple[NDArray[np.int64], Array]:
    """The mesh vertices on the boundary of the rendered silhouette.

    For every boundary pixel of the rendering, the visible triangle there (the z-buffer's) gives
    the candidate vertices; the one whose projection is nearest to the pixel is taken. The
    rendering may come from ``raster_camera`` (e.g. ``camera.scaled(0.5)``: a cheaper outline)
    instead of ``camera``. Boundary pixels on the image border are left out (there the image,
    not the body, ends the silhouette). ``pixels`` and ``raster_pixels`` ``(V, 2)``, if given,
    are the vertices' projections in ``camera`` and ``raster_camera`` (saves projecting again).
    Returns ``(vertex_ids (K,), pixels (K, 2))``: unique
    vertices and their projections in ``camera``.
    """
    rcam = camera if raster_camera is None else raster_camera
    r = rasterize(rcam, vertices_world, faces, crop=True) if raster is None else raster
    local = boundary_pixels(r.mask)  # in the raster's region
    if local.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    px = camera.project(vertices_world)[0] if pixels is None else pixels
    if raster_pixels is not None:
        rpx = raster_pixels
    else:
        rpx = px if rcam is camera else rcam.project(vertices_world)[0]
    tri = faces[r.face[local[:, 1], local[:, 0]]]  # (N, 3) vertex ids of the visible triangle
    bp = local + np.asarray(r.origin)
    # where the image border cuts the rendering, its boundary is not the body's outline
    inner = (bp[:, 0] > 0) & (bp[:, 1] > 0) & (bp[:, 0] < rcam.width - 1)
    inner &= bp[:, 1] < rcam.height - 1
    tri, bp = tri[inner], bp[inner]
    if bp.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    d = np.linalg.norm(rpx[tri] - bp[:, None, :], axis=2)
    chosen = tri[np.arange(tri.shape[0]), np.argmin(d, axis=1)]
    ids = np.unique(chosen)
    return ids, px[ids]
