"""ICP correspondences between the model's outline and image contours (Section 3.1).

Per camera: the model outline at the current pose (vertices visible on the rendered silhouette's
boundary) is matched to the nearest image-contour points, and the image-contour points outside
the model's rendered silhouette are matched back to the nearest outline vertex, so that limbs
that stick out of the model's silhouette are pulled in too (only those: not the contour of holes
inside it nor the outline where the two agree). Matches further than ``MAX_PX`` are dropped,
and so are pairs whose two silhouettes face apart (the model outline's and the image contour's
inward normals 90 degrees or more apart: such a pair joins two different edges, e.g. a limb's
inner side to the contour of its outer side where the gap to the body has closed, or a limb to
the edge of a false blob beside it, the usual compatibility test of ICP); the rest get a Huber
weight, ``1`` within ``HUBER_PX`` and ``HUBER_PX / d`` beyond. Where another person hides the
subject (the contour's ``hidden`` region), the subject's outline is not seen: outline vertices
that project there are not matched. The thresholds were chosen, not
tuned; docs/tracking.md gives the reasons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from twistcap.camera import Camera
from twistcap.render.raster import Raster, rasterize
from twistcap.silhouette.nearest import PointGrid
from twistcap.silhouette.outline import model_outline_normals

Array = NDArray[np.float64]


MAX_PX = 40.0  # matches further apart are outliers
HUBER_PX = 3.0  # Huber threshold of the weights
NORMAL_CHECK = True  # drop pairs whose silhouettes face apart (a constant; tests turn it off)


@dataclass(frozen=True)
class Hidden:
    """Pixels of an image where the subject cannot be seen: ``bits`` ``(h, w)`` at ``origin``
    ``(u0, v0)``."""

    bits: NDArray[np.bool_]
    origin: tuple[int, int]

    def covers(self, pixels: Array) -> NDArray[np.bool_]:
        """``(N,)`` whether each of ``pixels`` ``(N, 2)`` (continuous, pixel centres at whole
        numbers) lies on a hidden pixel."""
        uv = np.rint(np.asarray(pixels, dtype=np.float64)).astype(np.int64) - self.origin
        h, w = self.bits.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        out = np.zeros(len(uv), dtype=bool)
        out[ok] = self.bits[uv[ok, 1], uv[ok, 0]]
        return out


@dataclass(frozen=True)
class ContourIndex:
    """An image contour with its nearest-point search grid (built once per frame and camera)
    and, if known, its unit tangents (zero rows where unknown), oriented as
    :func:`twistcap.silhouette.outline.boundary_tangents` makes them: ``(t_v, -t_u)`` points
    into the silhouette. The normal check of the matches uses that orientation; a contour
    without tangents gets no normal check (nor tangent planes)."""

    pixels: Array  # (N, 2)
    grid: PointGrid
    tangents: Array | None = None  # (N, 2)
    hidden: Hidden | None = None  # where someone else hides the subject: nothing is matched

    @classmethod
    def build(
        cls, contour_pixels: NDArray, tangents: NDArray | None = None, hidden: Hidden | None = None
    ) -> ContourIndex:
        px = np.asarray(contour_pixels, dtype=np.float64).reshape(-1, 2)
        if px.shape[0] == 0:
            raise ValueError("an image contour has no points (empty silhouette?)")
        if not np.all(np.isfinite(px)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(px), axis=1))[0])
            raise ValueError(f"an image contour's pixel {bad} is NaN or infinite: {px[bad]}")
        t = None
        if tangents is not None:
            t = np.asarray(tangents, dtype=np.float64)
            if t.shape != px.shape:
                raise ValueError(f"contour tangents must be {px.shape}, got {t.shape}")
            if not np.all(np.isfinite(t)):
                bad = int(np.flatnonzero(~np.all(np.isfinite(t), axis=1))[0])
                raise ValueError(f"an image contour's tangent {bad} is NaN or infinite: {t[bad]}")
        return cls(px, PointGrid.build(px), t, hidden)

    def moved_inward(self, offset_px: float) -> ContourIndex:
        """The contour with every pixel that has a tangent moved ``offset_px`` along its inward
        normal ``(t_v, -t_u)`` (negative: outward); pixels without a tangent stay. This undoes a
        segmentation that grows (``offset_px > 0``) or shrinks the silhouettes by that much (see
        :mod:`twistcap.track.contour_offset`). ``self`` when the offset is 0."""
        o = float(offset_px)
        if not np.isfinite(o):
            raise ValueError(f"a contour offset must be finite, got {offset_px}")
        if o == 0.0 or self.tangents is None:
            return self
        t = self.tangents
        px = self.pixels + o * np.stack([t[:, 1], -t[:, 0]], axis=1)  # zero rows stay
        return ContourIndex(px, PointGrid.build(px), t, self.hidden)

    def tangents_or_zeros(self) -> Array:
        """``(N, 2)``: the tangents, or zero rows for a contour without them."""
        return np.zeros_like(self.pixels) if self.tangents is None else self.tangents


@dataclass(frozen=True)
class Matches:
    """``vertex`` ``(K,)`` model vertex ids, ``pixels`` ``(K, 2)`` image points they should project
    to, ``weights`` ``(K,)``, ``distance_px`` ``(K,)``, ``tangents`` ``(K, 2)``: the image
    contour's unit tangent at each matched pixel (zero rows where the contour has none), and
    ``contour_row`` ``(K,)``: the row of ``ContourIndex.pixels`` each pixel is (so that what
    depends only on the contour, such as its rays, can be made once per frame)."""

    vertex: NDArray[np.int64]
    pixels: Array
    weights: Array
    distance_px: Array
    tangents: Array
    contour_row: NDArray[np.int64]


def _huber(d: Array, k: float) -> Array:
    return np.where(d <= k, 1.0, k / np.maximum(d, 1e-12))


def _inside(raster: Raster, pixels: Array, scale: float) -> NDArray[np.bool_]:
    """``(N,)`` whether image pixels ``(N, 2)`` fall on the rendered silhouette (a raster made
    at ``scale`` times the image's resolution): the raster pixel nearest to
    ``scale (p + 0.5) - 0.5`` (halves to even) is covered."""
    out = np.empty(pixels.shape[0], dtype=np.bool_)
    u0, v0 = raster.origin
    _inside_kernel(
        raster.face, np.ascontiguousarray(pixels, dtype=np.float64), float(scale), u0, v0, out
    )
    return out


@numba.njit(cache=True, nogil=True)
def _inside_kernel(face, px, scale, u0, v0, out):
    """``out[k]``: pixel ``px[k]`` falls on a covered pixel of ``face`` (a crop at ``(u0, v0)``
    of a raster at ``scale``); see :func:`_inside`."""
    h, w = face.shape
    for k in range(px.shape[0]):
        u = np.rint(scale * (px[k, 0] + 0.5) - 0.5) - u0
        v = np.rint(scale * (px[k, 1] + 0.5) - 0.5) - v0
        out[k] = 0 <= u < w and 0 <= v < h and face[int(v), int(u)] >= 0


@numba.njit(cache=True, nogil=True)
def _facing_kernel(model_normals, outline_row, tangents, contour_row, keep):
    """Clear ``keep[k]`` where match ``k``'s outline normal (``model_normals[outline_row[k]]``,
    pointing into the model's silhouette) and its image contour's inward normal (from the
    tangent ``t`` at ``contour_row[k]``: ``(t_v, -t_u)``, see
    :func:`twistcap.silhouette.outline.boundary_tangents`) point 90 degrees or more apart;
    a zero normal or tangent keeps the match."""
    for k in range(keep.shape[0]):
        if not keep[k]:
            continue
        m0, m1 = model_normals[outline_row[k], 0], model_normals[outline_row[k], 1]
        t0, t1 = tangents[contour_row[k], 0], tangents[contour_row[k], 1]
        if (m0 == 0.0 and m1 == 0.0) or (t0 == 0.0 and t1 == 0.0):
            continue
        if m0 * t1 - m1 * t0 <= 0.0:
            keep[k] = False


def match_outline(
    camera: Camera,
    vertices_world: Array,
    faces: NDArray[np.int64],
    contour: ContourIndex,
    raster: Raster | None = None,
    raster_camera: Camera | None = None,
    pixels: Array | None = None,
    raster_pixels: Array | None = None,
) -> Matches:
    """Correspondences in one camera (see the module docstring); ``raster`` (from
    ``raster_camera``, by default ``camera``) and the projections as in :func:`model_outline`."""
    rcam = camera if raster_camera is None else raster_camera
    if raster is None:
        raster = rasterize(rcam, vertices_world, faces, crop=True)
    ids, px, normals = model_outline_normals(
        camera, vertices_world, faces, raster, raster_camera, pixels, raster_pixels
    )
    if contour.hidden is not None and ids.size:
        seen = ~contour.hidden.covers(px)
        ids, px, normals = ids[seen], px[seen], normals[seen]
    if ids.size == 0:
        z = np.zeros((0, 2))
        return Matches(np.zeros(0, np.int64), z, np.zeros(0), np.zeros(0), z, np.zeros(0, np.int64))
    tangents = contour.tangents_or_zeros()
    d_fw, j_fw = contour.grid.query(px, MAX_PX)  # farther ones are dropped below
    vert = [ids]
    outline_row = [np.arange(ids.size)]  # which outline vertex each match is about
    rows = [j_fw]
    dist = [d_fw]
    back_rows = np.flatnonzero(~_inside(raster, contour.pixels, rcam.width / camera.width))
    if back_rows.size:
        # (-1 and inf where no outline vertex lies within MAX_PX: dropped below)
        d_bw, j_bw = PointGrid.build(px).query(contour.pixels[back_rows], MAX_PX)
        vert.append(ids[j_bw])
        outline_row.append(j_bw)
        rows.append(back_rows)
        dist.append(d_bw)
    d = np.concatenate(dist)
    keep = d <= MAX_PX
    r = np.concatenate(rows).astype(np.int64)
    if NORMAL_CHECK:
        _facing_kernel(normals, np.concatenate(outline_row).astype(np.int64), tangents, r, keep)
    v = np.concatenate(vert)[keep]
    r = r[keep]
    d = d[keep]
    return Matches(v, contour.pixels[r], _huber(d, HUBER_PX), d, tangents[r], r)
