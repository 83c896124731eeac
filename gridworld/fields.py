"""Per-state LRU of the human's and the obstacle's BFS distance fields, keyed by the object cell.

The scripted human descends the distance field to the free neighbours of the episode's object, and the
obstacle the fields to each waypoint with the object blocking (:mod:`crowdgrid.agents.astar_human`,
:mod:`crowdgrid.agents.waypoint_obstacle`). The object cell is fixed for an episode, so the fields are
built once at reset, on demand, and kept in ``C`` slots: memory is ``C * (1 + N) * H * W`` int16 instead of
the ``(H * W)^2`` table of every cell. Slots held by a live env are never evicted (``C > B`` whenever more
than ``B`` object cells exist), the least recently used free slot is. The fields are a pure function of
the cell, so which slot holds them has no effect on an episode.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from crowdgrid.agents.astar_human import human_field
from crowdgrid.agents.waypoint_obstacle import obstacle_fields

__all__ = ["FieldCache", "acquire", "cache_capacity", "new_cache"]

SLOT_BUDGET_BYTES = 32 * 2**20
"""Memory the spare (not held) slots of one state may use [bytes]."""
MAX_SPARE_SLOTS = 64
"""Upper bound on spare slots, whatever the grid size."""


class FieldCache(NamedTuple):
    """LRU slots of distance fields (one Numba argument)."""

    free: np.ndarray  # (H, W) uint8, 1 = not a wall
    waypoints: np.ndarray  # (N, 2) int64 patrol cells (N = 0 when the obstacle is off)
    keys: np.ndarray  # (C,) int64 object cell y * W + x held by each slot, -1 = empty
    stamps: np.ndarray  # (C,) int64 last use of each slot (LRU clock value)
    clock: np.ndarray  # (1,) int64 LRU clock
    human: np.ndarray  # (C, H, W) int16 human distance [steps] to the object's free neighbours
    obstacle: np.ndarray  # (C, N, H, W) int16 obstacle distance [steps] to each waypoint
    slot: np.ndarray  # (B,) int64 slot of each env's object cell, -1 = none yet
    scratch: np.ndarray  # (H, W) uint8 passable cells while a field is built


def cache_capacity(num_envs: int, num_cells: int, height: int, width: int, num_waypoints: int) -> int:
    """Slots for ``num_envs`` envs over ``num_cells`` object cells: every cell when they fit, else the
    held ones plus spare slots within :data:`SLOT_BUDGET_BYTES` (at least one)."""
    slot_bytes = 2 * (1 + num_waypoints) * height * width
    spare = max(1, min(MAX_SPARE_SLOTS, SLOT_BUDGET_BYTES // slot_bytes))
    return max(1, min(num_cells, num_envs + spare))


def new_cache(
    walls: np.ndarray, waypoints: np.ndarray, obstacle_on: bool, num_envs: int, num_cells: int, capacity=None
) -> FieldCache:
    """An empty cache for ``num_envs`` envs (``capacity`` default: :func:`cache_capacity`)."""
    H, W = walls.shape
    wp = np.ascontiguousarray(waypoints if obstacle_on else np.zeros((0, 2)), dtype=np.int64)
    C = cache_capacity(num_envs, num_cells, H, W, wp.shape[0]) if capacity is None else int(capacity)
    return FieldCache(
        free=(1 - walls).astype(np.uint8),
        waypoints=wp,
        keys=np.full(C, -1, dtype=np.int64),
        stamps=np.zeros(C, dtype=np.int64),
        clock=np.zeros(1, dtype=np.int64),
        human=np.full((C, H, W), 32767, dtype=np.int16),
        obstacle=np.full((C, wp.shape[0], H, W), 32767, dtype=np.int16),
        slot=np.full(num_envs, -1, dtype=np.int64),
        scratch=np.empty((H, W), dtype=np.uint8),
    )


def copy_env(cache: FieldCache, index: int) -> FieldCache:
    """A two-slot cache for env ``index`` alone, holding its current fields (for B = 1 state copies)."""
    H, W = cache.free.shape
    out = new_cache(1 - cache.free, cache.waypoints, cache.waypoints.shape[0] > 0, 1, 2, capacity=2)
    s = int(cache.slot[index])
    if s >= 0:
        out.keys[0] = cache.keys[s]
        out.human[0] = cache.human[s]
        out.obstacle[0] = cache.obstacle[s]
        out.slot[0] = 0
    return out


@njit(cache=True)
def acquire(cache: FieldCache, x: int, y: int) -> int:
    """Slot holding the fields of the object cell ``(x, y)``, building them on a miss (LRU eviction of a
    slot no env holds)."""
    W = cache.free.shape[1]
    key = y * W + x
    keys = cache.keys
    C = keys.shape[0]
    cache.clock[0] += 1
    for i in range(C):
        if keys[i] == key:
            cache.stamps[i] = cache.clock[0]
            return i
    victim = -1
    for i in range(C):
        if keys[i] < 0:
            victim = i
            break
    if victim < 0:
        best = np.int64(2**62)
        for i in range(C):
            held = False
            for b in range(cache.slot.shape[0]):
                if cache.slot[b] == i:
                    held = True
                    break
            if not held and cache.stamps[i] < best:
                best = cache.stamps[i]
                victim = i
    keys[victim] = key
    cache.stamps[victim] = cache.clock[0]
    human_field(cache.free, x, y, cache.scratch, cache.human[victim])
    if cache.waypoints.shape[0] > 0:
        obstacle_fields(cache.free, x, y, cache.waypoints, cache.scratch, cache.obstacle[victim])
    return victim
