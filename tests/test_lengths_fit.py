"""The height and limb length from silhouettes that something widens: clothes (a thickness of
the limbs and torso, the head and hands bare) or a segmentation that grows every outline. The
studio renders the default human at its own size; the tracker starts from it, so the fit must
give factors 1 and 1 back in both cases (see twistcap.track.subject)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from twistcap.app.demo import demo_motion
from twistcap.body.proportions import head_vertices, thickened_model
from twistcap.camera import studio_ring
from twistcap.config.schema import DemoConfig
from twistcap.sources.studio import StudioSource
from twistcap.synth.noise import NoiseSpec
from twistcap.synth.surface import ClothedSurface
from twistcap.track.contour_offset import fit_contour_offset_to_source
from twistcap.track.icp import IcpOptions
from twistcap.track.subject import (
    GIRTH_GRID,
    best_girth,
    fit_girth,
    fit_girth_to_source,
    fit_lengths_to_source,
    head_grow_px,
    tracked_frames,
)

RIG = studio_ring(4)
N_FRAMES = 3  # the clip's first frames
ICP = IcpOptions(threads=1)


@pytest.fixture(scope="module")
def clip():
    return demo_motion(DemoConfig(), "clip", N_FRAMES)


def _source(human, human_full, clip, how: str) -> StudioSource:
    poses, fps = clip
    if how == "clothed":
        return StudioSource(human, RIG, poses, None, ClothedSurface(human_full, poses, fps))
    return StudioSource(human, RIG, poses, NoiseSpec(mask_px=2))  # the outlines grown by 2 px


def test_the_head_is_the_spine_s_last_segment_alone(human):
    head = head_vertices(human)
    sk, W = human.skeleton, human.mesh.weights
    top = sk.index("Neck")  # the default human's head segment: the leaf that ends the spine
    assert 100 < head.sum() < 0.4 * human.mesh.n_vertices  # the face is finely meshed
    np.testing.assert_array_equal(head, W[:, top] == 1.0)
    z = human.mesh.vertices_rest[:, 2]
    assert z[head].min() > sk.centres_rest[sk.index("LeftArm"), 2] - 0.05  # above the shoulders


def test_the_girth_walk_finds_the_grid_s_best(human, clip):
    """The walk from 1.0 gives fit_girth's factor and score over the whole grid, for a body
    rendered thicker (1.15) and thinner (0.9)."""
    poses, _ = clip
    for truth in (1.15, 0.9):
        source = StudioSource(thickened_model(human, truth), RIG, poses)
        frames = tracked_frames(human, RIG, source, poses[0], ICP, 2)
        whole = fit_girth(human, RIG, frames, GIRTH_GRID)
        assert best_girth(human, RIG, frames) == (whole.girth, whole.scores[whole.girth])
        assert whole.girth == truth


@pytest.mark.parametrize(("how", "lo", "hi"), [("clothed", -0.5, 0.8), ("dilated", 1.4, 2.3)])
def test_the_head_tells_the_segmentation_s_grow_from_clothes(human, human_full, clip, how, lo,
                                                             hi):  # fmt: skip
    """Measured on all matches, clothes read as a grow of several pixels; on the head's alone
    they do not, while the segmentation's 2 px grow reads on both."""
    poses, _ = clip
    source = _source(human, human_full, clip, how)
    grow = head_grow_px(human, RIG, source, poses[0], ICP, N_FRAMES)
    assert lo < grow < hi
    everywhere = fit_contour_offset_to_source(human, RIG, source, poses[0], ICP, N_FRAMES)
    assert everywhere.rounds_px[-1] > (3.0 if how == "clothed" else 1.4)


@pytest.mark.parametrize("how", ["clothed", "dilated"])
def test_the_lengths_are_the_rendered_ones_under_clothes_or_a_grown_outline(
    human, human_full, clip, how
):
    """As the preparation does it: the contour offset measured on all matches (its last round:
    under clothes, four cameras and three frames leave it creeping where the demo's eight
    settle it), the candidates tracked with it; the fit gives the rendered size within the fine
    grid's step."""
    poses, _ = clip
    source = _source(human, human_full, clip, how)
    offset = fit_contour_offset_to_source(human, RIG, source, poses[0], ICP, N_FRAMES)
    icp = replace(ICP, contour_offset_px=offset.rounds_px[-1])
    lf = fit_lengths_to_source(human, RIG, source, poses[0], icp, N_FRAMES)
    assert abs(lf.overall - 1.0) <= 0.02 + 1e-9 and abs(lf.limbs - 1.0) <= 0.02 + 1e-9, (
        lf.overall, lf.limbs, lf.girth, lf.grow_px)  # fmt: skip


@pytest.mark.parametrize(("how", "lo", "hi"), [("clothed", 1.1, 1.25), ("dilated", 0.95, 1.05)])
def test_the_girth_takes_the_clothes_and_not_the_grow(human, human_full, clip, how, lo, hi):
    """The girth fit tracked with the contour offset of all matches (as the preparation does):
    clothes thicken the body, a segmentation's 2 px grow does not."""
    poses, _ = clip
    source = _source(human, human_full, clip, how)
    offset = fit_contour_offset_to_source(human, RIG, source, poses[0], ICP, N_FRAMES)
    icp = replace(ICP, contour_offset_px=offset.rounds_px[-1])
    gf = fit_girth_to_source(human, RIG, source, poses[0], icp, N_FRAMES)
    assert lo <= gf.girth <= hi, gf.scores
