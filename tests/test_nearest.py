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
    with pytest.raises(ValueError, match="max_distance is NaN"):
        grid.query(np.zeros((1, 2)), np.nan)
    with pytest.raises(ValueError, match="spread too far"):
        PointGrid.build(np.array([[-1e308, 0.0], [1e308, 0.0]]))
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


@pytest.mark.parametrize(
    ("points", "query", "cell"),
    [
        # a point a few units in the last place across its cell's side (pixel scale)
        (
            [[-658.793903241294, 0], [870.342322381395, 1307.7006736338294],
             [70.34660747362972, 0], [70.34660747360128, 0]],
            [70.3466074736155, 0], None,
        ),
        # the same at coordinates of 1e10, where the rounding is larger than 1e-6
        (
            [[-7772970009.908338, 0.0], [7308107422.720629, 10625999238.963572],
             [6270662287.693163, 0.0], [6270662287.691255, 0.0]],
            [6270662287.692209, 0.0], None,
        ),
        (
            [[-3072782902.7545075, 0], [3237153696.278905, 0],
             [3200073785.4744864, 0], [3200073785.4735327, 0]],
            [3200073785.4740095, 0], 2614779.778336388,
        ),
    ],
)  # fmt: skip
def test_points_near_cell_sides_are_found_exactly(points, query, cell):
    """Inputs where a cell membership decided by a rounded division alone put the nearest
    point beyond the bound that lets the search skip its cell (a reviewer's cases)."""
    pts, q = np.array(points, dtype=float), np.array([query], dtype=float)
    d_ref, i_ref = brute_nearest(pts, q)
    grid = PointGrid.build(pts, cell)
    np.testing.assert_array_equal(grid.query(q), (d_ref, i_ref))
    # a search radius of exactly that distance keeps it
    np.testing.assert_array_equal(grid.query(q, float(d_ref[0])), (d_ref, i_ref))


def test_radii_equal_to_a_distance_keep_the_point_and_just_below_drop_it(rng):
    pts = rng.uniform(0, 100, size=(200, 2))
    queries = rng.uniform(-20, 120, size=(50, 2))
    grid = PointGrid.build(pts)
    d_ref, i_ref = brute_nearest(pts, queries)
    for k in range(len(queries)):
        d, i = grid.query(queries[k : k + 1], float(d_ref[k]))
        assert (d[0], i[0]) == (d_ref[k], i_ref[k])
        d, i = grid.query(queries[k : k + 1], float(np.nextafter(d_ref[k], 0)))
        assert np.isinf(d[0]) and i[0] == -1


def test_queries_on_cell_sides_strips_duplicates_and_large_sets(rng):
    cases = [
        # queries exactly on the default cells' sides (origin + 4 k)
        (rng.uniform(0, 60, size=(150, 2)), None, "sides"),
        # one row of cells
        (np.column_stack([rng.uniform(0, 500, 80), np.full(80, 7.0)]), None, "strip"),
        # every point the same: the lowest index among them
        (np.full((40, 2), 3.25), None, "duplicates"),
        # many points, a cell that is not a power of two
        (rng.uniform(-50, 50, size=(3000, 2)), 0.37, "large"),
    ]
    for pts, cell, kind in cases:
        grid = PointGrid.build(pts, cell)
        lo = grid.origin
        if kind == "sides":
            k = rng.integers(-3, 20, size=(300, 2))
            queries = lo + k * grid.cell + rng.choice([0.0, 0.5], size=(300, 2)) * grid.cell
        else:
            queries = rng.uniform(pts.min(axis=0) - 30, pts.max(axis=0) + 30, size=(300, 2))
        queries = np.vstack([queries, [[1e7, -1e7]]])  # and one very far away
        d, i = grid.query(queries)
        d_ref, i_ref = brute_nearest(pts, queries)
        np.testing.assert_array_equal(i, i_ref, err_msg=kind)
        np.testing.assert_array_equal(d, d_ref, err_msg=kind)
        if kind == "duplicates":
            assert np.all(i == 0)  # the first of the 40 equal points, for every query


def test_a_query_beyond_the_integer_range_of_cells_is_answered(rng):
    pts = rng.uniform(0, 100, size=(50, 2))
    q = np.array([[1e300, 5.0], [-1e300, -1e300]])
    grid = PointGrid.build(pts)
    d, i = grid.query(q, 40.0)
    assert np.all(np.isinf(d)) and np.all(i == -1)
    d, i = grid.query(q[:1] * 1e-290)  # 1e10 away: the nearest still found
    np.testing.assert_array_equal((d, i), brute_nearest(pts, q[:1] * 1e-290))


def test_an_equally_near_point_in_the_next_ring_of_cells_still_wins_on_its_lower_index():
    """Point 1 is in the query's own cell, point 0 exactly on the side of that cell, as near:
    the search must not stop at a bound equal to the best distance."""
    pts = np.array([[3.0, 2.5], [2.5, 2.0], [0.0, 0.0], [5.0, 5.0]])  # cells of 1 from (0, 0)
    grid = PointGrid.build(pts, 1.0)
    d, i = grid.query(np.array([[2.5, 2.5]]))
    assert (d[0], i[0]) == (0.5, 0)
