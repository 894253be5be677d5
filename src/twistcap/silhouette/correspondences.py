"""ICP correspondences between the model's outline and image contours (Section 3.1).

Per camera: the model outline at the current pose (vertices visible on the rendered silhouette's
boundary) is matched to the nearest image-contour points, and every image-contour point is
matched back to the nearest outline vertex, so that limbs that stick out of the model's
silhouette (or of the image's) are pulled in from both sides. Matches further than ``max_px``
are dropped; the rest get a Huber weight, ``1`` within ``huber_px`` and ``huber_px / d`` beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from twistcap.camera import Camera
from twistcap.silhouette.outline import model_outline
from twistcap.synth.raster import Raster

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MatchOptions:
    """Options of :func:`match_outline`."""

    max_px: float = 40.0  # matches further apart are outliers
    huber_px: float = 3.0  # Huber threshold of the weights
    contour_to_model: bool = True  # also match image contour points back to the outline


@dataclass(frozen=True)
class ContourIndex:
    """An image contour with its search tree (built once per frame and camera)."""

    pixels: Array  # (N, 2)
    tree: cKDTree

    @classmethod
    def build(cls, contour_pixels: NDArray) -> ContourIndex:
        px = np.asarray(contour_pixels, dtype=np.float64).reshape(-1, 2)
        if px.shape[0] == 0:
            raise ValueError("an image contour has no points (empty silhouette?)")
        return cls(px, cKDTree(px))


@dataclass(frozen=True)
class Matches:
    """``vertex`` ``(K,)`` model vertex ids, ``pixels`` ``(K, 2)`` image points they should project
    to, ``weights`` ``(K,)``, ``distance_px`` ``(K,)``."""

    vertex: NDArray[np.int64]
    pixels: Array
    weights: Array
    distance_px: Array


def _huber(d: Array, k: float) -> Array:
    return np.where(d <= k, 1.0, k / np.maximum(d, 1e-12))


def match_outline(
    camera: Camera,
    vertices_world: Array,
    faces: NDArray[np.int64],
    contour: ContourIndex,
    raster: Raster | None = None,
    options: MatchOptions | None = None,
    raster_camera: Camera | None = None,
    pixels: Array | None = None,
    raster_pixels: Array | None = None,
) -> Matches:
    """Correspondences in one camera (see the module docstring); ``raster`` (from
    ``raster_camera``, by default ``camera``) and the projections as in :func:`model_outline`."""
    opt = options or MatchOptions()
    ids, px = model_outline(
        camera, vertices_world, faces, raster, raster_camera, pixels, raster_pixels
    )
    if ids.size == 0:
        return Matches(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    d_fw, j_fw = contour.tree.query(px)
    vert = [ids]
    pix = [contour.pixels[j_fw]]
    dist = [d_fw]
    if opt.contour_to_model:
        d_bw, j_bw = cKDTree(px).query(contour.pixels)
        vert.append(ids[j_bw])
        pix.append(contour.pixels)
        dist.append(d_bw)
    v = np.concatenate(vert)
    p = np.concatenate(pix)
    d = np.concatenate(dist)
    keep = d <= opt.max_px
    return Matches(v[keep], p[keep], _huber(d[keep], opt.huber_px), d[keep])
