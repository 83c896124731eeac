"""Action masks (int8, 1 = legal) computed from the state at the start of a step.

The step kernel validates the robot's action with :func:`robot_mask_bits`, the very function that fills
the observation's ``action_mask``, so masks and dynamics cannot disagree.

Robot: a move is masked when its target cell is outside the grid or holds a wall, the object, the
obstacle or the human; ``connect`` is masked unless the object is 4-adjacent. Once connected (transport
task) only ``connect`` (= hold) is legal. Exposed human / obstacle agents: a move is masked when the target
holds a wall, the object or another item; action 4 (stay) is always legal.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.agents.astar_human import DX, DY
from crowdgrid.gridworld.state import (
    BX,
    BY,
    HUMAN_CONNECTED,
    HX,
    HY,
    OX,
    OY,
    PHASE,
    ROBOT_CONNECTED,
    RX,
    RY,
)

__all__ = ["human_mask_bits", "obstacle_mask_bits", "robot_mask_bits", "write_masks"]


@njit(cache=True)
def _free(walls: np.ndarray, x: int, y: int) -> bool:
    H, W = walls.shape
    return 0 <= x < W and 0 <= y < H and walls[y, x] == 0


@njit(cache=True)
def robot_mask_bits(ints: np.ndarray, b: int, walls: np.ndarray) -> int:
    """Bit ``a`` set = robot action ``a`` legal in env ``b``."""
    if ints[b, ROBOT_CONNECTED]:
        return 16
    rx, ry = ints[b, RX], ints[b, RY]
    bits = 0
    for a in range(4):
        x, y = rx + DX[a], ry + DY[a]
        if not _free(walls, x, y):
            continue
        if (x == ints[b, BX] and y == ints[b, BY]) or (x == ints[b, HX] and y == ints[b, HY]):
            continue
        if x == ints[b, OX] and y == ints[b, OY]:
            continue
        bits |= 1 << a
    if abs(rx - ints[b, BX]) + abs(ry - ints[b, BY]) == 1:
        bits |= 16
    return bits


@njit(cache=True)
def human_mask_bits(ints: np.ndarray, b: int, walls: np.ndarray) -> int:
    """Bit ``a`` set = human action ``a`` legal (4 = stay/connect, always legal)."""
    if ints[b, HUMAN_CONNECTED] or ints[b, PHASE]:
        return 16
    hx, hy = ints[b, HX], ints[b, HY]
    bits = 16
    for a in range(4):
        x, y = hx + DX[a], hy + DY[a]
        if not _free(walls, x, y):
            continue
        if (x == ints[b, BX] and y == ints[b, BY]) or (x == ints[b, RX] and y == ints[b, RY]):
            continue
        if x == ints[b, OX] and y == ints[b, OY]:
            continue
        bits |= 1 << a
    return bits


@njit(cache=True)
def obstacle_mask_bits(ints: np.ndarray, b: int, walls: np.ndarray) -> int:
    """Bit ``a`` set = obstacle action ``a`` legal (4 = stay, always legal; only 4 when there is none)."""
    ox, oy = ints[b, OX], ints[b, OY]
    if ox < 0:
        return 16
    bits = 16
    for a in range(4):
        x, y = ox + DX[a], oy + DY[a]
        if not _free(walls, x, y):
            continue
        if (x == ints[b, BX] and y == ints[b, BY]) or (x == ints[b, RX] and y == ints[b, RY]):
            continue
        if x == ints[b, HX] and y == ints[b, HY]:
            continue
        bits |= 1 << a
    return bits


@njit(cache=True)
def write_masks(ints: np.ndarray, walls: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (B, 3, 5) int8 with the robot, human and obstacle masks."""
    for b in range(ints.shape[0]):
        rb = robot_mask_bits(ints, b, walls)
        hb = human_mask_bits(ints, b, walls)
        ob = obstacle_mask_bits(ints, b, walls)
        for a in range(5):
            out[b, 0, a] = (rb >> a) & 1
            out[b, 1, a] = (hb >> a) & 1
            out[b, 2, a] = (ob >> a) & 1
