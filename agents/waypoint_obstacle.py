"""Waypoint-patrolling obstacle (a moving worker or machine) for the construction-site grid world.

Reference: the CONCERT grid-world seed: the obstacle patrols the waypoints (8,2) -> (5,2) -> (7,4) -> (2,5)
-> (3,8) and back to the first on shortest paths; with probability ``p_o`` its move is random instead.

Shortest paths are BFS distance fields to each waypoint (see :mod:`crowdgrid.agents.astar_human`), built
once per site for every possible object cell (the object blocks the route), so the step loop only reads
tables. When the obstacle stands on its current waypoint it switches to the next one (cyclically).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.agents.astar_human import bfs_field

__all__ = ["obstacle_table", "patrol_target"]


@njit(cache=True)
def obstacle_table(free: np.ndarray, object_cells: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Distance fields to every waypoint for every candidate object cell.

    Args:
        free: (H, W) uint8, 1 = not a wall / static clutter.
        object_cells: (K, 2) int64 ``(x, y)`` cells the object may occupy.
        waypoints: (N, 2) int64 ``(x, y)`` patrol cells.

    Returns:
        (H * W, N, H, W) int16: ``[y * W + x, k]`` is the distance to waypoint ``k`` with the object at
        ``(x, y)`` blocking; rows of non-candidate cells are ``UNREACHABLE``.
    """
    H, W = free.shape
    N = waypoints.shape[0]
    table = np.full((H * W, N, H, W), 32767, dtype=np.int16)
    passable = free.copy()
    for k in range(object_cells.shape[0]):
        ox, oy = object_cells[k, 0], object_cells[k, 1]
        passable[oy, ox] = 0
        for w in range(N):
            bfs_field(passable, waypoints[w : w + 1], table[oy * W + ox, w])
        passable[oy, ox] = free[oy, ox]
    return table


@njit(cache=True)
def patrol_target(x: int, y: int, index: int, waypoints: np.ndarray) -> int:
    """Index of the waypoint to head for: the next one once ``(x, y)`` is on waypoint ``index``."""
    if waypoints[index, 0] == x and waypoints[index, 1] == y:
        return (index + 1) % waypoints.shape[0]
    return index
