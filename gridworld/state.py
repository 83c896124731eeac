"""State of B construction sites, as packed arrays (the batched core's memory layout).

Scalar per-env fields live in one int32 array ``ints`` (B, NUM_INTS) addressed by the column constants
below, so one Numba call receives the whole state; :class:`GridState` exposes them under their names.
Cells are ``(x, y)`` = (column, row) [cells]; ``(-1, -1)`` marks an absent item (obstacle off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crowdgrid.gridworld.fields import FieldCache, copy_env, new_cache

__all__ = ["COL", "GridSite", "GridState", "ITEM_ORDER", "NUM_FLOATS", "NUM_INTS"]

ITEM_ORDER = ("robot", "human", "obstacle", "object", "goal")
"""Order of the rows of :attr:`GridSite.fixed`."""

# Column indices of GridState.ints.
RX, RY, HX, HY, OX, OY, BX, BY, GX, GY = range(10)
WAYPOINT = 10  # index of the waypoint the obstacle heads for
T = 11  # steps taken this episode
ROBOT_CONNECTED = 12
HUMAN_CONNECTED = 13
PHASE = 14  # 0 = approach / connect, 1 = transport (compound moving)
TERMINATED = 15
TRUNCATED = 16
SUCCESS = 17
COLLISIONS = 18  # episode count of robot collisions (conflict rule)
MASKED_MOVES = 19  # episode count of masked robot actions
HUMAN_DECISIONS = 20  # scripted human moves decided (while not connected)
HUMAN_RANDOM = 21  # ... of which random (probability p_h)
OBSTACLE_DECISIONS = 22
OBSTACLE_RANDOM = 23
OBJECT_CELL0 = 24  # y * W + x of the object at reset (key of its distance fields)
STEP_COLLISION = 25  # 1 if the robot collided this step
STEP_MASKED = 26  # 1 if the robot's action this step was masked
STEP_CONNECT = 27  # 1 if the robot connected this step
HUMAN_REPLANNED = 28  # 1 once the human follows its re-planned field (GridState.human_field)
NUM_INTS = 29
RETURN = 0  # episode return (float column)
NUM_FLOATS = 1

COL = {
    name: value
    for name, value in dict(
        RX=RX, RY=RY, HX=HX, HY=HY, OX=OX, OY=OY, BX=BX, BY=BY, GX=GX, GY=GY, WAYPOINT=WAYPOINT, T=T,
        ROBOT_CONNECTED=ROBOT_CONNECTED, HUMAN_CONNECTED=HUMAN_CONNECTED, PHASE=PHASE, TERMINATED=TERMINATED,
        TRUNCATED=TRUNCATED, SUCCESS=SUCCESS, COLLISIONS=COLLISIONS, MASKED_MOVES=MASKED_MOVES,
        HUMAN_DECISIONS=HUMAN_DECISIONS, HUMAN_RANDOM=HUMAN_RANDOM, OBSTACLE_DECISIONS=OBSTACLE_DECISIONS,
        OBSTACLE_RANDOM=OBSTACLE_RANDOM, OBJECT_CELL0=OBJECT_CELL0, STEP_COLLISION=STEP_COLLISION,
        STEP_MASKED=STEP_MASKED, STEP_CONNECT=STEP_CONNECT, HUMAN_REPLANNED=HUMAN_REPLANNED,
    ).items()
}  # fmt: skip


@dataclass(frozen=True, slots=True)
class GridSite:
    """Static part of a site, shared (read-only) by every env built from the same layout."""

    walls: np.ndarray  # (H, W) uint8, 1 = wall / static clutter
    cells: np.ndarray  # (K, 2) int64 (x, y) free cells where random items may be placed
    object_cells: np.ndarray  # (M, 2) int64 (x, y) valid object cells (reachable, waypoints kept reachable)
    fixed: np.ndarray  # (5, 2) int64 cells drawn in the layout, rows in ITEM_ORDER, -1 = random
    waypoints: np.ndarray  # (N, 2) int64 obstacle patrol cells
    obstacle_on: bool = False  # whether the waypoint obstacle is simulated

    @property
    def height(self) -> int:
        return int(self.walls.shape[0])

    @property
    def width(self) -> int:
        return int(self.walls.shape[1])


@dataclass(slots=True)
class GridState:
    """Dynamic state of B sites (B = 1 for the PettingZoo env)."""

    site: GridSite  # static layout and tables
    ints: np.ndarray  # (B, NUM_INTS) int32 positions [cells], flags, counters, see the COL constants
    floats: np.ndarray  # (B, NUM_FLOATS) float64 episode return
    rng: np.ndarray  # (B,) uint64 SplitMix64 stream state of each env
    human_field: np.ndarray  # (B, H, W) int16 human distance [steps] after a re-plan (blocked path)
    transport_field: np.ndarray  # (B, H, W) int16 human distance to the goal in the transport phase
    fields: FieldCache  # LRU of the human / obstacle distance fields per object cell, slot of each env

    @classmethod
    def allocate(cls, site: GridSite, num_envs: int, transport: bool) -> GridState:
        shape = (num_envs, site.height, site.width) if transport else (1, 1, 1)
        ints = np.zeros((num_envs, NUM_INTS), dtype=np.int32)
        ints[:, TERMINATED] = 1  # not reset yet
        return cls(
            site=site,
            ints=ints,
            floats=np.zeros((num_envs, NUM_FLOATS), dtype=np.float64),
            rng=np.zeros(num_envs, dtype=np.uint64),
            human_field=np.full((num_envs, site.height, site.width), 32767, dtype=np.int16),
            transport_field=np.full(shape, 32767, dtype=np.int16),
            fields=new_cache(
                site.walls, site.waypoints, site.obstacle_on, num_envs, int(site.object_cells.shape[0])
            ),
        )

    @property
    def num_envs(self) -> int:
        return int(self.ints.shape[0])

    @property
    def robot(self) -> np.ndarray:
        """(B, 2) robot cells (view)."""
        return self.ints[:, RX : RY + 1]

    @property
    def human(self) -> np.ndarray:
        """(B, 2) human cells (view)."""
        return self.ints[:, HX : HY + 1]

    @property
    def obstacle(self) -> np.ndarray:
        """(B, 2) obstacle cells, (-1, -1) when off (view)."""
        return self.ints[:, OX : OY + 1]

    @property
    def object(self) -> np.ndarray:
        """(B, 2) object cells (view)."""
        return self.ints[:, BX : BY + 1]

    @property
    def goal(self) -> np.ndarray:
        """(B, 2) goal cells (view)."""
        return self.ints[:, GX : GY + 1]

    @property
    def t(self) -> np.ndarray:
        """(B,) steps taken this episode."""
        return self.ints[:, T]

    @property
    def terminated(self) -> np.ndarray:
        return self.ints[:, TERMINATED].astype(bool)

    @property
    def truncated(self) -> np.ndarray:
        return self.ints[:, TRUNCATED].astype(bool)

    @property
    def episode_return(self) -> np.ndarray:
        return self.floats[:, RETURN]

    def env(self, index: int) -> GridState:
        """A copy of env ``index`` as a B = 1 state (for rendering and look-ahead)."""
        return GridState(
            site=self.site,
            ints=self.ints[index : index + 1].copy(),
            floats=self.floats[index : index + 1].copy(),
            rng=self.rng[index : index + 1].copy(),
            human_field=self.human_field[index : index + 1].copy(),
            transport_field=self.transport_field[min(index, self.transport_field.shape[0] - 1)][None].copy(),
            fields=copy_env(self.fields, index),
        )
