"""Polygon geometry shared by the social-force obstacle term and the crowd env's obstacle tests (Numba).

Polygons come as edge arrays: ``edges`` (E, 4) [x0, y0, x1, y1] [m] of counter-clockwise polygons, polygon p
owning the edges ``starts[p]:starts[p + 1]`` (``crowdgrid.envs.scenarios.obstacle_arrays``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["nearest_on_polygon", "polygon_edges"]


def polygon_edges(polygons) -> tuple[np.ndarray, np.ndarray]:
    """``edges`` (E, 4) float64 [x0, y0, x1, y1] and ``starts`` (P + 1,) int64 of a sequence of polygons,
    each a sequence of ≥ 3 (x, y) vertices (order kept: pass CCW polygons)."""
    rows, bounds = [], [0]
    for poly in polygons:
        n = len(poly)
        rows.extend((*poly[i], *poly[(i + 1) % n]) for i in range(n))
        bounds.append(len(rows))
    return np.array(rows, np.float64).reshape(-1, 4), np.array(bounds, np.int64)


@nb.njit(cache=True)
def nearest_on_polygon(x, y, edges, lo, hi):  # pragma: no cover
    """Nearest boundary point of the polygon with edges ``lo:hi`` to (x, y).

    Returns ``(d, cx, cy, nx, ny, inside)``: the distance [m] to the boundary (≥ 0), the nearest point, the
    outward unit normal of the edge holding it (CCW polygon), and whether (x, y) is inside (crossing-number
    test).
    """
    best = math.inf
    bx = 0.0
    by = 0.0
    nx = 0.0
    ny = 0.0
    inside = False
    for e in range(lo, hi):
        x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        ex, ey = x1 - x0, y1 - y0
        t = ((x - x0) * ex + (y - y0) * ey) / (ex * ex + ey * ey)
        t = min(max(t, 0.0), 1.0)
        cx, cy = x0 + t * ex, y0 + t * ey
        dx, dy = x - cx, y - cy
        d = math.sqrt(dx * dx + dy * dy)
        if d < best:
            best = d
            bx, by = cx, cy
            length = math.sqrt(ex * ex + ey * ey)
            nx, ny = ey / length, -ex / length
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * ex / ey:
            inside = not inside
    return best, bx, by, nx, ny, inside
