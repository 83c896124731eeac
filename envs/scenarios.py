"""Spawn, goal-change and respawn samplers of the crowd scenarios (circle crossing, square crossing, groups).

Every function works on one env ``b`` of a :class:`~crowdgrid.envs.state.CrowdState` and draws from that
env's own ``np.random.Generator``, so a batch of B envs reproduces B single envs seeded alike.

* **Circle crossing** (CrowdNav): start R(cos θ, sin θ) + n, n ~ U(-1, 1)^2 (``faithful``: U(0, 2)^2),
  goal = -start; the start is redrawn while within r_h + r_j + 0.25 m of any other agent's position or goal.
* **Square crossing** (Chen et al. 2019): start on a random side, goal on the opposite side.
* **Dense** (after Trautman et al. 2013): uniform placement in [-4, 4]^2, uniform waypoints, no teleport.
* **Groups** (our definition, :mod:`crowdgrid.agents.groups`): the centre follows circle crossing with the
  group's extent as clearance; members stand line-abreast and share the goal -centre.
* **Rushing** (our definition): slots 0..num_rushing-1 get v_pref = v_max = 2 m/s for the whole episode.

Rejection sampling is bounded: at reset a failure raises ``ValueError`` naming the field to change; during an
episode (respawn, goal change) the last draw is kept so a step never fails.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from crowdgrid.agents.geometry import nearest_on_polygon, polygon_edges
from crowdgrid.agents.groups import GROUP_SPEED_FACTOR, formation_offsets, group_speed, partition_groups
from crowdgrid.agents.rng import numba_rng
from crowdgrid.agents.rng import random as _random
from crowdgrid.agents.rng import uniform as _uniform
from crowdgrid.envs.config import DENSE_HALF_WIDTH, CrowdConfig
from crowdgrid.envs.state import CrowdState

__all__ = ["OBSTACLE_LAYOUTS", "change_goals", "obstacle_arrays", "obstacle_distance", "reset_env", "respawn"]

_MAX_TRIES = 2000
_GROUP_RESETS = 20
"""Partitions tried by a groups reset before it gives up (``reset_env``)."""

OBSTACLE_LAYOUTS: dict[str, tuple[tuple[tuple[float, float], ...], ...]] = {
    # three 1 m × 1 m pillars and a 2 m wall segment around the centre of the crossing circle, where the
    # circle-crossing humans meet: ``parallel_env(obstacles=OBSTACLE_LAYOUTS["pillars"])``
    "pillars": (
        ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)),
        ((-3.0, 1.5), (-2.0, 1.5), (-2.0, 2.5), (-3.0, 2.5)),
        ((2.0, -2.5), (3.0, -2.5), (3.0, -1.5), (2.0, -1.5)),
        ((1.0, 2.5), (3.0, 2.5), (3.0, 2.9), (1.0, 2.9)),
    ),
}
"""Example obstacle sets for ``CrowdConfig.obstacles`` (CCW polygons [m])."""

# Draws inside Numba go through crowdgrid.agents.rng: the in-place PCG64 view of each env's Generator.
_NO_EDGES = np.zeros((0, 4))
_NO_STARTS = np.zeros(1, np.int64)


def obstacle_arrays(config: CrowdConfig) -> tuple[np.ndarray, np.ndarray]:
    """``config.obstacles`` as Numba-friendly arrays: ``edges`` (E, 4) [x0, y0, x1, y1] [m] and ``starts``
    (P + 1,) int64 (polygon p owns edges ``starts[p]:starts[p + 1]``). Empty arrays without obstacles.

    Built once per state (``state.plan.obstacle_edges`` / ``obstacle_starts``, :mod:`crowdgrid.envs.plan`);
    the functions below read them from there."""
    if not config.obstacles:
        return _NO_EDGES, _NO_STARTS
    return polygon_edges(config.obstacles)


def _attribute_args(state: CrowdState, b: int) -> tuple:
    """What :func:`_new_human` takes after ``rng`` and ``h``: env ``b``'s attribute arrays (velocity, radius,
    v_pref, max_speed, neighbor_dist, rushing) and the config's attribute ranges."""
    cfg = state.config
    return (
        state.velocity[b], state.radius[b], state.v_pref[b], state.max_speed[b], state.neighbor_dist[b],
        state.rushing[b], float(cfg.human_radius_min), float(cfg.human_radius_max),
        float(cfg.human_v_pref_min), float(cfg.human_v_pref_max), float(cfg.neighbor_dist_min),
        float(cfg.neighbor_dist_max), float(cfg.rushing_speed),
    )  # fmt: skip


def _circle_args(state: CrowdState, b: int) -> tuple:
    """What the Numba circle-crossing samplers take after ``rng``: env ``b``'s position and goal, the
    :func:`_attribute_args`, and the config's spawn constants."""
    cfg = state.config
    return (
        state.position[b], state.goal[b], *_attribute_args(state, b), float(cfg.circle_radius),
        0.0 if cfg.faithful else -1.0, float(cfg.spawn_clearance), _MAX_TRIES,
    )  # fmt: skip


def _obstacles(state: CrowdState) -> tuple[np.ndarray, np.ndarray]:
    """The state's obstacle arrays (from its step plan)."""
    return state.plan.obstacle_edges, state.plan.obstacle_starts


@njit(cache=True)
def obstacle_distance(x, y, edges, starts):  # pragma: no cover
    """Signed distance [m] from (x, y) to the union of the polygons: the distance to the nearest edge,
    negated inside a polygon (crossing-number test); +inf without obstacles."""
    best = np.inf
    inside = False
    for p in range(starts.shape[0] - 1):
        d, _cx, _cy, _nx, _ny, within = nearest_on_polygon(x, y, edges, starts[p], starts[p + 1])
        best = min(best, d)
        inside = inside or within
    return -best if inside else best


def _free(state: CrowdState, point: np.ndarray, clearance: float) -> bool:
    """True if ``point`` (2,) is at least ``clearance`` [m] outside every obstacle (always without any)."""
    if not state.config.obstacles:
        return True
    edges, starts = _obstacles(state)
    return obstacle_distance(float(point[0]), float(point[1]), edges, starts) >= clearance


@njit(cache=True)
def _clear(point: np.ndarray, others: np.ndarray, min_dist: np.ndarray) -> bool:  # pragma: no cover
    """True if ``point`` (2,) is at least ``min_dist`` (n,) from every row of ``others`` (n, 2)."""
    for i in range(others.shape[0]):
        dx = others[i, 0] - point[0]
        dy = others[i, 1] - point[1]
        if dx * dx + dy * dy < min_dist[i] * min_dist[i]:
            return False
    return True


@njit(cache=True)
def _fits(x, y, h, others, position, goal, radius, clearance):  # pragma: no cover
    """Redraw rule: (x, y) is at least r_h + r_j + clearance from every other agent j's position and goal."""
    for j in others:
        md = radius[h] + radius[j] + clearance
        md2 = md * md
        if (position[j, 0] - x) ** 2 + (position[j, 1] - y) ** 2 < md2:
            return False
        if (goal[j, 0] - x) ** 2 + (goal[j, 1] - y) ** 2 < md2:
            return False
    return True


@njit(cache=True)
def _new_human(rng, h, velocity, radius, v_pref, max_speed, neighbor_dist, rushing, r_lo, r_hi, v_lo, v_hi,
               d_lo, d_hi, rush_speed):  # pragma: no cover  # fmt: skip
    """New attributes of human ``h`` (at creation/respawn) on one env's arrays: radius ~ U(r_lo, r_hi), v_pref
    ~ U(v_lo, v_hi), ORCA neighbour distance ~ U(d_lo, d_hi) (drawn in that order), v_pref = rush_speed for
    a rushing slot, v_max = v_pref, v = 0. The only implementation: Python samplers call it through
    :func:`_draw_attributes`."""
    radius[h] = _uniform(rng, r_lo, r_hi)
    v_pref[h] = _uniform(rng, v_lo, v_hi)
    neighbor_dist[h] = _uniform(rng, d_lo, d_hi)
    if rushing[h]:
        v_pref[h] = rush_speed
    max_speed[h] = v_pref[h]
    velocity[h, 0] = 0.0
    velocity[h, 1] = 0.0


@njit(cache=True)
def _obstacle_free(x, y, r, edges, starts):  # pragma: no cover
    return edges.shape[0] == 0 or obstacle_distance(x, y, edges, starts) >= r


@njit(cache=True)
def _circle_start(
    rng, h, others, position, goal, radius, R, noise_lo, clearance, max_tries, edges, starts
):  # pragma: no cover
    """Circle-crossing start R(cos θ, sin θ) + n and goal = −start for human h, redrawn until it fits the
    agents ``others`` (and both keep r_h + clearance from the obstacles ``edges``). Returns False if no draw
    fitted (the last one is kept)."""
    sx = 0.0
    sy = 0.0
    ok = False
    for _ in range(max_tries):
        theta = _uniform(rng, 0.0, 2.0 * math.pi)
        nx = _uniform(rng, noise_lo, noise_lo + 2.0)
        ny = _uniform(rng, noise_lo, noise_lo + 2.0)
        sx = R * math.cos(theta) + nx
        sy = R * math.sin(theta) + ny
        ok = _fits(sx, sy, h, others, position, goal, radius, clearance)
        if ok and edges.shape[0] > 0:
            rc = radius[h] + clearance
            ok = _obstacle_free(sx, sy, rc, edges, starts) and _obstacle_free(-sx, -sy, rc, edges, starts)
        if ok:
            break
    position[h, 0] = sx
    position[h, 1] = sy
    goal[h, 0] = -sx
    goal[h, 1] = -sy
    return ok


@njit(cache=True)
def _all_but(A, h):  # pragma: no cover
    idx = np.arange(A)
    return np.concatenate((idx[:h], idx[h + 1 :]))


@njit(cache=True)
def _circle_respawn_env(rng, position, goal, velocity, radius, v_pref, max_speed, neighbor_dist, rushing,
                        r_lo, r_hi, v_lo, v_hi, d_lo, d_hi, rush_speed, R, noise_lo, clearance, max_tries,
                        mask, edges, starts):  # pragma: no cover  # fmt: skip
    """Circle-crossing respawn of one env's arrived humans (new attributes, start and goal; v = 0).

    Arrays are one env's: (A, 2) / (A,) with the robot in the last slot. ``mask`` (N,) marks respawns.
    """
    A = radius.shape[0]
    for h in range(A - 1):
        gx = goal[h, 0] - position[h, 0]
        gy = goal[h, 1] - position[h, 1]
        if gx * gx + gy * gy >= radius[h] * radius[h]:
            continue
        _new_human(rng, h, velocity, radius, v_pref, max_speed, neighbor_dist, rushing, r_lo, r_hi, v_lo,
                   v_hi, d_lo, d_hi, rush_speed)  # fmt: skip
        _circle_start(rng, h, _all_but(A, h), position, goal, radius, R, noise_lo, clearance, max_tries,
                      edges, starts)  # fmt: skip
        mask[h] = True


@njit(cache=True)
def _circle_goal_change_env(rng, position, goal, radius, v_pref, prob, noise, R, clearance,
                            max_tries, edges, starts):  # pragma: no cover  # fmt: skip
    """Periodic circle-crossing goal change of one env's humans: w.p. ``prob`` a new goal
    R(cos θ, sin θ) + v_pref·ξ, ξ ~ U(−noise, noise)², redrawn until it fits the other agents."""
    A = radius.shape[0]
    for h in range(A - 1):
        if _random(rng) >= prob:
            continue
        others = _all_but(A, h)
        gx = 0.0
        gy = 0.0
        for _ in range(max_tries):
            theta = _uniform(rng, 0.0, 2.0 * math.pi)
            x0 = _uniform(rng, -noise, noise)
            x1 = _uniform(rng, -noise, noise)
            gx = R * math.cos(theta) + v_pref[h] * x0
            gy = R * math.sin(theta) + v_pref[h] * x1
            if _fits(gx, gy, h, others, position, goal, radius, clearance) and _obstacle_free(
                gx, gy, radius[h] + clearance, edges, starts
            ):
                break
        goal[h, 0] = gx
        goal[h, 1] = gy


@njit(cache=True)
def _circle_spawn_all(rng, position, goal, velocity, radius, v_pref, max_speed, neighbor_dist, rushing,
                      r_lo, r_hi, v_lo, v_hi, d_lo, d_hi, rush_speed, R, noise_lo, clearance,
                      max_tries, edges, starts):  # pragma: no cover  # fmt: skip
    """Reset-time circle crossing of one env: humans 0..N-1 placed in order, each against the robot and the
    humans placed before it. Returns False if some start never fitted."""
    A = radius.shape[0]
    N = A - 1
    all_ok = True
    placed = np.empty(A, np.int64)
    placed[0] = N
    for h in range(N):
        _new_human(rng, h, velocity, radius, v_pref, max_speed, neighbor_dist, rushing, r_lo, r_hi, v_lo,
                   v_hi, d_lo, d_hi, rush_speed)  # fmt: skip
        ok = _circle_start(rng, h, placed[: h + 1], position, goal, radius, R, noise_lo, clearance, max_tries,
                           edges, starts)  # fmt: skip
        all_ok = all_ok and ok
        placed[h + 1] = h
    return all_ok


@njit(cache=True)
def _robot_start_goal(
    rng, a, min_start_goal, room, edges, starts, max_tries, start, goal
):  # pragma: no cover
    """Robot start and goal ~ U(-a, a)^2 each (draw order s_x, s_y, g_x, g_y), redrawn until ≥ min_start_goal
    apart and ``room`` outside the obstacles; fills ``start``/``goal`` (2,). False if no draw fitted."""
    for _ in range(max_tries):
        sx = _uniform(rng, -a, a)
        sy = _uniform(rng, -a, a)
        gx = _uniform(rng, -a, a)
        gy = _uniform(rng, -a, a)
        dx = sx - gx
        dy = sy - gy
        if (
            math.sqrt(dx * dx + dy * dy) >= min_start_goal
            and _obstacle_free(sx, sy, room, edges, starts)
            and _obstacle_free(gx, gy, room, edges, starts)
        ):
            start[0] = sx
            start[1] = sy
            goal[0] = gx
            goal[1] = gy
            return True
    return False


def _draw_attributes(state: CrowdState, b: int, h: int, rng: np.random.Generator) -> None:
    """:func:`_new_human` for human ``h`` of env ``b``, called from Python on the PCG64 view of ``rng``."""
    _new_human(numba_rng(rng), h, *_attribute_args(state, b))


def _others(state: CrowdState, b: int, exclude: np.ndarray, placed: np.ndarray) -> np.ndarray:
    """Indices of agents (robot included) that are placed and not excluded."""
    keep = placed.copy()
    keep[exclude] = False
    return np.flatnonzero(keep)


def _circle_point(cfg: CrowdConfig, rng: np.random.Generator) -> np.ndarray:
    theta = rng.uniform(0.0, 2.0 * math.pi)
    lo = 0.0 if cfg.faithful else -1.0
    noise = rng.uniform(lo, lo + 2.0, 2)
    return np.array(
        [cfg.circle_radius * math.cos(theta) + noise[0], cfg.circle_radius * math.sin(theta) + noise[1]]
    )


def _square_point(
    state: CrowdState, b: int, h: int, rng: np.random.Generator, placed: np.ndarray, points: np.ndarray, side
) -> bool:
    """Draw ``points[b, h]`` (a start or a goal) uniformly on one half of the square: x on the side
    ``side`` (±1.0; ``None``: a fair coin each try), clear of the placed humans' ``points`` and the obstacles.
    False if no try fitted (the last draw is kept)."""
    cfg = state.config
    half = 0.5 * cfg.square_width
    others = _others(state, b, np.array([h]), placed)
    md = state.radius[b, h] + state.radius[b, others] + cfg.spawn_clearance
    ok = False
    for _ in range(_MAX_TRIES):
        s = side if side is not None else (1.0 if rng.random() < 0.5 else -1.0)
        point = np.array([s * rng.uniform(0.0, half), rng.uniform(-half, half)])
        if _clear(point, points[b, others], md) and _free(
            state, point, state.radius[b, h] + cfg.spawn_clearance
        ):
            ok = True
            break
    points[b, h] = point
    return ok


def _square_start(state: CrowdState, b: int, h: int, rng: np.random.Generator, placed: np.ndarray) -> bool:
    """Start on a random side."""
    return _square_point(state, b, h, rng, placed, state.position, None)


def _square_goal(state: CrowdState, b: int, h: int, rng: np.random.Generator, placed: np.ndarray) -> bool:
    """Goal on the side opposite the human's current x (its start side)."""
    side = -1.0 if state.position[b, h, 0] >= 0.0 else 1.0
    return _square_point(state, b, h, rng, placed, state.goal, side)


def _dense_point(state: CrowdState, b: int, h: int, rng: np.random.Generator, placed: np.ndarray) -> bool:
    """Uniform start in Q; edge gap >= dense_gap to humans, r_h + r_r + clearance to the robot start/goal."""
    cfg = state.config
    N = state.num_humans
    others = _others(state, b, np.array([h, N]), placed)
    md_h = state.radius[b, h] + state.radius[b, others] + cfg.dense_gap
    rob = state.radius[b, h] + state.radius[b, N] + cfg.spawn_clearance
    pts = np.concatenate([state.position[b, others], state.position[b, N : N + 1], state.goal[b, N : N + 1]])
    md = np.concatenate([md_h, [rob, rob]])
    lim = DENSE_HALF_WIDTH - state.radius[b, h]
    ok = False
    for _ in range(_MAX_TRIES):
        p = rng.uniform(-lim, lim, 2)
        if _clear(p, pts, md) and _free(state, p, state.radius[b, h] + cfg.spawn_clearance):
            ok = True
            break
    state.position[b, h] = p
    return ok


def _dense_waypoint(state: CrowdState, b: int, h: int, rng: np.random.Generator) -> None:
    """Uniform waypoint in Q (redrawn, up to _MAX_TRIES times, while it lies in/near an obstacle)."""
    cfg = state.config
    lim = DENSE_HALF_WIDTH - state.radius[b, h]
    for _ in range(_MAX_TRIES):
        state.goal[b, h] = rng.uniform(-lim, lim, 2)
        if _free(state, state.goal[b, h], state.radius[b, h] + cfg.spawn_clearance):
            break


def _group_members(state: CrowdState, b: int, g: int) -> np.ndarray:
    return np.flatnonzero(state.group[b, :-1] == g)


def _spawn_group(state: CrowdState, b: int, g: int, rng: np.random.Generator, placed: np.ndarray) -> bool:
    """New attributes, a circle-crossing centre and line-abreast positions for group ``g``."""
    cfg = state.config
    members = _group_members(state, b, g)
    for h in members:
        _draw_attributes(state, b, h, rng)
    offsets = formation_offsets(state.radius[b, members], cfg.group_spacing)
    state.formation_offset[b, members] = offsets
    extent = float(np.max(np.abs(offsets) + state.radius[b, members]))
    s = group_speed(state.v_pref[b, members], cfg.human_pref_speed_cap)
    state.max_speed[b, members] = GROUP_SPEED_FACTOR * s
    others = _others(state, b, members, placed)
    md = extent + state.radius[b, others] + cfg.spawn_clearance
    pts = np.concatenate([state.position[b, others], state.goal[b, others]])
    md2 = np.concatenate([md, md])
    ok = False
    for _ in range(_MAX_TRIES):
        centre = _circle_point(cfg, rng)
        room = extent + cfg.spawn_clearance
        if _clear(centre, pts, md2) and _free(state, centre, room) and _free(state, -centre, room):
            ok = True
            break
    goal = -centre
    heading = goal - centre
    heading /= max(float(np.linalg.norm(heading)), 1e-12)
    perp = np.array([-heading[1], heading[0]])
    state.position[b, members] = centre + offsets[:, None] * perp
    state.goal[b, members] = goal
    state.velocity[b, members] = 0.0
    return ok


def _reset_robot(state: CrowdState, b: int, rng: np.random.Generator) -> None:
    cfg = state.config
    N = state.num_humans
    state.radius[b, N] = cfg.robot_radius
    state.v_pref[b, N] = cfg.robot_v_pref
    state.max_speed[b, N] = cfg.robot_v_pref
    state.neighbor_dist[b, N] = 0.0
    state.velocity[b, N] = 0.0
    room = cfg.robot_radius + cfg.spawn_clearance
    if cfg.layout == "dense":
        state.position[b, N] = (-3.0, 0.0)
        state.goal[b, N] = (3.0, 0.0)
        if not (_free(state, state.position[b, N], room) and _free(state, state.goal[b, N], room)):
            raise ValueError(
                "CrowdConfig.obstacles cover the dense layout's robot start (-3, 0) or goal (3, 0)"
            )
        return
    a = float(cfg.arena_half_width)
    edges, starts = _obstacles(state)
    ok = _robot_start_goal(
        numba_rng(rng), a, float(cfg.robot_min_start_goal), float(room), edges, starts, _MAX_TRIES,
        state.position[b, N], state.goal[b, N],
    )  # fmt: skip
    if not ok:
        raise ValueError(
            "CrowdConfig.robot_min_start_goal is unreachable inside arena_half_width "
            f"({cfg.robot_min_start_goal} m in a {2 * a} m square)"
            + (" outside CrowdConfig.obstacles" if cfg.obstacles else "")
        )


def reset_env(state: CrowdState, b: int, rng: np.random.Generator) -> None:
    """Fresh episode for env ``b``: robot first, then humans (or groups) one by one."""
    cfg = state.config
    N = state.num_humans
    state.rushing[b] = False
    state.rushing[b, : cfg.num_rushing] = True
    state.group[b] = -1
    state.formation_offset[b] = 0.0
    state.position[b] = 0.0
    state.goal[b] = 0.0
    state.velocity[b] = 0.0
    _reset_robot(state, b, rng)
    placed = np.zeros(N + 1, bool)
    placed[N] = True
    if cfg.groups and N > 0:
        # A partition can leave no room on the circle for its last groups (rare: 20 humans in lines of up
        # to 4); then redraw the partition and the humans (the robot stays). The first attempt's draws are
        # the only ones whenever it succeeds, so such episodes are unchanged.
        for _attempt in range(_GROUP_RESETS):
            sizes = partition_groups(N, rng)
            start = 0
            for g, s in enumerate(sizes):
                state.group[b, start : start + s] = g
                start += s
            for g in range(len(sizes)):
                if not _spawn_group(state, b, g, rng, placed):
                    break
                placed[_group_members(state, b, g)] = True
            else:
                return
            state.group[b] = -1
            state.formation_offset[b] = 0.0
            state.position[b, :N] = 0.0
            state.goal[b, :N] = 0.0
            state.velocity[b, :N] = 0.0
            placed[:N] = False
        raise ValueError(
            "CrowdConfig.num_humans is too large to place the groups on the circle "
            f"({_GROUP_RESETS} partitions tried)"
        )
    if cfg.layout == "circle":
        ok = _circle_spawn_all(numba_rng(rng), *_circle_args(state, b), *_obstacles(state))
        if not ok:
            raise ValueError(f"CrowdConfig.num_humans is too high to place people ({N} humans); lower it")
        return
    for h in range(N):
        _draw_attributes(state, b, h, rng)
        if cfg.layout == "square":
            ok = _square_start(state, b, h, rng, placed)
            placed[h] = True
            ok = _square_goal(state, b, h, rng, placed) and ok
            name = "num_humans"
        else:
            ok = _dense_point(state, b, h, rng, placed)
            _dense_waypoint(state, b, h, rng)
            name = "density"
        if not ok:
            raise ValueError(f"CrowdConfig.{name} is too high to place people ({N} humans); lower it")
        placed[h] = True


def change_goals(state: CrowdState, b: int, rng: np.random.Generator) -> None:
    """Periodic goal change of env ``b``: each human (or group) w.p. ``goal_change_prob`` gets a new goal."""
    cfg = state.config
    N = state.num_humans
    placed = np.ones(N + 1, bool)
    if cfg.groups:
        n_groups = int(state.group[b, :-1].max()) + 1 if N > 0 else 0
        for g in range(n_groups):
            if rng.random() >= cfg.goal_change_prob:
                continue
            members = _group_members(state, b, g)
            s = group_speed(state.v_pref[b, members], None)
            others = _others(state, b, members, placed)
            extent = float(np.max(np.abs(state.formation_offset[b, members]) + state.radius[b, members]))
            md = extent + state.radius[b, others] + cfg.spawn_clearance
            pts = np.concatenate([state.position[b, others], state.goal[b, others]])
            md2 = np.concatenate([md, md])
            for _ in range(_MAX_TRIES):
                goal = _goal_change_point(cfg, s, rng)
                if _clear(goal, pts, md2) and _free(state, goal, extent + cfg.spawn_clearance):
                    break
            state.goal[b, members] = goal
        return
    if cfg.layout == "circle":
        _circle_goal_change_env(
            numba_rng(rng), state.position[b], state.goal[b], state.radius[b], state.v_pref[b],
            float(cfg.goal_change_prob), float(cfg.goal_change_noise), float(cfg.circle_radius),
            float(cfg.spawn_clearance), _MAX_TRIES, *_obstacles(state),
        )  # fmt: skip
        return
    for h in range(N):
        if rng.random() >= cfg.goal_change_prob:
            continue
        if cfg.layout == "square":
            _square_goal(state, b, h, rng, placed)
            continue
        others = _others(state, b, np.array([h]), placed)
        md = state.radius[b, h] + state.radius[b, others] + cfg.spawn_clearance
        pts = np.concatenate([state.position[b, others], state.goal[b, others]])
        md2 = np.concatenate([md, md])
        for _ in range(_MAX_TRIES):
            goal = _goal_change_point(cfg, float(state.v_pref[b, h]), rng)
            if _clear(goal, pts, md2) and _free(state, goal, state.radius[b, h] + cfg.spawn_clearance):
                break
        state.goal[b, h] = goal


def _goal_change_point(cfg: CrowdConfig, v_pref: float, rng: np.random.Generator) -> np.ndarray:
    theta = rng.uniform(0.0, 2.0 * math.pi)
    xi = rng.uniform(-cfg.goal_change_noise, cfg.goal_change_noise, 2)
    R = cfg.circle_radius
    return np.array([R * math.cos(theta) + v_pref * xi[0], R * math.sin(theta) + v_pref * xi[1]])


def respawn(state: CrowdState, b: int, rng: np.random.Generator) -> np.ndarray:
    """Re-create the humans of env ``b`` that reached their goal; returns the (N,) mask of re-created ones.

    Circle and square layouts: the slot gets a new human (new attributes, new start and goal, v = 0).
    Dense layout: the human only draws a new waypoint (no teleport; the mask stays False).
    Groups: the whole group respawns when its centroid is within ``group_respawn_dist`` of its goal.
    """
    cfg = state.config
    N = state.num_humans
    mask = np.zeros(N, bool)
    if N == 0:
        return mask
    pos = state.position[b, :N]
    goal = state.goal[b, :N]
    placed = np.ones(N + 1, bool)
    if cfg.groups:
        n_groups = int(state.group[b, :N].max()) + 1
        for g in range(n_groups):
            members = _group_members(state, b, g)
            centre = pos[members].mean(axis=0)
            if np.linalg.norm(goal[members[0]] - centre) < cfg.group_respawn_dist:
                _spawn_group(state, b, g, rng, placed)
                mask[members] = True
        return mask
    if cfg.layout == "circle":
        _circle_respawn_env(numba_rng(rng), *_circle_args(state, b), mask, *_obstacles(state))
        return mask
    arrived = np.flatnonzero(np.sum((goal - pos) ** 2, axis=1) < state.radius[b, :N] ** 2)
    for h in arrived:
        if cfg.layout == "dense":
            _dense_waypoint(state, b, h, rng)
            continue
        _draw_attributes(state, b, h, rng)
        _square_start(state, b, h, rng, placed)
        _square_goal(state, b, h, rng, placed)
        mask[h] = True
    return mask
