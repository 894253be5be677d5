"""The grid's nearest-point search against a brute-force search over every point (and scipy's
KD-tree's distances)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from twistcap.silhouette.nearest import PointGrid


def brute_nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances and indices of the nearest points, the lowest index among equally near ones,
    from every pair's squared distance summed as ``du^2 + dv^2``."""
    du = queries[:, None, 0] - points[None, :, 0]
    dv = queries[:, None, 1] - points[None, :, 1]
    d2 = du * du + dv * dv
    idx = np.argmin(d2, axis=1)  # the first of equal minima
    return np.sqrt(d2[np.arange(len(queries)), idx]), idx


@pytest.mark.parametrize(
    "kind", ["integer pixels", "a contour", "scattered", "a thin strip", "one point"]
)
@pytest.mark.parametrize("cell", [None, 0.3, 1.0, 25.0])
def test_nearest_points_are_those_of_a_brute_force_search(rng, kind, cell):
    for _ in range(30):
        n = int(rng.integers(2, 300))
        if kind == "integer pixels":  # many equally near points: the lowest index must win
            pts = rng.integers(0, 30, size=(n, 2)).astype(float)
        elif kind == "a contour":
            t = rng.uniform(0, 2 * np.pi, n)
            pts = np.round(np.column_stack([300 + 200 * np.cos(t), 400 + 90 * np.sin(t)]))
        elif kind == "scattered":
            pts = rng.uniform(-100, 900, size=(n, 2))
        elif kind == "a thin strip":  # one cell wide, thousands of cells long
            pts = np.column_stack([rng.uniform(0, 0.2, n), rng.uniform(0, 1e4, n)])
        else:
            pts = rng.uniform(0, 10, size=(1, 2))
        lo, hi = pts.min(axis=0) - 80, pts.max(axis=0) + 80  # queries outside the grid too
        queries = np.vstack(
            [
                rng.uniform(lo, hi, size=(150, 2)),
                pts[:10],  # on the points themselves
                np.round(rng.uniform(lo, hi, size=(40, 2))) + 0.5,  # on bisectors of pixels
            ]
        )
        grid = PointGrid.build(pts, cell)
        d, i = grid.query(queries)
        d_ref, i_ref = brute_nearest(pts, queries)
        np.testing.assert_array_equal(i, i_ref)
        np.testing.assert_array_equal(d, d_ref)
        # the same distances as the KD-tree's, bit for bit
        np.testing.assert_array_equal(d, cKDTree(pts).query(queries)[0])


def test_far_flung_points_get_larger_cells_not_a_huge_grid(rng):
    pts = np.vstack([rng.uniform(0, 5, size=(50, 2)), [[1e9, -1e9]]])
    grid = PointGrid.build(pts, 1.0)
    assert grid.shape[0] * grid.shape[1] <= 3 * 4096 + 1
    queries = rng.uniform(-10, 10, size=(100, 2))
    d, i = grid.query(queries)
    d_ref, i_ref = brute_nearest(pts, queries)
    np.testing.assert_array_equal(i, i_ref)
    np.testing.assert_array_equal(d, d_ref)


def test_bad_points_and_queries_are_named():
    with pytest.raises(ValueError, match="at least one point"):
        PointGrid.build(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="point 2 of a point grid is NaN"):
        PointGrid.build(np.array([[0.0, 0.0], [1.0, 1.0], [np.nan, 2.0]]))
    with pytest.raises(ValueError, match="cell side must be positive"):
        PointGrid.build(np.zeros((3, 2)), 0.0)
    grid = PointGrid.build(np.array([[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="query point 1 is NaN or infinite"):
        grid.query(np.array([[0.0, 0.0], [np.inf, 0.0]]))
    d, i = grid.query(np.zeros((0, 2)))
    assert d.shape == (0,) and i.shape == (0,)


def test_a_search_radius_leaves_out_exactly_the_points_beyond_it(rng):
    pts = rng.uniform(0, 200, size=(300, 2))
    queries = rng.uniform(-300, 500, size=(500, 2))
    grid = PointGrid.build(pts)
    d_ref, i_ref = brute_nearest(pts, queries)
    for radius in (0.0, 3.0, 40.0, float(np.median(d_ref)), np.inf):
        d, i = grid.query(queries, radius)
        within = d_ref <= radius
        np.testing.assert_array_equal(d[within], d_ref[within])
        np.testing.assert_array_equal(i[within], i_ref[within])
        assert np.all(np.isinf(d[~within])) and np.all(i[~within] == -1)
    assert 0 < (d_ref <= 40.0).sum() < len(queries)  # points within and beyond 40 both occur
