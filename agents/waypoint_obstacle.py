"""Waypoint-patrolling obstacle (a moving worker or machine) for the construction-site grid world.

Reference: the CONCERT grid-world seed: the obstacle patrols the waypoints (8,2) -> (5,2) -> (7,4) -> (2,5)
-> (3,8) and back to the first on shortest paths; with probability ``p_o`` its move is random instead.

Shortest paths are BFS distance fields to each waypoint (see :mod:`crowdgrid.agents.astar_human`), built
on demand for the episode's object cell (the object blocks the route) and cached with the human's field
(:mod:`crowdgrid.gridworld.fields`). When the obstacle stands on its current waypoint it switches to the
next one (cyclically).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.agents.astar_human import bfs_field

__all__ = ["obstacle_fields", "patrol_target"]


@njit(cache=True)
def obstacle_fields(
    free: np.ndarray, ox: int, oy: int, waypoints: np.ndarray, passable: np.ndarray, out: np.ndarray
) -> None:
    """Distance fields to every waypoint with the object at ``(ox, oy)`` blocking the route.

    Args:
        free: (H, W) uint8, 1 = not a wall / static clutter.
        ox, oy: object cell (blocked).
        waypoints: (N, 2) int64 ``(x, y)`` patrol cells.
        passable: (H, W) uint8 scratch, overwritten (left equal to ``free``).
        out: (N, H, W) int16, overwritten: ``out[k]`` is the distance to waypoint ``k``.
    """
    H, W = free.shape
    for y in range(H):
        for x in range(W):
            passable[y, x] = free[y, x]
    passable[oy, ox] = 0
    for w in range(waypoints.shape[0]):
        bfs_field(passable, waypoints[w : w + 1], out[w])
    passable[oy, ox] = free[oy, ox]


@njit(cache=True)
def patrol_target(x: int, y: int, index: int, waypoints: np.ndarray) -> int:
    """Index of the waypoint to head for: the next one once ``(x, y)`` is on waypoint ``index``."""
    if waypoints[index, 0] == x and waypoints[index, 1] == y:
        return (index + 1) % waypoints.shape[0]
    return index
