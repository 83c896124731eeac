"""Batched core of the construction-site grid world: every rule of the world, over B envs in arrays.

Pure numpy + Numba (no PettingZoo / Gymnasium / Ray). The PettingZoo env, the single-agent Gymnasium env
and the VectorEnv are thin shells over :class:`GridCore` (the PettingZoo env is B = 1), so there is one
implementation of the rules.

Step (masks, dynamics, rewards), all proposals from the state at the start of the step:

1. Robot: the action is checked against :func:`~crowdgrid.gridworld.masks.robot_mask_bits`; a masked
   action is an illegal *masked move* (robot stays).
2. Human: not yet connected -> with probability ``p_h`` a uniform move in {left, right, up, down, stay},
   else the next hop down its BFS distance field to a free cell next to the object (A*, see
   :mod:`crowdgrid.agents.astar_human`). If every shortest step is blocked by the robot or the obstacle
   the path is re-planned around their current cells (BFS, to the object's still-free neighbours); if
   there is no such path it waits. A move into a wall / the object / an occupied cell is dropped.
3. Obstacle: heads for its current waypoint (the next one once reached, cyclically; ours: a waypoint held
   by the human or robot next to it also counts as reached, so the two cannot wait on each other
   forever), random with ``p_o``.
4. Conflicts (ours): robot and a moving item with the same target, or a swap (the robot's masked move into
   the item's cell while the item moves into the robot's cell), is a *collision*: illegal action, cost
   1.0, neither moves. A target that is a cell occupied at the start of the step is dropped. Human and
   obstacle with the same target: the human moves, the obstacle waits (ours).
5. Rewards: ``reward_step`` always, ``reward_illegal`` on a collision or masked move, ``reward_connect`` on
   the connect; ``reward_goal`` when the transported object reaches the goal.
6. Connect task: terminated on connect. Transport task (ours): once robot and human are both connected,
   the human walks a shortest path to the goal (BFS from the goal with the object and robot cells blocked,
   re-planned every step; if the compound itself walls the goal in, the human first leads to any free
   neighbour) and the object and the robot follow as a chain (object into the human's previous cell,
   robot into the object's); terminated when the object is on the goal. Truncated when
   ``t == max_steps`` and not terminated.

Randomness: each env owns a SplitMix64 stream (``GridState.rng``, :mod:`crowdgrid.agents.rng`) seeded by
the adapter from its ``np.random.Generator``; reset placement and the human / obstacle random moves draw from
it, so an env's episode depends only on its seed, whatever B (this is what makes the B = 1 env and the batch
agree).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.agents.astar_human import DX, DY, bfs_field, descend
from crowdgrid.agents.rng import splitmix_randint as _randint
from crowdgrid.agents.rng import splitmix_random as _rand
from crowdgrid.agents.waypoint_obstacle import patrol_target
from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.fields import acquire
from crowdgrid.gridworld.layouts import site_for
from crowdgrid.gridworld.masks import _free, robot_mask_bits, write_masks
from crowdgrid.gridworld.state import (
    BX,
    BY,
    COLLISIONS,
    GX,
    GY,
    HUMAN_CONNECTED,
    HUMAN_DECISIONS,
    HUMAN_RANDOM,
    HUMAN_REPLANNED,
    HX,
    HY,
    MASKED_MOVES,
    OBJECT_CELL0,
    OBSTACLE_DECISIONS,
    OBSTACLE_RANDOM,
    OX,
    OY,
    PHASE,
    RETURN,
    ROBOT_CONNECTED,
    RX,
    RY,
    STEP_COLLISION,
    STEP_CONNECT,
    STEP_MASKED,
    SUCCESS,
    TERMINATED,
    TRUNCATED,
    WAYPOINT,
    GridState,
    T,
)

__all__ = ["CHANNELS", "GridCore", "crop", "observe", "reset_batch", "step_batch"]

CHANNELS = ("empty", "wall", "robot", "human", "obstacle", "object", "goal")
"""Observation channels (one-hot per item type; a cell with no item has ``empty`` = 1)."""
FLAG_CHANNELS = ("robot_connected", "human_connected")
"""Extra constant channels when ``connected_flags`` is on."""

# params (float64) indices
P_H, P_O, R_STEP, R_ILLEGAL, R_CONNECT, R_GOAL, MAX_STEPS, OBSTACLE_ON, TRANSPORT, EXT_HUMAN, EXT_OBSTACLE = (
    range(11)
)
NUM_PARAMS = 11


@njit(cache=True)
def _reset_one(b, ints, floats, rng, walls, cells, object_cells, fixed, fields, params) -> None:
    W = walls.shape[1]
    fields.slot[b] = -1  # the last episode's fields may be evicted now
    slot = -1
    ints[b, :] = 0
    floats[b, :] = 0.0
    if params[OBSTACLE_ON] > 0:
        ox, oy = fixed[2, 0], fixed[2, 1]
    else:
        ox, oy = -1, -1
    n_cells = cells.shape[0]
    bx = by = rx = ry = hx = hy = gx = gy = -1
    for _attempt in range(10000):
        if fixed[3, 0] >= 0:
            bx, by = fixed[3, 0], fixed[3, 1]
        else:
            k = _randint(rng, b, object_cells.shape[0])
            bx, by = object_cells[k, 0], object_cells[k, 1]
        slot = acquire(fields, bx, by)
        field = fields.human[slot]
        ok = True
        if fixed[0, 0] >= 0:
            rx, ry = fixed[0, 0], fixed[0, 1]
        else:
            ok = False
            for _ in range(1000):
                k = _randint(rng, b, n_cells)
                rx, ry = cells[k, 0], cells[k, 1]
                if (rx == bx and ry == by) or field[ry, rx] >= 32767:
                    continue
                ok = True
                break
        if not ok:
            continue
        if fixed[1, 0] >= 0:
            hx, hy = fixed[1, 0], fixed[1, 1]
        else:
            ok = False
            for _ in range(1000):
                k = _randint(rng, b, n_cells)
                hx, hy = cells[k, 0], cells[k, 1]
                if (hx == bx and hy == by) or (hx == rx and hy == ry) or field[hy, hx] >= 32767:
                    continue
                ok = True
                break
        if not ok:
            continue
        if fixed[4, 0] >= 0:
            gx, gy = fixed[4, 0], fixed[4, 1]
        else:
            ok = False
            for _ in range(1000):
                k = _randint(rng, b, n_cells)
                gx, gy = cells[k, 0], cells[k, 1]
                if (gx == bx and gy == by) or (gx == rx and gy == ry) or (gx == hx and gy == hy):
                    continue
                ok = True
                break
        if not ok:
            continue
        # the object needs a free neighbour (or the robot already next to it)
        free_nb = abs(rx - bx) + abs(ry - by) == 1
        for a in range(4):
            x, y = bx + DX[a], by + DY[a]
            if _free(walls, x, y) and not (x == hx and y == hy) and not (x == ox and y == oy):
                free_nb = True
        if free_nb:
            break
    ints[b, RX], ints[b, RY] = rx, ry
    ints[b, HX], ints[b, HY] = hx, hy
    ints[b, OX], ints[b, OY] = ox, oy
    ints[b, BX], ints[b, BY] = bx, by
    ints[b, GX], ints[b, GY] = gx, gy
    ints[b, OBJECT_CELL0] = by * W + bx
    fields.slot[b] = slot
    if abs(hx - bx) + abs(hy - by) == 1:
        ints[b, HUMAN_CONNECTED] = 1


@njit(cache=True)
def _passable(walls, out, x0, y0, x1, y1, x2, y2) -> None:
    """``out`` = 1 on free cells, 0 on walls and on the (up to three, x < 0 = none) given cells."""
    H, W = walls.shape
    for y in range(H):
        for x in range(W):
            out[y, x] = 1 - walls[y, x]
    out[y0, x0] = 0
    out[y1, x1] = 0
    if x2 >= 0:
        out[y2, x2] = 0


@njit(cache=True)
def _replan(walls, bx, by, rx, ry, ox, oy, out) -> None:
    """Re-plan the human when its next step is blocked by the robot or the obstacle: BFS field ``out`` to
    the object's neighbours with their current cells removed. The human follows it (a cached path, no
    oscillation) until it is blocked again."""
    passable = np.empty(walls.shape, dtype=np.uint8)
    _passable(walls, passable, bx, by, rx, ry, ox, oy)
    sources = np.empty((4, 2), dtype=np.int64)
    for a in range(4):
        sources[a, 0] = bx + DX[a]
        sources[a, 1] = by + DY[a]
    bfs_field(passable, sources, out)


@njit(cache=True)
def _transport_field(walls, ints, b, out) -> None:
    """Transport phase: the human's BFS distance to the goal with the object and robot cells blocked
    (recomputed every transport step, so the trailing chain is always routed around)."""
    passable = np.empty(walls.shape, dtype=np.uint8)
    _passable(walls, passable, ints[b, BX], ints[b, BY], ints[b, RX], ints[b, RY], -1, -1)
    goal = np.empty((1, 2), dtype=np.int64)
    goal[0, 0] = ints[b, GX]
    goal[0, 1] = ints[b, GY]
    bfs_field(passable, goal, out)


@njit(cache=True)
def _step_one(b, ints, floats, rng, hfield, tfield, walls, waypoints, fields, params, actions, reward, cost):
    r = params[R_STEP]
    c = 0.0
    ints[b, STEP_COLLISION] = 0
    ints[b, STEP_MASKED] = 0
    ints[b, STEP_CONNECT] = 0
    rx, ry, hx, hy = ints[b, RX], ints[b, RY], ints[b, HX], ints[b, HY]
    ox, oy, bx, by = ints[b, OX], ints[b, OY], ints[b, BX], ints[b, BY]
    phase = ints[b, PHASE]

    # 1. robot proposal, validated by the mask function
    bits = robot_mask_bits(ints, b, walls)
    a = actions[b, 0]
    r_move = False
    r_tx, r_ty = rx, ry
    masked = False
    connect = False
    att_x, att_y = -99, -99
    if (bits >> a) & 1:
        if a < 4:
            r_move = True
            r_tx, r_ty = rx + DX[a], ry + DY[a]
        elif not ints[b, ROBOT_CONNECTED]:
            connect = True
    else:
        masked = True
        if a < 4 and not ints[b, ROBOT_CONNECTED]:  # a connected robot is held by the compound: no swap
            att_x, att_y = rx + DX[a], ry + DY[a]
    collided = False

    # 2. human proposal
    h_move = False
    h_tx, h_ty = hx, hy
    if phase == 0 and not ints[b, HUMAN_CONNECTED]:
        if params[EXT_HUMAN] > 0:
            d = actions[b, 1]
        else:
            ints[b, HUMAN_DECISIONS] += 1
            if _rand(rng, b) < params[P_H]:
                ints[b, HUMAN_RANDOM] += 1
                d = _randint(rng, b, 5)
            else:
                replanned = ints[b, HUMAN_REPLANNED] != 0
                if replanned and hfield[b, hy, hx] >= 32767:
                    _replan(walls, bx, by, rx, ry, ox, oy, hfield[b])  # the blockers may have moved
                if replanned:
                    d = descend(hfield[b], hx, hy, rx, ry, ox, oy)
                else:
                    d = descend(fields.human[fields.slot[b]], hx, hy, rx, ry, ox, oy)
                if d < 4:
                    tx, ty = hx + DX[d], hy + DY[d]
                    if (tx == rx and ty == ry) or (tx == ox and ty == oy):
                        _replan(walls, bx, by, rx, ry, ox, oy, hfield[b])
                        ints[b, HUMAN_REPLANNED] = 1
                        d = descend(hfield[b], hx, hy, rx, ry, ox, oy)
        if d < 4:
            tx, ty = hx + DX[d], hy + DY[d]
            if not _free(walls, tx, ty) or (tx == bx and ty == by) or (tx == ox and ty == oy):
                pass
            elif tx == rx and ty == ry:
                if att_x == hx and att_y == hy:
                    collided = True  # swap
            else:
                h_move = True
                h_tx, h_ty = tx, ty
    elif phase == 1:
        field = tfield[b]
        _transport_field(walls, ints, b, field)
        if field[hy, hx] == 0 or field[hy, hx] >= 32767:
            # on the goal: step off it so the object follows onto it; goal walled in by the compound itself
            # (e.g. under the robot): lead to any free cell first
            d = 4
            for k in range(4):
                tx, ty = hx + DX[k], hy + DY[k]
                taken = (tx == bx and ty == by) or (tx == rx and ty == ry) or (tx == ox and ty == oy)
                if _free(walls, tx, ty) and not taken:
                    d = k
                    break
        else:
            d = descend(field, hx, hy, ox, oy, ox, oy)
        if d < 4:
            tx, ty = hx + DX[d], hy + DY[d]
            taken = (tx == bx and ty == by) or (tx == rx and ty == ry) or (tx == ox and ty == oy)
            if _free(walls, tx, ty) and not taken:
                h_move = True
                h_tx, h_ty = tx, ty

    # 3. obstacle proposal
    o_move = False
    o_tx, o_ty = ox, oy
    if ox >= 0:
        if params[EXT_OBSTACLE] > 0:
            d = actions[b, 2]
        else:
            wp = patrol_target(ox, oy, ints[b, WAYPOINT], waypoints)
            wx, wy = waypoints[wp, 0], waypoints[wp, 1]
            held = (wx == hx and wy == hy) or (wx == rx and wy == ry)
            if (
                held and abs(wx - ox) + abs(wy - oy) == 1
            ):  # ours: a held waypoint next to it counts as reached
                wp = (wp + 1) % waypoints.shape[0]
            ints[b, WAYPOINT] = wp
            ints[b, OBSTACLE_DECISIONS] += 1
            if _rand(rng, b) < params[P_O]:
                ints[b, OBSTACLE_RANDOM] += 1
                d = _randint(rng, b, 5)
            else:
                d = descend(fields.obstacle[fields.slot[b], wp], ox, oy, rx, ry, hx, hy)
        if d < 4:
            tx, ty = ox + DX[d], oy + DY[d]
            if not _free(walls, tx, ty) or (tx == bx and ty == by) or (tx == hx and ty == hy):
                pass
            elif tx == rx and ty == ry:
                if att_x == ox and att_y == oy:
                    collided = True  # swap
            else:
                o_move = True
                o_tx, o_ty = tx, ty

    # 4. conflicts
    if r_move:
        if h_move and h_tx == r_tx and h_ty == r_ty:
            collided = True
            h_move = False
            r_move = False
        if o_move and o_tx == r_tx and o_ty == r_ty:
            collided = True
            o_move = False
            r_move = False
    if h_move and o_move and h_tx == o_tx and h_ty == o_ty:
        o_move = False
    if collided:
        masked = False

    # apply
    if phase == 1:
        if h_move:
            ints[b, BX], ints[b, BY] = hx, hy
            ints[b, RX], ints[b, RY] = bx, by
            ints[b, HX], ints[b, HY] = h_tx, h_ty
    else:
        if r_move:
            ints[b, RX], ints[b, RY] = r_tx, r_ty
        if h_move:
            ints[b, HX], ints[b, HY] = h_tx, h_ty
    if o_move:
        ints[b, OX], ints[b, OY] = o_tx, o_ty

    # 5. events and rewards
    if phase == 0 and not ints[b, HUMAN_CONNECTED] and abs(ints[b, HX] - bx) + abs(ints[b, HY] - by) == 1:
        ints[b, HUMAN_CONNECTED] = 1
    if connect:
        ints[b, ROBOT_CONNECTED] = 1
        ints[b, STEP_CONNECT] = 1
        r += params[R_CONNECT]
        if params[TRANSPORT] == 0:
            ints[b, TERMINATED] = 1
            ints[b, SUCCESS] = 1
    if collided:
        ints[b, STEP_COLLISION] = 1
        ints[b, COLLISIONS] += 1
        r += params[R_ILLEGAL]
        c = 1.0
    elif masked:
        ints[b, STEP_MASKED] = 1
        ints[b, MASKED_MOVES] += 1
        r += params[R_ILLEGAL]
    if phase == 1 and ints[b, BX] == ints[b, GX] and ints[b, BY] == ints[b, GY]:
        ints[b, TERMINATED] = 1
        ints[b, SUCCESS] = 1
        r += params[R_GOAL]
    if params[TRANSPORT] > 0 and phase == 0 and ints[b, ROBOT_CONNECTED] and ints[b, HUMAN_CONNECTED]:
        ints[b, PHASE] = 1

    ints[b, T] += 1
    if not ints[b, TERMINATED] and ints[b, T] >= params[MAX_STEPS]:
        ints[b, TRUNCATED] = 1
    floats[b, RETURN] += r
    reward[b] = r
    cost[b] = c


@njit(cache=True)
def step_batch(
    ints, floats, rng, hfield, tfield, walls, cells, object_cells, fixed, waypoints, fields, params,
    actions, reward, cost, autoreset,
):  # fmt: skip
    """Advance every env one step. Finished envs are reset instead when ``autoreset`` (reward 0, cost 0),
    else left untouched."""
    for b in range(ints.shape[0]):
        if ints[b, TERMINATED] or ints[b, TRUNCATED]:
            reward[b] = 0.0
            cost[b] = 0.0
            if autoreset:
                _reset_one(b, ints, floats, rng, walls, cells, object_cells, fixed, fields, params)
            continue
        _step_one(
            b,
            ints,
            floats,
            rng,
            hfield,
            tfield,
            walls,
            waypoints,
            fields,
            params,
            actions,
            reward,
            cost,
        )


@njit(cache=True)
def reset_batch(ints, floats, rng, walls, cells, object_cells, fixed, fields, params, mask) -> None:
    """Reset the envs where ``mask`` (B,) is true, drawing the placement from their own streams."""
    for b in range(ints.shape[0]):
        if mask[b]:
            _reset_one(b, ints, floats, rng, walls, cells, object_cells, fixed, fields, params)


@njit(cache=True)
def observe(ints, base, out, flags) -> None:
    """Write the one-hot observation (B, H, W, L) float32 into ``out`` (``base`` = static channels)."""
    H, W, L = base.shape
    for b in range(ints.shape[0]):
        rc = np.float32(ints[b, ROBOT_CONNECTED])
        hc = np.float32(ints[b, HUMAN_CONNECTED])
        for y in range(H):
            for x in range(W):
                for k in range(7):
                    out[b, y, x, k] = base[y, x, k]
                if flags:
                    out[b, y, x, 7] = rc
                    out[b, y, x, 8] = hc
        for col, channel in ((GX, 6), (BX, 5), (RX, 2), (HX, 3), (OX, 4)):  # (x column, channel); y = x + 1
            x, y = ints[b, col], ints[b, col + 1]
            if x >= 0:
                out[b, y, x, 0] = 0.0
                out[b, y, x, channel] = 1.0


@njit(cache=True)
def crop(obs, ints, radius, out) -> None:
    """Egocentric ``(2r+1, 2r+1, L)`` windows of ``obs`` centred on each robot; outside the grid = wall."""
    B, H, W, L = obs.shape
    size = 2 * radius + 1
    for b in range(B):
        cx, cy = ints[b, RX], ints[b, RY]
        for j in range(size):
            y = cy - radius + j
            for i in range(size):
                x = cx - radius + i
                if 0 <= x < W and 0 <= y < H:
                    for k in range(L):
                        out[b, j, i, k] = obs[b, y, x, k]
                else:
                    for k in range(L):
                        out[b, j, i, k] = 0.0
                    out[b, j, i, 1] = 1.0


@njit(cache=True)
def step_observe(
    ints, floats, rng, hfield, tfield, walls, cells, object_cells, fixed, waypoints, fields, params,
    actions, reward, cost, autoreset, base, obs, masks, flags,
):  # fmt: skip
    """:func:`step_batch`, then the observations and masks of every env (one dispatch per step)."""
    step_batch(
        ints, floats, rng, hfield, tfield, walls, cells, object_cells, fixed, waypoints, fields,
        params, actions, reward, cost, autoreset,
    )  # fmt: skip
    observe(ints, base, obs, flags)
    write_masks(ints, walls, masks)


class GridCore:
    """B construction sites with their output buffers (pure numpy; the adapters' only dependency).

    Buffers are overwritten by every call: ``obs`` (B, H, W, L) float32, ``masks`` (B, 3, 5) int8 (robot,
    human, obstacle), ``reward`` (B,) float64, ``cost`` (B,) float32. ``actions`` (B, 3) int64 is the input
    buffer (robot, human, obstacle; the last two are read only when exposed).
    """

    def __init__(self, config: GridConfig, num_envs: int = 1) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.config = config
        self.site = site_for(config)
        self.num_envs = num_envs
        transport = config.task == "transport"
        self.state = GridState.allocate(self.site, num_envs, transport)
        self.params = np.zeros(NUM_PARAMS, dtype=np.float64)
        self.params[[P_H, P_O, R_STEP, R_ILLEGAL, R_CONNECT, R_GOAL, MAX_STEPS]] = (
            config.p_h, config.p_o, config.reward_step, config.reward_illegal, config.reward_connect,
            config.reward_goal, config.max_steps,
        )  # fmt: skip
        self.params[OBSTACLE_ON] = float(config.obstacle_on)
        self.params[TRANSPORT] = float(transport)
        self.params[EXT_HUMAN] = float(config.expose_human)
        self.params[EXT_OBSTACLE] = float(config.expose_obstacle and config.obstacle_on)
        self.flags = bool(config.connected_flags)
        self.channels = CHANNELS + (FLAG_CHANNELS if self.flags else ())
        H, W = self.site.height, self.site.width
        base = np.zeros((H, W, len(self.channels)), dtype=np.float32)
        base[:, :, 1] = self.site.walls
        base[:, :, 0] = 1 - self.site.walls
        self.base = base
        self.obs = np.zeros((num_envs, H, W, len(self.channels)), dtype=np.float32)
        r = config.egocentric
        self.view = (
            np.zeros((num_envs, 2 * r + 1, 2 * r + 1, len(self.channels)), dtype=np.float32)
            if r
            else self.obs
        )
        """Per-env observation the adapters expose: the global grid, or its egocentric crop."""
        shape = self.view.shape[1:]
        self.obs_shape = (int(np.prod(shape)),) if config.flat_observation else shape
        """Per-env observation shape the adapters expose."""
        self.masks = np.zeros((num_envs, 3, 5), dtype=np.int8)
        self.reward = np.zeros(num_envs, dtype=np.float64)
        self.cost = np.zeros(num_envs, dtype=np.float32)
        self.actions = np.full((num_envs, 3), 4, dtype=np.int64)
        self._cache: dict[tuple, tuple] = {}  # argument tuples of the kernels (buffers are reused in place)
        self._cache_for: GridState | None = None

    def seed(self, index: int, generator: np.random.Generator) -> None:
        """Seed env ``index``'s stream from ``generator`` (one draw)."""
        self.state.rng[index] = generator.integers(0, 2**64, dtype=np.uint64)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Reset the envs in ``mask`` (None = all) and refresh observations and masks."""
        if mask is None:
            mask = np.ones(self.num_envs, dtype=np.bool_)
        s, site = self.state, self.site
        reset_batch(
            s.ints, s.floats, s.rng, site.walls, site.cells, site.object_cells, site.fixed, s.fields,
            self.params, mask,
        )  # fmt: skip
        observe(s.ints, self.base, self.obs, self.flags)
        write_masks(s.ints, site.walls, self.masks)
        if self.config.egocentric:
            crop(self.obs, s.ints, self.config.egocentric, self.view)

    def _args(self, autoreset: bool, observe_too: bool) -> tuple:
        s, site = self.state, self.site
        args = (
            s.ints, s.floats, s.rng, s.human_field, s.transport_field, site.walls, site.cells,
            site.object_cells, site.fixed, site.waypoints, s.fields, self.params,
            self.actions, self.reward, self.cost, autoreset,
        )  # fmt: skip
        if observe_too:
            args += (self.base, self.obs, self.masks, self.flags)
        return args

    def _cached(self, autoreset: bool, observe_too: bool) -> tuple:
        if self._cache_for is not self.state:  # the state object was replaced (e.g. a restored copy)
            self._cache = {}
            self._cache_for = self.state
        args = self._cache.get((autoreset, observe_too))
        if args is None or args[0] is not self.state.ints:
            args = self._cache[(autoreset, observe_too)] = self._args(autoreset, observe_too)
        return args

    def step(self, autoreset: bool = False) -> None:
        """Step with ``self.actions``; refresh ``obs`` (and ``view``), ``masks``, ``reward``, ``cost``."""
        step_observe(*self._cached(autoreset, True))
        if self.config.egocentric:
            crop(self.obs, self.state.ints, self.config.egocentric, self.view)

    def step_core(self, autoreset: bool = True) -> None:
        """Step the rules only (no observation / mask refresh): what the core benchmark times."""
        step_batch(*self._cached(autoreset, False))

    def episode_records(self) -> dict[str, np.ndarray]:
        """Per-episode records of all envs, (B,) arrays (valid at any time; final at an episode's end)."""
        ints = self.state.ints
        return {
            "success": ints[:, SUCCESS].astype(np.bool_),
            "steps": ints[:, T].astype(np.int64),
            "collisions": ints[:, COLLISIONS].astype(np.int64),
            "masked_moves": ints[:, MASKED_MOVES].astype(np.int64),
            "illegal": (ints[:, COLLISIONS] + ints[:, MASKED_MOVES]).astype(np.int64),
            "return": self.state.floats[:, RETURN].copy(),
        }

    def episode_metrics(self, index: int) -> dict[str, float | int | bool]:
        """Env ``index``'s entry of :meth:`episode_records` as Python scalars."""
        return {key: value[index].item() for key, value in self.episode_records().items()}
