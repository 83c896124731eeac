"""ASCII construction sites for the grid-world tests (``#`` wall, ``.`` free, ``R H O B G`` items).

Coordinates in the tests are ``(x, y)`` = (column, row), origin upper left, as in the env docstring.
"""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.state import BX, BY, GX, GY, HX, HY, OX, OY, RX, RY

GRID_IDS = (
    "crowdgrid/ConstructionSite-v0",
    "crowdgrid/ConstructionSiteObstacle-v0",
    "crowdgrid/ConstructionSiteTransport-v0",
)

# Robot at (2,2): left is the object, up the human, down the obstacle, right free; connect legal.
MASK_SITE = """
#####
#.H.#
#BR.#
#.OG#
#####
"""

# Robot in the upper-left corner: left and up are walls; the object is far (connect masked).
CORNER_SITE = """
######
#R...#
#....#
#..H.#
#...B#
#G...#
######
"""

# Robot and human one free cell apart in a row (same-target / swap conflicts with an exposed human).
ROW_SITE = """
#######
#R.H..#
#....B#
#G....#
#######
"""

# Scripted human (p_h = 0) walks left towards the object; the robot steps right into the same cell.
SCRIPTED_CONFLICT_SITE = """
########
#B..R.H#
#G.....#
########
"""

# Corridor: the robot blocks the human's only way to the object.
CORRIDOR_SITE = """
#######
#H.R.B#
###G###
#######
"""

# Robot parked in a pocket of the bottom wall, out of every shortest path of the interior.
POCKET_ROBOT_SITE = """
##########
#........#
#........#
#........#
#........#
#........#
#........#
#........#
#........#
####R#####
"""

# Robot, object and connected human in a pocket row, the interior free for the obstacle's patrol.
PATROL_SITE = """
##########
#........#
#........#
#........#
#........#
#........#
#........#
#........#
#.......G#
##RBH#####
##########
"""

# Robot and human both next to the object; the goal 4 steps from the human.
TRANSPORT_SITE = """
########
#......#
#.RBH..#
#......#
#.....G#
########
"""

# A site where every path from the robot to the object is walled off.
UNREACHABLE_SITE = """
#######
#R.#..#
#..#.B#
#..#H.#
#G.#..#
#######
"""


def _cells(env) -> dict[str, tuple[int, int]]:
    """Current item cells of a B = 1 env (PettingZoo or single-agent)."""
    row = env.grid_state.ints[0]
    out = {
        "robot": (int(row[RX]), int(row[RY])),
        "human": (int(row[HX]), int(row[HY])),
        "object": (int(row[BX]), int(row[BY])),
        "goal": (int(row[GX]), int(row[GY])),
    }
    if row[OX] >= 0:
        out["obstacle"] = (int(row[OX]), int(row[OY]))
    return out


def _reference_robot_mask(env) -> np.ndarray:
    """The mask rule (a move into an object, wall, obstacle or human is masked; connect is masked unless the
    object is 4-adjacent to the robot), written out independently of the core."""
    c = _cells(env)
    walls = env.grid_state.site.walls
    row = env.grid_state.ints[0]
    if row[12]:  # ROBOT_CONNECTED
        return np.array([0, 0, 0, 0, 1], dtype=np.int8)
    x, y = c["robot"]
    mask = np.zeros(5, dtype=np.int8)
    blocked = {c["object"], c["human"], c.get("obstacle")}
    for a, (dx, dy) in enumerate([(-1, 0), (1, 0), (0, -1), (0, 1)]):
        tx, ty = x + dx, y + dy
        inside = 0 <= tx < walls.shape[1] and 0 <= ty < walls.shape[0]
        mask[a] = int(inside and not walls[ty, tx] and (tx, ty) not in blocked)
    bx, by = c["object"]
    mask[4] = int(abs(x - bx) + abs(y - by) == 1)
    return mask


SITES = {
    name.removesuffix("_SITE").lower(): value
    for name, value in dict(globals()).items()
    if name.endswith("_SITE")
}


@pytest.fixture(scope="session")
def sites() -> dict[str, str]:
    """The ASCII maps above by short name (``sites["row"]`` is ``ROW_SITE``)."""
    return SITES


@pytest.fixture(scope="session")
def cells():
    """``cells(env)`` -> dict item -> (x, y) of a B = 1 env."""
    return _cells


@pytest.fixture(scope="session")
def ref_mask():
    """``ref_mask(env)`` -> the robot mask recomputed from the state by the env's masking rule."""
    return _reference_robot_mask


@pytest.fixture(scope="session")
def grid_ids() -> tuple[str, ...]:
    return GRID_IDS


@pytest.fixture(scope="session")
def make_env():
    """``make_env(layout, **config)`` -> reset PettingZoo parallel env (seed 0)."""

    def _make(layout=None, seed=0, **config):
        if layout is not None:
            config["layout"] = layout
        env = construction_site_v0.parallel_env(**config)
        env.reset(seed=seed)
        return env

    return _make
