"""Exact nearest neighbours among points of the image plane, through a grid of square cells.

The ICP's matches are nearest-point queries between an image contour (a few thousand pixels)
and the model's outline (a few hundred projected vertices), a few thousand queries per camera
and round. A uniform grid answers them in compiled code without the GIL: a query visits the
cells in rings around its own until no unvisited cell can hold a nearer point. The distance is
``sqrt(du^2 + dv^2)``, computed as a KD-tree computes it, and of equally near points the one
with the lowest index is returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# Contour pixels lie about 1 px apart along a curve: a 4-pixel cell holds a handful of them, and
# a query a few pixels from the curve finds its nearest within a ring or two.
DEFAULT_CELL = 4.0


@dataclass(frozen=True)
class PointGrid:
    """The points ``(N, 2)`` sorted into square cells of side ``cell``: cell ``(i, j)`` (column
    ``i`` from ``origin[0]``, row ``j`` from ``origin[1]``) holds ``order[start[c] : start[c +
    1]]`` with ``c = j * shape[0] + i``."""

    points: Array
    cell: float
    origin: Array  # (2,)
    shape: tuple[int, int]  # (columns, rows)
    start: NDArray[np.int64]
    order: NDArray[np.int64]

    @classmethod
    def build(cls, points: NDArray, cell: float | None = None) -> PointGrid:
        """The grid of ``points`` ``(N, 2)``, finite, at least one, with cells of side ``cell``
        (default :data:`DEFAULT_CELL`; larger where the points' box would need more than
        ``max(64 N, 4096)`` cells)."""
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        if p.shape[0] == 0:
            raise ValueError("a point grid needs at least one point")
        cell = DEFAULT_CELL if cell is None else float(cell)
        if not cell > 0:
            raise ValueError(f"the cell side must be positive, got {cell}")
        bounds = _bounds_kernel(p)
        if bounds[0] < 0:
            bad = int(-1 - bounds[0])
            raise ValueError(f"point {bad} of a point grid is NaN or infinite: {p[bad]}")
        _, x0, y0, x1, y1 = bounds
        ex, ey = x1 - x0, y1 - y0
        if not (math.isfinite(ex) and math.isfinite(ey)):
            raise ValueError(
                f"the points of a point grid spread too far to hold in float64: {ex}, {ey}"
            )
        # at most about 3 * max_cells cells: a far-flung set gets larger cells, not a huge grid
        # (the square root taken of each factor: the product of small extents could underflow)
        max_cells = max(64 * p.shape[0], 4096)
        cell = max(cell, max(ex, ey) / max_cells, math.sqrt(ex) * math.sqrt(ey / max_cells))
        nx = math.floor(ex / cell) + 1
        ny = math.floor(ey / cell) + 1
        start = np.zeros(nx * ny + 1, dtype=np.int64)
        order = np.empty(p.shape[0], dtype=np.int64)
        _sort_kernel(p, x0, y0, cell, nx, ny, start, order)
        return cls(p, cell, np.array([x0, y0]), (nx, ny), start, order)

    def query(
        self, queries: NDArray, max_distance: float = np.inf
    ) -> tuple[Array, NDArray[np.int64]]:
        """``(distances (M,), indices (M,))`` of each query point's ``(M, 2)`` nearest point
        (finite queries only); where none lies within ``max_distance``, ``inf`` and ``-1`` (also
        where a squared distance overflows float64). The search stops at ``max_distance``; without
        one, a query far outside the points' box visits most of the grid's cells."""
        if math.isnan(max_distance):
            raise ValueError("max_distance is NaN")
        q = np.ascontiguousarray(queries, dtype=np.float64).reshape(-1, 2)
        if q.shape[0] and _bounds_kernel(q)[0] < 0:
            bad = int(-1 - _bounds_kernel(q)[0])
            raise ValueError(f"query point {bad} is NaN or infinite: {q[bad]}")
        d = np.empty(q.shape[0])
        idx = np.empty(q.shape[0], dtype=np.int64)
        _query_kernel(
            self.points, self.origin[0], self.origin[1], self.cell, self.shape[0],
            self.shape[1], self.start, self.order, q, float(max_distance), d, idx,
        )  # fmt: skip
        return d, idx


@numba.njit(cache=True, nogil=True)
def _bounds_kernel(p):
    """``(0, x_min, y_min, x_max, y_max)`` of points ``(N >= 1, 2)``, or ``(-1 - i, ...)`` for
    the first point ``i`` that is not finite."""
    x0, y0 = np.inf, np.inf
    x1, y1 = -np.inf, -np.inf
    for i in range(p.shape[0]):
        x, y = p[i, 0], p[i, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            return -1.0 - i, 0.0, 0.0, 0.0, 0.0
        x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x), max(y1, y)
    return 0.0, x0, y0, x1, y1


@numba.njit(cache=True, nogil=True)
def _sort_kernel(p, x0, y0, cell, nx, ny, start, order):
    """Counting sort of the points into their cells (row-major; each cell's points in index
    order): fills ``start`` ``(nx ny + 1,)`` and ``order`` ``(N,)``. A point is in column ``i``
    when ``x0 + i cell <= x < x0 + (i + 1) cell`` as evaluated in float64, the expression the
    queries' stopping bound uses (a rounded division alone can put a point a few units in the
    last place across the side; the last column and row take what lies beyond)."""
    n = p.shape[0]
    cells = np.empty(n, dtype=np.int64)
    for k in range(n):
        x, y = p[k, 0], p[k, 1]
        i = min(math.floor((x - x0) / cell), nx - 1)
        while i > 0 and x < x0 + i * cell:
            i -= 1
        while i < nx - 1 and x >= x0 + (i + 1) * cell:
            i += 1
        j = min(math.floor((y - y0) / cell), ny - 1)
        while j > 0 and y < y0 + j * cell:
            j -= 1
        while j < ny - 1 and y >= y0 + (j + 1) * cell:
            j += 1
        cells[k] = j * nx + i
        start[cells[k] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    for k in range(n):
        order[fill[cells[k]]] = k
        fill[cells[k]] += 1


@numba.njit(cache=True, nogil=True, inline="always")
def _scan_cell(c, qx, qy, pts, start, order, best_d2, best):
    """The nearer of ``best`` and the points of cell ``c`` (the lower index on equal distance)."""
    for s in range(start[c], start[c + 1]):
        p = order[s]
        du = qx - pts[p, 0]
        dv = qy - pts[p, 1]
        d2 = du * du + dv * dv
        if d2 < best_d2 or (d2 == best_d2 and p < best):
            best_d2 = d2
            best = p
    return best_d2, best


@numba.njit(cache=True, nogil=True)
def _query_kernel(pts, ox, oy, cell, nx, ny, start, order, q, max_d, d_out, i_out):
    for k in range(q.shape[0]):
        qx, qy = q[k, 0], q[k, 1]
        # the query's cell, clamped into the grid (a query outside it starts at the border;
        # clamped as floats first, so that a far query cannot overflow the integer)
        cx = math.floor(min(max((qx - ox) / cell, 0.0), nx - 1.0))
        cy = math.floor(min(max((qy - oy) / cell, 0.0), ny - 1.0))
        best_d2 = np.inf
        best = -1
        r = 0
        while True:
            # the cells on the border of the box of ring r (the inner ones were visited before)
            i0, i1, j0, j1 = cx - r, cx + r, cy - r, cy + r
            for j in range(max(j0, 0), min(j1, ny - 1) + 1):
                if j == j0 or j == j1:
                    for i in range(max(i0, 0), min(i1, nx - 1) + 1):
                        best_d2, best = _scan_cell(
                            j * nx + i, qx, qy, pts, start, order, best_d2, best
                        )
                else:
                    if i0 >= 0:
                        best_d2, best = _scan_cell(
                            j * nx + i0, qx, qy, pts, start, order, best_d2, best
                        )
                    if i1 <= nx - 1:
                        best_d2, best = _scan_cell(
                            j * nx + i1, qx, qy, pts, start, order, best_d2, best
                        )
            # every unvisited cell lies beyond a side of the box that has grid cells beyond it;
            # the nearest such side bounds the distance of every unvisited point. The side is
            # the float expression cell membership was decided by, and rounding keeps order,
            # so an unvisited point's du (or dv) is >= lb and its d2 >= lb^2 as computed: the
            # stops below are exact, ties included
            lb = np.inf
            if i0 > 0:
                lb = min(lb, max(0.0, qx - (ox + i0 * cell)))
            if i1 < nx - 1:
                lb = min(lb, max(0.0, (ox + (i1 + 1) * cell) - qx))
            if j0 > 0:
                lb = min(lb, max(0.0, qy - (oy + j0 * cell)))
            if j1 < ny - 1:
                lb = min(lb, max(0.0, (oy + (j1 + 1) * cell) - qy))
            if lb == np.inf:
                break  # the box covers the grid
            if (best >= 0 and lb * lb > best_d2) or lb > max_d:
                break
            r += 1
        d = math.sqrt(best_d2)
        if d > max_d:
            d_out[k] = np.inf
            i_out[k] = -1
        else:
            d_out[k] = d
            i_out[k] = best
