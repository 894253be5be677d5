"""Foreground masks from images against the rendered ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from twistcap.camera import studio_ring
from twistcap.render.raster import rasterize
from twistcap.silhouette.masks import clean_mask, difference_mask, median_background
from twistcap.synth.motions import fast_arm_rotations


def _scene(human, rng, pose, background):
    cam = studio_ring()[0]
    mask = rasterize(cam, human.vertices(pose), human.mesh.faces).mask
    img = background.copy()
    img[mask] = (rng.integers(150, 230, size=(int(mask.sum()), 3))).astype(np.uint8)  # skin-ish
    noise = rng.normal(scale=4.0, size=img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8), mask


def test_masks_from_a_background_image_and_from_the_median(human, rng):
    from twistcap import lie

    background = (rng.integers(0, 90, size=(1000, 1000, 3))).astype(np.uint8)
    # the person crosses the view, so every pixel shows the background in most frames (the
    # temporal median needs that)
    poses = [
        p.replace(root=lie.se3_from_rt(np.eye(3), [x, 0.0, 0.0]) @ p.root)
        for p, x in zip(
            fast_arm_rotations(human, n_frames=60)[::6], np.linspace(-1.2, 1.2, 10), strict=True
        )
    ]
    scenes = [_scene(human, rng, p, background) for p in poses]
    learnt = median_background([img for img, _ in scenes])
    for img, truth in scenes[:3]:
        for bg in (background, learnt):
            raw = difference_mask(img, bg, threshold=40)
            m = clean_mask(raw)
            assert np.logical_and(m, truth).sum() / np.logical_or(m, truth).sum() > 0.97
    # specks and holes are cleaned up
    img, truth = scenes[0]
    raw = difference_mask(img, background, threshold=40)
    raw[5:8, 5:8] = True  # a speck far from the person
    v, u = np.argwhere(truth)[len(np.argwhere(truth)) // 2]
    raw[v - 2 : v + 2, u - 2 : u + 2] = False  # a small hole inside it
    m = clean_mask(raw)
    assert not m[6, 6] and m[v, u]


def test_large_enclosed_background_is_kept():
    mask = np.zeros((60, 60), bool)
    mask[10:50, 10:50] = True
    mask[20:40, 20:40] = False  # a 400-pixel hole, like the gap between an arm and the torso
    assert not clean_mask(mask, open_px=0, close_px=0, max_hole_px=100)[30, 30]
    assert clean_mask(mask, open_px=0, close_px=0, max_hole_px=1000)[30, 30]


def test_bad_images_are_reported():
    with pytest.raises(ValueError, match="differ in size"):
        difference_mask(np.zeros((4, 4, 3)), np.zeros((5, 4, 3)))
    with pytest.raises(ValueError, match="frames differ in shape"):
        median_background([np.zeros((4, 4)), np.zeros((4, 5))])


def _reference_clean(mask, open_px, close_px, max_hole_px):
    """clean_mask on the whole image, its components counted by scipy."""
    from scipy import ndimage

    m = mask.astype(np.uint8)
    for op, r in ((cv2.MORPH_OPEN, open_px), (cv2.MORPH_CLOSE, close_px)):
        if r > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
            m = cv2.morphologyEx(m, op, k)
    labels, n = ndimage.label(m, structure=np.ones((3, 3)))
    if n > 1:
        areas = ndimage.sum(np.ones_like(m), labels, index=np.arange(1, n + 1))
        m = (labels == 1 + int(np.argmax(areas))).astype(np.uint8)
    holes, n = ndimage.label(m == 0)  # 4-connected
    border = set(np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]])))
    for lab in range(1, n + 1):
        if lab not in border and (holes == lab).sum() < max_hole_px:
            m[holes == lab] = 1
    return m.astype(bool)


@pytest.mark.parametrize("seed", range(24))
def test_the_cropped_cleaning_is_that_of_the_whole_image(seed):
    """Blobs with specks, gaps and holes of every size, some at the image's edges: cleaning
    the mask's bounding box gives the whole image's result, pixel for pixel."""
    rng = np.random.default_rng(seed)
    H, W = 120, 160
    mask = np.zeros((H, W), np.uint8)
    for _ in range(rng.integers(1, 4)):
        centre = (int(rng.integers(0, W)), int(rng.integers(0, H)))  # may lie on an edge
        axes = (int(rng.integers(5, 40)), int(rng.integers(5, 40)))
        cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    for _ in range(rng.integers(0, 6)):  # holes from a pixel to a few hundred
        r = int(rng.integers(0, 12))
        cv2.circle(mask, (int(rng.integers(0, W)), int(rng.integers(0, H))), r, 0, -1)
    mask[rng.random((H, W)) < 0.01] ^= 1  # specks and pinholes
    open_px, close_px = int(rng.integers(0, 3)), int(rng.integers(0, 5))
    max_hole = int(rng.choice([0, 50, 400]))
    got = clean_mask(mask.astype(bool), open_px, close_px, max_hole_px=max_hole)
    want = _reference_clean(mask, open_px, close_px, max_hole)
    assert np.array_equal(got, want), f"{np.sum(got != want)} pixels differ"


def test_an_empty_mask_stays_empty():
    assert not clean_mask(np.zeros((30, 40), bool)).any()
