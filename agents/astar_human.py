"""A* site worker for the construction-site grid world: shortest paths as precomputed BFS distance fields.

Reference: P. E. Hart, N. J. Nilsson, B. Raphael, "A Formal Basis for the Heuristic Determination of Minimum
Cost Paths", IEEE Trans. SSC 4(2), 1968 (A*), and the CONCERT grid-world seed (human walks an A* path to a
free cell next to the object, with probability ``p_h`` a random move instead).

Deviation (documented, equivalent): on a 4-connected unit-cost grid A* with an exact heuristic expands only
cells on a shortest path, so instead of calling ``networkx.astar_path`` every step (24-240 us a call) we
compute the exact distance field to the target set with a breadth-first search and let the worker descend
it. Fields are built on demand, one (H, W) int16 array per object cell, and kept in a small per-state LRU
(:mod:`crowdgrid.gridworld.fields`), so memory is O(H * W) per cached cell instead of a (H * W)^2 table.
A blocked next hop is re-planned locally: the worker takes another neighbour that is
also one step closer, and waits if every such neighbour is occupied. Cells are ``(x, y)``, arrays ``[y, x]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["DX", "DY", "UNREACHABLE", "bfs_field", "descend", "human_field"]

UNREACHABLE = np.int16(32767)
"""Distance value of cells that cannot reach the target set."""
DX = np.array([-1, 1, 0, 0, 0], dtype=np.int64)
"""x offset of action 0 left, 1 right, 2 up, 3 down, 4 stay/connect."""
DY = np.array([0, 0, -1, 1, 0], dtype=np.int64)
"""y offset of the same actions (y grows downwards)."""


@njit(cache=True)
def bfs_field(passable: np.ndarray, sources: np.ndarray, out: np.ndarray) -> None:
    """Breadth-first distance field [steps] from the ``sources`` cells over ``passable`` cells.

    Args:
        passable: (H, W) uint8, 1 = a walker may stand there.
        sources: (K, 2) int64 ``(x, y)`` target cells (distance 0); impassable sources are skipped.
        out: (H, W) int16, overwritten; unreachable cells get ``UNREACHABLE``.
    """
    H, W = passable.shape
    for y in range(H):
        for x in range(W):
            out[y, x] = 32767
    queue = np.empty(H * W, dtype=np.int64)
    head = 0
    tail = 0
    for k in range(sources.shape[0]):
        x, y = sources[k, 0], sources[k, 1]
        if 0 <= x < W and 0 <= y < H and passable[y, x] and out[y, x] != 0:
            out[y, x] = 0
            queue[tail] = y * W + x
            tail += 1
    while head < tail:
        c = queue[head]
        head += 1
        y, x = c // W, c % W
        d = out[y, x] + 1
        for a in range(4):
            nx, ny = x + DX[a], y + DY[a]
            if 0 <= nx < W and 0 <= ny < H and passable[ny, nx] and out[ny, nx] > d:
                out[ny, nx] = d
                queue[tail] = ny * W + nx
                tail += 1


@njit(cache=True)
def descend(field: np.ndarray, x: int, y: int, bx0: int, by0: int, bx1: int, by1: int) -> int:
    """Next action (0-3) one step down ``field`` from ``(x, y)``, avoiding the cells ``(bx0, by0)`` and
    ``(bx1, by1)`` when another descending neighbour exists; 4 (stay) at a target or when unreachable.

    Neighbours are tried in action order (left, right, up, down). If every descending neighbour is blocked
    the first one is returned anyway (the caller's blocking rule then drops the move), so a swap with a
    moving robot can still be detected.
    """
    H, W = field.shape
    d = field[y, x]
    if d == 0 or d >= 32767:
        return 4
    first = 4
    for a in range(4):
        nx, ny = x + DX[a], y + DY[a]
        if 0 <= nx < W and 0 <= ny < H and field[ny, nx] == d - 1:
            if (nx == bx0 and ny == by0) or (nx == bx1 and ny == by1):
                if first == 4:
                    first = a
                continue
            return a
    return first


@njit(cache=True)
def human_field(free: np.ndarray, ox: int, oy: int, passable: np.ndarray, out: np.ndarray) -> None:
    """Distance field of the human for an object at ``(ox, oy)``: BFS to the free cells 4-adjacent to it.

    Args:
        free: (H, W) uint8, 1 = not a wall / static clutter.
        ox, oy: object cell; it is blocked while the field is built.
        passable: (H, W) uint8 scratch, overwritten (left equal to ``free``).
        out: (H, W) int16, overwritten; cells that cannot reach the object get ``UNREACHABLE``.
    """
    H, W = free.shape
    for y in range(H):
        for x in range(W):
            passable[y, x] = free[y, x]
    passable[oy, ox] = 0
    sources = np.empty((4, 2), dtype=np.int64)
    for a in range(4):
        sources[a, 0] = ox + DX[a]
        sources[a, 1] = oy + DY[a]
    bfs_field(passable, sources, out)
    passable[oy, ox] = free[oy, ox]
