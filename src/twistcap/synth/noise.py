"""The studio's named noise options: corrupted silhouettes, a wrong calibration, a wrong body.

Every option is a pure function (inputs are never modified, new objects are returned) and is
deterministic given a :class:`numpy.random.Generator` or an integer seed:

* :func:`erode_dilate` -- the silhouette grown or shrunk by a disc of a whole number of pixels;
* :func:`blobs_and_holes` -- false foreground discs near the silhouette (shadows, clutter) and
  background discs cut out of it (holes where the person matches the background);
* :func:`perturb_rig` -- each camera rotated about its optical centre by an exact angle about a
  random axis, its centre moved by an exact distance in a random direction, its focal length
  scaled by exactly ``1 +- p``; the tracker then uses this wrong calibration against masks
  rendered with the right one;
* :func:`scaled_model` (from :mod:`twistcap.body.proportions`, which subject fitting uses too) --
  a body model that differs from the rendered one: taller or shorter, with longer or shorter arm
  and leg segments.

:class:`NoiseSpec` bundles the levels (parsed from a CLI string such as ``"mask_px=2,blobs=3"``)
and :data:`MODERATE` gives one moderate setting per noise name. Conventions as elsewhere: masks
are ``(H, W)`` bool arrays indexed ``[v, u]`` (row, column); pixel coordinates are ``(u, v)``
with ``(0, 0)`` the centre of the top-left pixel; world units are metres.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from twistcap import lie
from twistcap.body.model import BodyModel
from twistcap.body.proportions import LIMB_SEGMENTS, scaled_model
from twistcap.body.proportions import check_amount as _check_amount
from twistcap.camera import Camera, CameraRig

__all__ = [
    "LIMB_SEGMENTS",
    "scaled_model",
]

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]
RngLike = np.random.Generator | int

# Distances from cv2.distanceTransform are float32 square roots of integers: exact for perfect
# squares, within ~1e-6 relative otherwise; this slack keeps "distance <= r" exact for r <= 1e3.
_DIST_SLACK = 1e-3


def _as_rng(rng: RngLike) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be a numpy.random.Generator or an integer seed, got {rng!r}")


def _check_mask(mask: Any, name: str = "mask") -> Mask:
    a = np.asarray(mask)
    if a.ndim != 2 or a.dtype != np.bool_:
        raise ValueError(
            f"{name} must be an (H, W) bool array, got shape {a.shape} dtype {a.dtype}"
        )
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} must not be empty, got shape {a.shape}")
    return a


def _check_count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def _distance_to(target: Mask) -> NDArray[np.float32]:
    """``(H, W)`` exact Euclidean distance, in pixels between pixel centres, from every pixel to
    the nearest True pixel of ``target`` (which must hold one)."""
    return cv2.distanceTransform((~target).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


# --------------------------------------------------------------------------------------------
# Silhouette noise
# --------------------------------------------------------------------------------------------


def erode_dilate(mask: Mask, pixels: int) -> Mask:
    """Grow (``pixels > 0``) or shrink (``pixels < 0``) a silhouette by a disc of radius
    ``|pixels|``.

    The disc is exact: dilation sets every pixel whose centre lies within ``|pixels|`` (Euclidean,
    inclusive) of a foreground pixel centre; erosion keeps the foreground pixels farther than
    ``|pixels|`` from every background pixel (the morphological operations with the structuring
    element ``{(du, dv): du^2 + dv^2 <= pixels^2}``, computed by an exact distance transform, so
    the cost does not grow with the radius). Outside the image counts as neither: a silhouette
    cut by the image border is not eroded from the border.

    Args:
        mask: ``(H, W)`` bool silhouette.
        pixels: signed radius in pixels; ``0`` returns a copy.

    Returns:
        A new ``(H, W)`` bool mask.
    """
    m = _check_mask(mask)
    if isinstance(pixels, bool) or not isinstance(pixels, (int, np.integer)):
        raise ValueError(f"pixels must be an integer (signed radius), got {pixels!r}")
    r = int(pixels)
    if r == 0:
        return m.copy()
    if r > 0:
        if not m.any():
            return m.copy()
        return _distance_to(m) <= r + _DIST_SLACK
    if m.all():
        return m.copy()
    return _distance_to(~m) > -r + _DIST_SLACK


def _disc_offsets(radius_px: float) -> NDArray[np.int64]:
    """``(K, 2)`` integer offsets ``(du, dv)`` with ``du^2 + dv^2 <= radius_px^2``."""
    n = math.floor(radius_px)
    d = np.arange(-n, n + 1)
    du, dv = np.meshgrid(d, d)
    inside = du * du + dv * dv <= radius_px * radius_px + 1e-9
    return np.stack([du[inside], dv[inside]], axis=-1)


def _paint_discs(mask: Mask, centres_uv: NDArray[np.int64], radius_px: float, value: bool) -> None:
    """Set the discs of ``radius_px`` around ``centres_uv`` ``(N, 2)`` to ``value`` in place."""
    if centres_uv.shape[0] == 0:
        return
    H, W = mask.shape
    pts = (centres_uv[:, None, :] + _disc_offsets(radius_px)[None, :, :]).reshape(-1, 2)
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
    mask[pts[ok, 1], pts[ok, 0]] = value


def blob_and_hole_centres(
    mask: Mask,
    rng: RngLike,
    n_blobs: int,
    n_holes: int,
    radius_px: float,
    spread_px: float | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Where :func:`blobs_and_holes` puts its discs, as ``(u, v)`` pixel centres.

    * Blobs: uniformly among the *background* pixels within ``spread_px`` (default
      ``2 * radius_px``) of the silhouette (Euclidean distance to the nearest foreground pixel
      in ``(0, spread_px]``). A blob centred closer than ``radius_px`` touches the silhouette
      (like a shadow at the feet), a farther one floats beside it (like clutter).
    * Holes: uniformly among the *foreground* pixels farther than ``radius_px + 1`` from the
      background, so that each hole is enclosed by at least one pixel of silhouette. Where the
      silhouette is too thin for that, among its deepest pixels (a hole may then cut through).

    Centres are drawn independently (discs may overlap). An empty mask gets no blobs and no
    holes (there is nothing to be near): both arrays are then empty.

    Returns:
        ``(blob_centres (n_blobs, 2), hole_centres (n_holes, 2))`` integer ``(u, v)``.
    """
    m = _check_mask(mask)
    n_blobs = _check_count(n_blobs, "n_blobs")
    n_holes = _check_count(n_holes, "n_holes")
    radius = _check_amount(radius_px, "radius_px", positive=True)
    spread = 2.0 * radius if spread_px is None else _check_amount(spread_px, "spread_px", True)
    gen = _as_rng(rng)
    empty = np.zeros((0, 2), dtype=np.int64)
    if not m.any() or (n_blobs == 0 and n_holes == 0):
        return empty, empty.copy()
    W = m.shape[1]

    def pick(candidates: NDArray[np.int64], n: int) -> NDArray[np.int64]:
        if n == 0 or candidates.size == 0:
            return empty.copy()
        flat = candidates[gen.integers(0, candidates.size, size=n)]
        return np.stack([flat % W, flat // W], axis=-1).astype(np.int64)

    blobs = empty.copy()
    if n_blobs:
        d_fg = _distance_to(m)
        blobs = pick(np.flatnonzero((~m) & (d_fg <= spread + _DIST_SLACK)), n_blobs)
    holes = empty.copy()
    if n_holes:
        d_bg = _distance_to(~m) if not m.all() else np.full(m.shape, np.inf, dtype=np.float32)
        deep = m & (d_bg > radius + 1.0 + _DIST_SLACK)
        if not deep.any():
            deep = m & (d_bg >= d_bg[m].max())
        holes = pick(np.flatnonzero(deep), n_holes)
    return blobs, holes


def blobs_and_holes(
    mask: Mask,
    rng: RngLike,
    n_blobs: int,
    n_holes: int,
    radius_px: float,
    spread_px: float | None = None,
) -> Mask:
    """Add ``n_blobs`` filled discs of foreground near the silhouette and cut ``n_holes`` discs
    of background out of it, all of radius ``radius_px`` pixels (exact discs, as in
    :func:`erode_dilate`).

    Placement is described in :func:`blob_and_hole_centres` (which this calls with the same
    ``rng``, so equal seeds give equal masks): blobs are centred on background pixels within
    ``spread_px`` (default ``2 * radius_px``) of the silhouette, holes on silhouette pixels
    deeper than ``radius_px + 1``. Blobs are painted first and holes cut afterwards, so every
    requested hole is present even where a blob overlaps it.

    Args:
        mask: ``(H, W)`` bool silhouette.
        rng: generator or seed.
        n_blobs, n_holes: numbers of discs (>= 0).
        radius_px: disc radius in pixels (> 0).
        spread_px: farthest distance of a blob centre from the silhouette, pixels (> 0).

    Returns:
        A new ``(H, W)`` bool mask.
    """
    m = _check_mask(mask)
    blobs, holes = blob_and_hole_centres(m, rng, n_blobs, n_holes, radius_px, spread_px)
    out = m.copy()
    _paint_discs(out, blobs, float(radius_px), True)
    _paint_discs(out, holes, float(radius_px), False)
    return out


# --------------------------------------------------------------------------------------------
# Calibration noise
# --------------------------------------------------------------------------------------------


def _unit_vectors(raw: Array) -> Array:
    norm = np.linalg.norm(raw, axis=-1, keepdims=True)
    # a zero draw (probability 0) would make the direction undefined; fall back to x
    bad = norm[..., 0] < 1e-12
    raw = np.where(bad[..., None], np.array([1.0, 0.0, 0.0]), raw)
    return raw / np.where(bad[..., None], 1.0, norm)


def perturb_rig(
    rig: CameraRig,
    rng: RngLike,
    rotation_deg: float = 0.0,
    translation_mm: float = 0.0,
    focal_percent: float = 0.0,
) -> CameraRig:
    """A wrongly calibrated copy of ``rig``: every camera independently gets

    * its orientation rotated about its optical centre by exactly ``rotation_deg`` degrees about
      a uniformly random axis (``R' = exp(angle * a) R`` with ``a`` a random unit vector in the
      camera frame, so the geodesic distance between ``R'`` and ``R`` is exactly the angle and
      the centre does not move);
    * its optical centre moved by exactly ``translation_mm`` millimetres (world units are
      metres) in a uniformly random direction (``c' = c + delta``, ``t' = -R' c'``);
    * its focal lengths ``fx``, ``fy`` (and skew) multiplied by exactly ``1 + focal_percent/100``
      or ``1 - focal_percent/100``, the sign chosen at random (principal point and distortion are
      kept).

    The random draws (axis, direction, sign) are made for every camera whatever the levels, so a
    seed gives the same axes and directions at every level.

    Args:
        rig: the true calibration.
        rng: generator or seed.
        rotation_deg: rotation angle, degrees (>= 0).
        translation_mm: centre displacement, millimetres (>= 0).
        focal_percent: focal length error, percent (0 <= p < 100).

    Returns:
        A new :class:`CameraRig` with the same camera names and image sizes.
    """
    angle = math.radians(_check_amount(rotation_deg, "rotation_deg"))
    shift_m = _check_amount(translation_mm, "translation_mm") / 1000.0
    focal = _check_amount(focal_percent, "focal_percent") / 100.0
    if focal >= 1.0:
        raise ValueError(f"focal_percent must be below 100, got {focal_percent!r}")
    gen = _as_rng(rng)
    n = len(rig)
    dirs = _unit_vectors(gen.normal(size=(n, 2, 3)))
    signs = np.where(gen.integers(0, 2, size=n) == 1, 1.0, -1.0)
    cams = []
    for i, cam in enumerate(rig.cameras):
        if angle or shift_m:
            R = lie.so3_exp(dirs[i, 0] * angle) @ cam.R_cam_world
            t = -R @ (cam.centre_world + dirs[i, 1] * shift_m)
        else:  # keep the extrinsics bit for bit
            R, t = cam.R_cam_world.copy(), cam.t_cam_world.copy()
        K = cam.K.copy()
        K[:2, :2] *= 1.0 + signs[i] * focal
        cams.append(Camera(cam.name, K, cam.dist.copy(), R, t, cam.width, cam.height))
    return CameraRig(tuple(cams))


# --------------------------------------------------------------------------------------------
# Body-model noise
# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------
# Named levels
# --------------------------------------------------------------------------------------------

_INT_FIELDS = frozenset({"mask_px", "blobs", "holes", "seed"})


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """Noise levels for one run; the defaults are no noise.

    Attributes:
        mask_px: silhouette dilation (> 0) or erosion (< 0) radius, pixels.
        blobs, holes: numbers of blobs and holes per mask (see :func:`blobs_and_holes`).
        blob_radius_px: radius of blobs and holes, pixels (> 0).
        calib_rotation_deg: camera rotation error, degrees (>= 0).
        calib_translation_mm: camera centre error, millimetres (>= 0).
        calib_focal_percent: focal length error, percent (0 <= p < 100).
        model_scale: uniform scale of the tracker's body model (> 0).
        limb_scale: length factor of every arm and leg segment of the tracker's model (> 0).
        seed: seed of the generator used when none is given.
    """

    mask_px: int = 0
    blobs: int = 0
    holes: int = 0
    blob_radius_px: float = 15
    calib_rotation_deg: float = 0
    calib_translation_mm: float = 0
    calib_focal_percent: float = 0
    model_scale: float = 1.0
    limb_scale: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in _INT_FIELDS:
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                    raise ValueError(f"noise option {f.name!r} must be an integer, got {v!r}")
                object.__setattr__(self, f.name, int(v))
            else:
                object.__setattr__(
                    self, f.name, _check_amount(v, f"noise option {f.name!r}", positive=False)
                )
        for name in ("blobs", "holes"):
            _check_count(getattr(self, name), f"noise option {name!r}")
        for name in ("blob_radius_px", "model_scale", "limb_scale"):
            if getattr(self, name) <= 0:
                raise ValueError(
                    f"noise option {name!r} must be positive, got {getattr(self, name)!r}"
                )
        if self.calib_focal_percent >= 100:
            raise ValueError(
                f"noise option 'calib_focal_percent' must be below 100, "
                f"got {self.calib_focal_percent!r}"
            )

    @property
    def is_clean(self) -> bool:
        """True when no noise is switched on (the seed does not count)."""
        return (
            self.mask_px == 0
            and self.blobs == 0
            and self.holes == 0
            and self.calib_rotation_deg == 0
            and self.calib_translation_mm == 0
            and self.calib_focal_percent == 0
            and self.model_scale == 1.0
            and self.limb_scale == 1.0
        )

    @classmethod
    def parse(cls, text: str) -> NoiseSpec:
        """Parse ``"key=value,key=value"`` (keys are the field names; spaces are ignored).

        An item without ``=`` names a preset of :data:`MODERATE` that the other items then
        override, e.g. ``"calibration,seed=3"``. An empty string is the clean spec. Raises
        :class:`ValueError` naming the unknown key, the bad value or the repeated key.
        """
        if not isinstance(text, str):
            raise ValueError(f"noise spec must be a string, got {text!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        base: NoiseSpec | None = None
        values: dict[str, Any] = {}
        for raw in text.split(","):
            item = raw.strip()
            if not item:
                continue
            if "=" not in item:
                if item not in MODERATE:
                    raise ValueError(
                        f"noise spec item {item!r} is neither key=value nor a preset; presets "
                        f"are {', '.join(MODERATE)}"
                    )
                if base is not None:
                    raise ValueError(f"noise spec names two presets ({item!r} is the second)")
                base = MODERATE[item]
                continue
            key, _, value = (s.strip() for s in item.partition("="))
            if key not in known:
                raise ValueError(
                    f"unknown noise option {key!r}; known options are {', '.join(sorted(known))}"
                )
            if key in values:
                raise ValueError(f"noise option {key!r} is given twice")
            try:
                values[key] = int(value) if key in _INT_FIELDS else float(value)
            except ValueError:
                kind = "an integer" if key in _INT_FIELDS else "a number"
                raise ValueError(f"noise option {key!r}: expected {kind}, got {value!r}") from None
        return dataclasses.replace(base or cls(), **values)

    def __str__(self) -> str:
        """The non-default fields as ``key=value,...`` (``""`` when all are defaults);
        :meth:`parse` reads it back exactly."""
        default = NoiseSpec()
        parts = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v != getattr(default, f.name):
                parts.append(f"{f.name}={v!r}")
        return ",".join(parts)


#: One moderate level per named noise (each on its own; combine with :meth:`NoiseSpec.parse`
#: or :func:`dataclasses.replace`). For the default studio (focal 1400 px, cameras 4.5 m from
#: the subject, a limb about 30 px wide in the image):
#:
#: * ``erosion`` / ``dilation``: 2 px, about a seventh of a forearm's width;
#: * ``blobs_holes``: 3 blobs and 3 holes of 15 px radius per mask;
#: * ``calibration``: 0.5 deg rotation (about 12 px at the subject), 10 mm centre shift (about
#:   3 px) and 1 % focal length (about 3 px at 300 px from the image centre);
#: * ``body_model``: 5 % taller overall and arm and leg segments 8 % longer.
MODERATE: dict[str, NoiseSpec] = {
    "erosion": NoiseSpec(mask_px=-2),
    "dilation": NoiseSpec(mask_px=2),
    "blobs_holes": NoiseSpec(blobs=3, holes=3, blob_radius_px=15.0),
    "calibration": NoiseSpec(
        calib_rotation_deg=0.5, calib_translation_mm=10.0, calib_focal_percent=1.0
    ),
    "body_model": NoiseSpec(model_scale=1.05, limb_scale=1.08),
}


def apply_to_masks(
    masks: Sequence[Mask], spec: NoiseSpec, rng: RngLike | None = None
) -> list[Mask]:
    """Apply the mask noises of ``spec`` to per-camera masks: first :func:`erode_dilate` by
    ``spec.mask_px``, then :func:`blobs_and_holes` (placed on the eroded/dilated mask). The
    cameras draw from one generator in order (``rng``, or ``spec.seed`` when None).

    Args:
        masks: ``(H, W)`` bool masks, one per camera (sizes may differ between cameras).

    Returns:
        New masks, one per input; copies when ``spec`` has no mask noise.
    """
    gen = _as_rng(spec.seed if rng is None else rng)
    out = []
    for i, mask in enumerate(masks):
        m = _check_mask(mask, f"masks[{i}]")
        m = erode_dilate(m, spec.mask_px)
        if spec.blobs or spec.holes:
            m = blobs_and_holes(m, gen, spec.blobs, spec.holes, spec.blob_radius_px)
        out.append(m)
    return out


def apply_to_rig(rig: CameraRig, spec: NoiseSpec, rng: RngLike | None = None) -> CameraRig:
    """:func:`perturb_rig` with the calibration levels of ``spec`` (``rng`` defaults to
    ``spec.seed``)."""
    return perturb_rig(
        rig,
        spec.seed if rng is None else rng,
        spec.calib_rotation_deg,
        spec.calib_translation_mm,
        spec.calib_focal_percent,
    )


def apply_to_model(model: BodyModel, spec: NoiseSpec) -> BodyModel:
    """:func:`scaled_model` with ``spec.model_scale`` and ``spec.limb_scale`` on every limb."""
    return scaled_model(model, overall=spec.model_scale, limbs=spec.limb_scale)
