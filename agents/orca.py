"""ORCA (optimal reciprocal collision avoidance) with RVO2 semantics, batched over B envs, in Numba.

References:
    J. van den Berg, S. J. Guy, M. Lin, D. Manocha, "Reciprocal n-body collision avoidance", ISRR 2009
    (Springer STAR 70, 2011). Used by name (equation numbers differ between the preprint and the book
    version): the truncated velocity obstacle VO^τ_{A|B} = {v | ∃t ∈ [0, τ]: t·v ∈ D(p_B − p_A, r_A + r_B)};
    u, the smallest change of the relative velocity onto ∂VO^τ_{A|B}, with outward normal n; the half-plane
    ORCA^τ_{A|B} = {v | (v − (v_A + ½u))·n ≥ 0} (½ → our collaboration coefficient c); ORCA^τ_A =
    D(0, v_max) ∩ ⋂_B ORCA^τ_{A|B} and v_new = argmin_{v ∈ ORCA^τ_A} ‖v − v_pref‖ (the incremental 2-D LP);
    the 3-D LP that minimises the largest violation when ORCA^τ_A is empty ("densely packed conditions");
    static obstacles as VO^τ_{A|O} of line segments, without reciprocity.
    RVO2 Library 2.0 (https://gamma.cs.unc.edu/RVO2/), ``Agent::computeNewVelocity``, ``linearProgram1-3``,
    ``KdTree::buildObstacleTreeRecursive`` / ``queryObstacleTreeRecursive``: the construction below is a
    line-by-line port of these (float64 instead of RVO2's float32, same ε = 10⁻⁵): neighbours → ``_orca_env``,
    agent line → ``_agent_line``, obstacle lines → ``_obstacle_lines``, LP1–LP3 →
    ``_lp1``/``_lp2``/``_lp3``.

Semantics:

* inflated radius r̂_i = r_i + 0.01 + s with s = ``safety_space`` (``group_safety_space`` for the pair when
  both agents share a group id ≥ 0); obstacles use r̂_i with ``safety_space``;
* neighbours: the ≤ M_i nearest perceived j ≠ i with ‖p_j − p_i‖² < D_i², ascending distance (ties by index;
  RVO2 breaks ties by its k-d tree order, which only matters for exactly equidistant agents);
* agent lines with point v_i + c·u, c = ``collaboration`` (0.5 = reciprocal, 1 = full responsibility);
* obstacle lines first (hard constraints in LP3), then agent lines; LP2, then LP3 if LP2 fails.

Numerics (float64, ε = 10⁻⁵):

* the pair quantity ‖p‖² − r² (collision test and leg length ℓ = √(‖p‖² − r²)) is evaluated in float32 from
  float32-rounded positions and radii, exactly as RVO2 evaluates it. ORCA drives neighbours to exact contact,
  where this difference is ill-conditioned: in float64 it flips the collision branch (lines differing by
  O(1) m/s) in ≈ 0.1 % of agent-steps of a circle-crossing crowd, in float32 it agrees with RVO2. Everything
  else is float64;
* the final velocity is clamped to ‖v‖ ≤ v_max (LP1 rounding on far-away projected lines can overshoot the
  disc by ~10⁻⁸ m/s in LP3);
* where the optimum is degenerate (LP3 on a flat objective, nearly antiparallel obstacle edges) float32 and
  float64 legitimately pick different velocities; ``tests/agents/test_orca_parity.py`` states the measured
  agreement.

Deviations from RVO2 (only where RVO2 would produce NaN):

* collision case with w = v − p/Δt = 0: ŵ = −unit(p) (move apart); if also p = 0 (coincident centres),
  p is taken as (+1, 0) for j > i and (−1, 0) for j < i, so a pair separates symmetrically (RVO2 builds a
  NaN line, which its LP then silently ignores);
* obstacle vertex collision at distance 0 and cut-off projection with w = 0 use the edge normal instead of
  normalising a zero vector.

Performance: the kernel is serial per env (no allocation in the agent loop); :func:`orca_step` switches to a
``prange`` over envs from :data:`PARALLEL_MIN_BATCH` envs on. Numba code (e.g. a jitted env step or a
ground-truth rollout) can call :func:`orca_kernel_serial` directly, skipping Python dispatch (≈ 3–6 µs per
call for this many arguments) and input checks; ``bench/orca_kernel.py`` measures all three call paths.

``yields=False`` (rushing humans) builds no agent lines for that agent (obstacle lines are kept), so it
walks at its preferred velocity clipped to v_max. Rows with ``compute=False`` are returned unchanged.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numba as nb
import numpy as np

__all__ = [
    "ObstacleSet",
    "orca_kernel_parallel",
    "orca_kernel_serial",
    "orca_params",
    "orca_step",
    "orca_step_kernel",
    "prepare_obstacles",
]

RVO_EPSILON = 1e-5
"""RVO2's ε for parallel-line and split tests."""

RADIUS_MARGIN = 0.01
"""Added to every physical radius before the safety space [m] (CrowdNav: ``radius + 0.01 + safety_space``)."""

PARALLEL_MIN_BATCH = int(os.environ.get("CROWDGRID_ORCA_PARALLEL_MIN_BATCH", "16"))
"""Batches of at least this many envs use the ``prange`` kernel; smaller ones run serially.

Set the environment variable ``CROWDGRID_ORCA_PARALLEL_MIN_BATCH`` (read at import) or assign this attribute
to change it, e.g. a huge value to stay serial. On an oversubscribed machine Numba's default OpenMP threading
layer spin-waits, and the ``prange`` kernel measured 2× *slower* than the serial one at B = 256 (2 shared
cores); ``OMP_WAIT_POLICY=passive`` or ``NUMBA_THREADING_LAYER=workqueue`` remove that penalty
(``bench/orca_kernel.py``)."""

_FIELDS = (
    "position",
    "velocity",
    "pref_velocity",
    "radius",
    "max_speed",
    "neighbor_dist",
    "max_neighbors",
)


# --------------------------------------------------------------------------------------------------------
# Static obstacles: RVO2's vertex list and obstacle k-d tree (built once in Python, queried in Numba).
# --------------------------------------------------------------------------------------------------------


class ObstacleSet:
    """Preprocessed static obstacles: RVO2's vertex ring list after the obstacle-tree splits, and the tree.

    Attributes (M vertices/edges after splitting, T tree nodes):
        point: (M, 2) [m] vertex positions; edge e runs from ``point[e]`` to ``point[next[e]]``.
        direction: (M, 2) unit direction of edge e (RVO2's ``direction_``; split vertices inherit theirs).
        next, prev: (M,) int64 ring links.
        convex: (M,) bool, RVO2's ``isConvex_``.
        tree_obstacle, tree_left, tree_right: (T,) int64, the obstacle k-d tree (-1 = no child); node 0 is
            the root.
    """

    __slots__ = (
        "point",
        "direction",
        "next",
        "prev",
        "convex",
        "tree_obstacle",
        "tree_left",
        "tree_right",
        "_packed",
    )

    def __init__(self, point, direction, next_, prev, convex, tree_obstacle, tree_left, tree_right):
        self.point = point
        self.direction = direction
        self.next = next_
        self.prev = prev
        self.convex = convex
        self.tree_obstacle = tree_obstacle
        self.tree_left = tree_left
        self.tree_right = tree_right
        self._packed = (
            np.ascontiguousarray(np.concatenate([point, direction], axis=1), dtype=np.float64),
            np.ascontiguousarray(np.stack([next_, prev, convex.astype(np.int64)], axis=1), dtype=np.int64),
            np.ascontiguousarray(np.stack([tree_obstacle, tree_left, tree_right], axis=1), dtype=np.int64),
        )

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The packed arrays the raw kernels take (few arguments keep Numba's call overhead low).

        Returns:
            ``geometry`` (M, 4) float64 = [point, direction]; ``links`` (M, 3) int64 = [next, prev, convex];
            ``tree`` (T, 3) int64 = [obstacle, left, right].
        """
        return self._packed


def _left_of(a, b, c) -> float:
    """RVO2 ``leftOf(a, b, c)`` = det(a − c, b − a): > 0 if c lies left of the directed line a→b."""
    return (a[0] - c[0]) * (b[1] - a[1]) - (a[1] - c[1]) * (b[0] - a[0])


def prepare_obstacles(polygons: Sequence[np.ndarray] | None) -> ObstacleSet:
    """Build RVO2's obstacle vertex list and k-d tree from polygons.

    Args:
        polygons: counter-clockwise polygons as (V, 2) arrays [m] (V ≥ 2; V = 2 is a two-sided segment,
            as in RVO2), or None/empty for no obstacles.

    Returns:
        An :class:`ObstacleSet` (empty arrays if there are no obstacles). Mirrors
        ``RVOSimulator::addObstacle`` (direction, convexity) and ``KdTree::buildObstacleTreeRecursive``
        (split choice and edge splitting),
        so the agent-side obstacle lines match RVO2's.

    Raises:
        ValueError: naming ``obstacles`` for a bad shape, non-finite vertices or a zero-length edge.
    """
    points: list[np.ndarray] = []
    direction: list[np.ndarray] = []
    nxt: list[int] = []
    prv: list[int] = []
    convex: list[bool] = []
    for k, poly in enumerate(polygons or ()):
        v = np.asarray(poly, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
            raise ValueError(f"obstacles[{k}] must be a (V, 2) array with V >= 2, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"obstacles[{k}] has non-finite vertices")
        n = v.shape[0]
        base = len(points)
        for i in range(n):
            a, b = v[i], v[(i + 1) % n]
            length = float(np.hypot(*(b - a)))
            if length <= 0.0:
                raise ValueError(f"obstacles[{k}] has a zero-length edge at vertex {i}")
            points.append(a.copy())
            direction.append((b - a) / length)
            nxt.append(base + (i + 1) % n)
            prv.append(base + (i - 1) % n)
            convex.append(True if n == 2 else _left_of(v[(i - 1) % n], v[i], v[(i + 1) % n]) >= 0.0)

    tree_obstacle: list[int] = []
    tree_left: list[int] = []
    tree_right: list[int] = []

    def build(obstacles: list[int]) -> int:
        if not obstacles:
            return -1
        optimal_split = 0
        min_left = min_right = len(obstacles)
        for i, oi in enumerate(obstacles):
            left_size = right_size = 0
            i1, i2 = points[oi], points[nxt[oi]]
            for j, oj in enumerate(obstacles):
                if i == j:
                    continue
                j1 = _left_of(i1, i2, points[oj])
                j2 = _left_of(i1, i2, points[nxt[oj]])
                if j1 >= -RVO_EPSILON and j2 >= -RVO_EPSILON:
                    left_size += 1
                elif j1 <= RVO_EPSILON and j2 <= RVO_EPSILON:
                    right_size += 1
                else:
                    left_size += 1
                    right_size += 1
                if (max(left_size, right_size), min(left_size, right_size)) >= (
                    max(min_left, min_right),
                    min(min_left, min_right),
                ):
                    break
            if (max(left_size, right_size), min(left_size, right_size)) < (
                max(min_left, min_right),
                min(min_left, min_right),
            ):
                min_left, min_right, optimal_split = left_size, right_size, i
        oi = obstacles[optimal_split]
        i1, i2 = points[oi], points[nxt[oi]]
        left: list[int] = []
        right: list[int] = []
        for j, oj in enumerate(obstacles):
            if j == optimal_split:
                continue
            oj2 = nxt[oj]
            j1 = _left_of(i1, i2, points[oj])
            j2 = _left_of(i1, i2, points[oj2])
            if j1 >= -RVO_EPSILON and j2 >= -RVO_EPSILON:
                left.append(oj)
            elif j1 <= RVO_EPSILON and j2 <= RVO_EPSILON:
                right.append(oj)
            else:
                e = i2 - i1
                pj1, pj2 = points[oj], points[oj2]
                t = (e[0] * (pj1 - i1)[1] - e[1] * (pj1 - i1)[0]) / (
                    e[0] * (pj1 - pj2)[1] - e[1] * (pj1 - pj2)[0]
                )
                new = len(points)
                points.append(pj1 + t * (pj2 - pj1))
                direction.append(direction[oj].copy())
                nxt.append(oj2)
                prv.append(oj)
                convex.append(True)
                nxt[oj] = new
                prv[oj2] = new
                if j1 > 0.0:
                    left.append(oj)
                    right.append(new)
                else:
                    right.append(oj)
                    left.append(new)
        node = len(tree_obstacle)
        tree_obstacle.append(oi)
        tree_left.append(-1)
        tree_right.append(-1)
        tree_left[node] = build(left)
        tree_right[node] = build(right)
        return node

    build(list(range(len(points))))
    return ObstacleSet(
        np.array(points, dtype=np.float64).reshape(-1, 2),
        np.array(direction, dtype=np.float64).reshape(-1, 2),
        np.array(nxt, dtype=np.int64),
        np.array(prv, dtype=np.int64),
        np.array(convex, dtype=np.bool_),
        np.array(tree_obstacle, dtype=np.int64),
        np.array(tree_left, dtype=np.int64),
        np.array(tree_right, dtype=np.int64),
    )


_NO_OBSTACLES = prepare_obstacles(None)
_OBSTACLE_CACHE: dict[bytes, ObstacleSet] = {}


def _obstacles_from_arg(obstacles) -> ObstacleSet:
    if obstacles is None:
        return _NO_OBSTACLES
    if isinstance(obstacles, ObstacleSet):
        return obstacles
    polys = [np.asarray(p, dtype=np.float64) for p in obstacles]
    if not polys:
        return _NO_OBSTACLES
    key = b"|".join(p.tobytes() + str(p.shape).encode() for p in polys)
    cached = _OBSTACLE_CACHE.get(key)
    if cached is None:
        cached = prepare_obstacles(polys)
        if len(_OBSTACLE_CACHE) < 64:
            _OBSTACLE_CACHE[key] = cached
    return cached


# --------------------------------------------------------------------------------------------------------
# Linear programs (RVO2 linearProgram1-3). Lines are four arrays: direction (dx, dy), point (px, py).
# --------------------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@nb.njit(cache=True)
def _lp1(dx, dy, px, py, line_no, radius, optx, opty, direction_opt):
    """LP1 on line ``line_no`` against lines < line_no; returns (ok, x, y)."""
    dot = px[line_no] * dx[line_no] + py[line_no] * dy[line_no]
    disc = dot * dot + radius * radius - (px[line_no] * px[line_no] + py[line_no] * py[line_no])
    if disc < 0.0:
        return False, 0.0, 0.0
    sq = np.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for i in range(line_no):
        den = _det(dx[line_no], dy[line_no], dx[i], dy[i])
        num = _det(dx[i], dy[i], px[line_no] - px[i], py[line_no] - py[i])
        if abs(den) <= RVO_EPSILON:
            if num < 0.0:
                return False, 0.0, 0.0
            continue
        t = num / den
        if den >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        if optx * dx[line_no] + opty * dy[line_no] > 0.0:
            t = t_right
        else:
            t = t_left
    else:
        t = dx[line_no] * (optx - px[line_no]) + dy[line_no] * (opty - py[line_no])
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    return True, px[line_no] + t * dx[line_no], py[line_no] + t * dy[line_no]


@nb.njit(cache=True)
def _lp2(dx, dy, px, py, n_lines, radius, optx, opty, direction_opt):
    """LP2 over the first ``n_lines`` lines; returns (index of the failing line or n_lines, x, y)."""
    if direction_opt:
        rx = optx * radius
        ry = opty * radius
    elif optx * optx + opty * opty > radius * radius:
        norm = np.sqrt(optx * optx + opty * opty)
        rx = optx / norm * radius
        ry = opty / norm * radius
    else:
        rx = optx
        ry = opty
    for i in range(n_lines):
        if _det(dx[i], dy[i], px[i] - rx, py[i] - ry) > 0.0:
            ok, x, y = _lp1(dx, dy, px, py, i, radius, optx, opty, direction_opt)
            if not ok:
                return i, rx, ry
            rx = x
            ry = y
    return n_lines, rx, ry


@nb.njit(cache=True)
def _lp3(dx, dy, px, py, n_lines, n_obst, begin, radius, rx, ry, qdx, qdy, qpx, qpy):
    """LP3 from line ``begin``: minimise the largest violation of the agent lines; returns (x, y)."""
    distance = 0.0
    for i in range(begin, n_lines):
        if _det(dx[i], dy[i], px[i] - rx, py[i] - ry) > distance:
            m = 0
            for j in range(n_obst):
                qdx[m] = dx[j]
                qdy[m] = dy[j]
                qpx[m] = px[j]
                qpy[m] = py[j]
                m += 1
            for j in range(n_obst, i):
                determinant = _det(dx[i], dy[i], dx[j], dy[j])
                if abs(determinant) <= RVO_EPSILON:
                    if dx[i] * dx[j] + dy[i] * dy[j] > 0.0:
                        continue
                    qpx[m] = 0.5 * (px[i] + px[j])
                    qpy[m] = 0.5 * (py[i] + py[j])
                else:
                    f = _det(dx[j], dy[j], px[i] - px[j], py[i] - py[j]) / determinant
                    qpx[m] = px[i] + f * dx[i]
                    qpy[m] = py[i] + f * dy[i]
                ux = dx[j] - dx[i]
                uy = dy[j] - dy[i]
                norm = np.sqrt(ux * ux + uy * uy)
                qdx[m] = ux / norm
                qdy[m] = uy / norm
                m += 1
            fail, x, y = _lp2(qdx, qdy, qpx, qpy, m, radius, -dy[i], dx[i], True)
            if fail >= m:
                rx = x
                ry = y
            distance = _det(dx[i], dy[i], px[i] - rx, py[i] - ry)
    return rx, ry


# --------------------------------------------------------------------------------------------------------
# Per-agent solve.
# --------------------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _obstacle_neighbors(
    x,
    y,
    range_sq,
    opoint,
    onext,
    tree_obstacle,
    tree_left,
    tree_right,
    out_idx,
    out_d,
    stack_node,
    stack_phase,
):
    """RVO2 ``queryObstacleTreeRecursive`` (iterative, same visiting order); returns the neighbour count."""
    count = 0
    if tree_obstacle.shape[0] == 0:
        return 0
    top = 0
    stack_node[0] = 0
    stack_phase[0] = 0
    while top >= 0:
        node = stack_node[top]
        phase = stack_phase[top]
        top -= 1
        o1 = tree_obstacle[node]
        o2 = onext[o1]
        ax = opoint[o1, 0]
        ay = opoint[o1, 1]
        bx = opoint[o2, 0]
        by = opoint[o2, 1]
        left_of = (ax - x) * (by - ay) - (ay - y) * (bx - ax)
        if phase == 0:
            top += 1
            stack_node[top] = node
            stack_phase[top] = 1
            child = tree_left[node] if left_of >= 0.0 else tree_right[node]
            if child >= 0:
                top += 1
                stack_node[top] = child
                stack_phase[top] = 0
            continue
        ex = bx - ax
        ey = by - ay
        edge_sq = ex * ex + ey * ey
        dist_sq_line = left_of * left_of / edge_sq
        if dist_sq_line < range_sq:
            if left_of < 0.0:
                r = ((x - ax) * ex + (y - ay) * ey) / edge_sq
                if r < 0.0:
                    d = (x - ax) ** 2 + (y - ay) ** 2
                elif r > 1.0:
                    d = (x - bx) ** 2 + (y - by) ** 2
                else:
                    d = (x - (ax + r * ex)) ** 2 + (y - (ay + r * ey)) ** 2
                if d < range_sq:
                    k = count
                    count += 1
                    while k != 0 and d < out_d[k - 1]:
                        out_d[k] = out_d[k - 1]
                        out_idx[k] = out_idx[k - 1]
                        k -= 1
                    out_d[k] = d
                    out_idx[k] = o1
            child = tree_right[node] if left_of >= 0.0 else tree_left[node]
            if child >= 0:
                top += 1
                stack_node[top] = child
                stack_phase[top] = 0
    return count


@nb.njit(cache=True)
def _obstacle_lines(
    x, y, vx, vy, rad, inv_tau_o, n_obst_nb, obst_idx, opoint, odir, onext, oprev, oconvex, dx, dy, px, py
):
    """RVO2's obstacle ORCA lines for one agent; returns the number of lines written."""
    n = 0
    for k in range(n_obst_nb):
        o1 = obst_idx[k]
        o2 = onext[o1]
        r1x = opoint[o1, 0] - x
        r1y = opoint[o1, 1] - y
        r2x = opoint[o2, 0] - x
        r2y = opoint[o2, 1] - y
        covered = False
        for j in range(n):
            c1 = _det(inv_tau_o * r1x - px[j], inv_tau_o * r1y - py[j], dx[j], dy[j]) - inv_tau_o * rad
            c2 = _det(inv_tau_o * r2x - px[j], inv_tau_o * r2y - py[j], dx[j], dy[j]) - inv_tau_o * rad
            if c1 >= -RVO_EPSILON and c2 >= -RVO_EPSILON:
                covered = True
                break
        if covered:
            continue
        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        rad_sq = rad * rad
        ovx = opoint[o2, 0] - opoint[o1, 0]
        ovy = opoint[o2, 1] - opoint[o1, 1]
        s = (-r1x * ovx - r1y * ovy) / (ovx * ovx + ovy * ovy)
        lx = -r1x - s * ovx
        ly = -r1y - s * ovy
        dist_sq_line = lx * lx + ly * ly
        if s < 0.0 and dist_sq1 <= rad_sq:
            if oconvex[o1]:
                norm = np.sqrt(dist_sq1)
                px[n] = 0.0
                py[n] = 0.0
                if norm > 0.0:
                    dx[n] = -r1y / norm
                    dy[n] = r1x / norm
                else:
                    dx[n] = -odir[o1, 0]
                    dy[n] = -odir[o1, 1]
                n += 1
            continue
        if s > 1.0 and dist_sq2 <= rad_sq:
            if oconvex[o2] and _det(r2x, r2y, odir[o2, 0], odir[o2, 1]) >= 0.0:
                norm = np.sqrt(dist_sq2)
                px[n] = 0.0
                py[n] = 0.0
                if norm > 0.0:
                    dx[n] = -r2y / norm
                    dy[n] = r2x / norm
                else:
                    dx[n] = -odir[o1, 0]
                    dy[n] = -odir[o1, 1]
                n += 1
            continue
        if s >= 0.0 and s <= 1.0 and dist_sq_line <= rad_sq:
            px[n] = 0.0
            py[n] = 0.0
            dx[n] = -odir[o1, 0]
            dy[n] = -odir[o1, 1]
            n += 1
            continue
        if s < 0.0 and dist_sq_line <= rad_sq:
            if not oconvex[o1]:
                continue
            o2 = o1
            leg1 = np.sqrt(dist_sq1 - rad_sq)
            llx = (r1x * leg1 - r1y * rad) / dist_sq1
            lly = (r1x * rad + r1y * leg1) / dist_sq1
            rlx = (r1x * leg1 + r1y * rad) / dist_sq1
            rly = (-r1x * rad + r1y * leg1) / dist_sq1
        elif s > 1.0 and dist_sq_line <= rad_sq:
            if not oconvex[o2]:
                continue
            o1 = o2
            leg2 = np.sqrt(dist_sq2 - rad_sq)
            llx = (r2x * leg2 - r2y * rad) / dist_sq2
            lly = (r2x * rad + r2y * leg2) / dist_sq2
            rlx = (r2x * leg2 + r2y * rad) / dist_sq2
            rly = (-r2x * rad + r2y * leg2) / dist_sq2
        else:
            if oconvex[o1]:
                leg1 = np.sqrt(dist_sq1 - rad_sq)
                llx = (r1x * leg1 - r1y * rad) / dist_sq1
                lly = (r1x * rad + r1y * leg1) / dist_sq1
            else:
                llx = -odir[o1, 0]
                lly = -odir[o1, 1]
            if oconvex[o2]:
                leg2 = np.sqrt(dist_sq2 - rad_sq)
                rlx = (r2x * leg2 + r2y * rad) / dist_sq2
                rly = (-r2x * rad + r2y * leg2) / dist_sq2
            else:
                rlx = odir[o1, 0]
                rly = odir[o1, 1]
        left_neighbor = oprev[o1]
        left_foreign = False
        right_foreign = False
        if oconvex[o1] and _det(llx, lly, -odir[left_neighbor, 0], -odir[left_neighbor, 1]) >= 0.0:
            llx = -odir[left_neighbor, 0]
            lly = -odir[left_neighbor, 1]
            left_foreign = True
        if oconvex[o2] and _det(rlx, rly, odir[o2, 0], odir[o2, 1]) <= 0.0:
            rlx = odir[o2, 0]
            rly = odir[o2, 1]
            right_foreign = True
        lcx = inv_tau_o * (opoint[o1, 0] - x)
        lcy = inv_tau_o * (opoint[o1, 1] - y)
        rcx = inv_tau_o * (opoint[o2, 0] - x)
        rcy = inv_tau_o * (opoint[o2, 1] - y)
        cvx = rcx - lcx
        cvy = rcy - lcy
        same = o1 == o2
        if same:
            t = 0.5
        else:
            t = ((vx - lcx) * cvx + (vy - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        t_left = (vx - lcx) * llx + (vy - lcy) * lly
        t_right = (vx - rcx) * rlx + (vy - rcy) * rly
        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            wx = vx - lcx
            wy = vy - lcy
            norm = np.sqrt(wx * wx + wy * wy)
            if norm > 0.0:
                ux = wx / norm
                uy = wy / norm
            else:
                ux = odir[o1, 1]
                uy = -odir[o1, 0]
            dx[n] = uy
            dy[n] = -ux
            px[n] = lcx + rad * inv_tau_o * ux
            py[n] = lcy + rad * inv_tau_o * uy
            n += 1
            continue
        if t > 1.0 and t_right < 0.0:
            wx = vx - rcx
            wy = vy - rcy
            norm = np.sqrt(wx * wx + wy * wy)
            if norm > 0.0:
                ux = wx / norm
                uy = wy / norm
            else:
                ux = odir[o1, 1]
                uy = -odir[o1, 0]
            dx[n] = uy
            dy[n] = -ux
            px[n] = rcx + rad * inv_tau_o * ux
            py[n] = rcy + rad * inv_tau_o * uy
            n += 1
            continue
        if t < 0.0 or t > 1.0 or same:
            d_cut = np.inf
        else:
            d_cut = (vx - (lcx + t * cvx)) ** 2 + (vy - (lcy + t * cvy)) ** 2
        if t_left < 0.0:
            d_left = np.inf
        else:
            d_left = (vx - (lcx + t_left * llx)) ** 2 + (vy - (lcy + t_left * lly)) ** 2
        if t_right < 0.0:
            d_right = np.inf
        else:
            d_right = (vx - (rcx + t_right * rlx)) ** 2 + (vy - (rcy + t_right * rly)) ** 2
        if d_cut <= d_left and d_cut <= d_right:
            dx[n] = -odir[o1, 0]
            dy[n] = -odir[o1, 1]
            px[n] = lcx + rad * inv_tau_o * (-dy[n])
            py[n] = lcy + rad * inv_tau_o * dx[n]
            n += 1
            continue
        if d_left <= d_right:
            if left_foreign:
                continue
            dx[n] = llx
            dy[n] = lly
            px[n] = lcx + rad * inv_tau_o * (-lly)
            py[n] = lcy + rad * inv_tau_o * llx
            n += 1
            continue
        if right_foreign:
            continue
        dx[n] = -rlx
        dy[n] = -rly
        px[n] = rcx + rad * inv_tau_o * rly
        py[n] = rcy + rad * inv_tau_o * (-rlx)
        n += 1
    return n


@nb.njit(cache=True)
def _agent_line(i, j, relx, rely, rvx, rvy, r, inv_tau, inv_dt, gap_sq):
    """Agent ORCA line direction and u for one pair (p = p_j − p_i, v = v_i − v_j, r = r̂_i + r̂_j).

    ``gap_sq`` = ‖p‖² − r², computed by the caller in float32 as RVO2 does: ORCA drives pairs to exact
    contact, where this difference decides the collision branch and the leg length ℓ = √gap_sq; it is
    ill-conditioned there, and float64 would flip branches against RVO2 in ≈ 0.1 % of agent-steps.
    """
    dist_sq = relx * relx + rely * rely
    if gap_sq > 0.0:
        wx = rvx - inv_tau * relx
        wy = rvy - inv_tau * rely
        w_sq = wx * wx + wy * wy
        dot = wx * relx + wy * rely
        if dot < 0.0 and dot * dot > r * r * w_sq:
            w_len = np.sqrt(w_sq)
            ux = wx / w_len
            uy = wy / w_len
            ldx = uy
            ldy = -ux
            f = r * inv_tau - w_len
            return ldx, ldy, f * ux, f * uy
        leg = np.sqrt(gap_sq)
        if _det(relx, rely, wx, wy) > 0.0:
            ldx = (relx * leg - rely * r) / dist_sq
            ldy = (relx * r + rely * leg) / dist_sq
        else:
            ldx = -(relx * leg + rely * r) / dist_sq
            ldy = -(-relx * r + rely * leg) / dist_sq
        proj = rvx * ldx + rvy * ldy
        return ldx, ldy, proj * ldx - rvx, proj * ldy - rvy
    # Collision: project on the cut-off circle of time dt.
    wx = rvx - inv_dt * relx
    wy = rvy - inv_dt * rely
    w_len = np.sqrt(wx * wx + wy * wy)
    if w_len > 0.0:
        ux = wx / w_len
        uy = wy / w_len
    else:
        norm = np.sqrt(dist_sq)
        if norm > 0.0:
            ux = -relx / norm
            uy = -rely / norm
        elif j > i:
            ux = -1.0
            uy = 0.0
        else:
            ux = 1.0
            uy = 0.0
    f = r * inv_dt - w_len
    return uy, -ux, f * ux, f * uy


@nb.njit(cache=True)
def _orca_env(
    b,
    position,
    velocity,
    radius,
    pref_velocity,
    max_speed,
    neighbor_dist,
    max_neighbors,
    compute,
    perceived,
    yields,
    group,
    time_horizon,
    time_horizon_obst,
    dt,
    safety_space,
    group_safety_space,
    collaboration,
    opoint,
    odir,
    onext,
    oprev,
    oconvex,
    tree_obstacle,
    tree_left,
    tree_right,
    out,
    nb_idx,
    nb_d,
    cand_j,
    obst_idx,
    obst_d,
    stack_node,
    stack_phase,
    dx,
    dy,
    px,
    py,
    qdx,
    qdy,
    qpx,
    qpy,
):
    n_agents = position.shape[1]
    inv_tau = 1.0 / time_horizon
    inv_tau_o = 1.0 / time_horizon_obst
    inv_dt = 1.0 / dt
    for i in range(n_agents):
        if not compute[b, i]:
            out[b, i, 0] = velocity[b, i, 0]
            out[b, i, 1] = velocity[b, i, 1]
            continue
        x = position[b, i, 0]
        y = position[b, i, 1]
        vx = velocity[b, i, 0]
        vy = velocity[b, i, 1]
        vmax = max_speed[b, i]
        rad_i = radius[b, i] + RADIUS_MARGIN
        # Obstacle lines.
        n_lines = 0
        if tree_obstacle.shape[0] > 0:
            rng = time_horizon_obst * vmax + rad_i + safety_space
            n_obst_nb = _obstacle_neighbors(
                x,
                y,
                rng * rng,
                opoint,
                onext,
                tree_obstacle,
                tree_left,
                tree_right,
                obst_idx,
                obst_d,
                stack_node,
                stack_phase,
            )
            n_lines = _obstacle_lines(
                x,
                y,
                vx,
                vy,
                rad_i + safety_space,
                inv_tau_o,
                n_obst_nb,
                obst_idx,
                opoint,
                odir,
                onext,
                oprev,
                oconvex,
                dx,
                dy,
                px,
                py,
            )
        n_obst_lines = n_lines
        # Agent neighbours: the ≤ M nearest candidates with d² < D², ascending (ties by index), which is what
        # RVO2's insertAgentNeighbor with its shrinking range selects. Ranked by counting (branch-free, so
        # fast for N ≈ 20) instead of insertion-sorted.
        m_max = max_neighbors[b, i]
        if yields[b, i] and m_max > 0:
            range_sq = neighbor_dist[b, i] * neighbor_dist[b, i]
            m = 0
            for j in range(n_agents):
                ddx = x - position[b, j, 0]
                ddy = y - position[b, j, 1]
                d = ddx * ddx + ddy * ddy
                if j != i and perceived[b, j] and d < range_sq:
                    nb_d[m] = d
                    cand_j[m] = j
                    m += 1
            for a in range(m):
                da = nb_d[a]
                rank = 0
                for c in range(m):
                    rank += (nb_d[c] < da) | ((nb_d[c] == da) & (c < a))
                if rank < m_max:
                    nb_idx[rank] = cand_j[a]
            count = min(m, m_max)
            g_i = group[b, i]
            for k in range(count):
                j = nb_idx[k]
                if g_i >= 0 and group[b, j] == g_i:
                    s = group_safety_space
                else:
                    s = safety_space
                rad_j = radius[b, j] + RADIUS_MARGIN + s
                r = rad_i + s + rad_j
                # ‖p‖² − r² in float32, as RVO2 computes it (see _agent_line).
                rel32x = np.float32(position[b, j, 0]) - np.float32(x)
                rel32y = np.float32(position[b, j, 1]) - np.float32(y)
                r32 = np.float32(rad_i + s) + np.float32(rad_j)
                gap_sq = np.float64((rel32x * rel32x + rel32y * rel32y) - r32 * r32)
                ldx, ldy, ux, uy = _agent_line(
                    i,
                    j,
                    position[b, j, 0] - x,
                    position[b, j, 1] - y,
                    vx - velocity[b, j, 0],
                    vy - velocity[b, j, 1],
                    r,
                    inv_tau,
                    inv_dt,
                    gap_sq,
                )
                dx[n_lines] = ldx
                dy[n_lines] = ldy
                px[n_lines] = vx + collaboration * ux
                py[n_lines] = vy + collaboration * uy
                n_lines += 1
        optx = pref_velocity[b, i, 0]
        opty = pref_velocity[b, i, 1]
        fail, rx, ry = _lp2(dx, dy, px, py, n_lines, vmax, optx, opty, False)
        if fail < n_lines:
            rx, ry = _lp3(dx, dy, px, py, n_lines, n_obst_lines, fail, vmax, rx, ry, qdx, qdy, qpx, qpy)
        # Rounding in LP1 (lines with far-away points, e.g. LP3's projected lines) can land a few 1e-8 m/s
        # outside the speed disc; clamp so that ‖v‖ ≤ v_max holds exactly (RVO2 has that error, unclamped).
        speed_sq = rx * rx + ry * ry
        if speed_sq > vmax * vmax:
            scale = vmax / np.sqrt(speed_sq)
            rx *= scale
            ry *= scale
        out[b, i, 0] = rx
        out[b, i, 1] = ry


@nb.njit(cache=True)
def _check_inputs(position, velocity, radius, pref_velocity, max_speed, neighbor_dist, max_neighbors, active):
    """Index into ``_FIELDS`` of the first bad field among active rows, or -1."""
    n_env, n_agents = position.shape[0], position.shape[1]
    for b in range(n_env):
        for i in range(n_agents):
            if not active[b, i]:
                continue
            if not (np.isfinite(position[b, i, 0]) and np.isfinite(position[b, i, 1])):
                return 0
            if not (np.isfinite(velocity[b, i, 0]) and np.isfinite(velocity[b, i, 1])):
                return 1
            if not (np.isfinite(pref_velocity[b, i, 0]) and np.isfinite(pref_velocity[b, i, 1])):
                return 2
            if not (radius[b, i] >= 0.0 and np.isfinite(radius[b, i])):
                return 3
            if not (max_speed[b, i] >= 0.0 and np.isfinite(max_speed[b, i])):
                return 4
            if not (neighbor_dist[b, i] >= 0.0):
                return 5
            if max_neighbors[b, i] < 0:
                return 6
    return -1


@nb.njit(cache=True)
def _solve_range(lo, hi, position, velocity, radius, pref_velocity, max_speed, neighbor_dist, max_neighbors,
                 compute, perceived, yields, group, params, obstacle_geometry, obstacle_links, obstacle_tree,
                 out):  # fmt: skip
    """Solve envs lo..hi-1 with one set of work arrays (no allocation per env: NRT's atomic allocation
    counters would otherwise serialise the ``prange`` threads)."""
    n_agents = position.shape[1]
    n_vert = obstacle_geometry.shape[0]
    n_nodes = obstacle_tree.shape[0]
    lines = np.empty((8, n_agents + n_vert + 1), np.float64)
    nb_idx = np.empty(n_agents + 1, np.int64)
    nb_d = np.empty(n_agents + 1, np.float64)
    cand_j = np.empty(n_agents + 1, np.int64)
    obst_idx = np.empty(n_vert + 1, np.int64)
    obst_d = np.empty(n_vert + 1, np.float64)
    stack_node = np.empty(2 * n_nodes + 2, np.int64)
    stack_phase = np.empty(2 * n_nodes + 2, np.int64)
    convex = obstacle_links[:, 2] != 0
    for b in range(lo, hi):
        _orca_env(b, position, velocity, radius, pref_velocity, max_speed, neighbor_dist, max_neighbors,
                  compute,
                  perceived, yields, group, params[0], params[1], params[2], params[3], params[4], params[5],
                  obstacle_geometry[:, 0:2], obstacle_geometry[:, 2:4], obstacle_links[:, 0],
                  obstacle_links[:, 1], convex, obstacle_tree[:, 0], obstacle_tree[:, 1], obstacle_tree[:, 2],
                  out, nb_idx, nb_d, cand_j, obst_idx, obst_d, stack_node, stack_phase, lines[0], lines[1],
                  lines[2], lines[3], lines[4], lines[5], lines[6], lines[7])  # fmt: skip


@nb.njit(cache=True)
def orca_kernel_serial(position, velocity, radius, pref_velocity, max_speed, neighbor_dist, max_neighbors,
                       compute, perceived, yields, group, params, obstacle_geometry, obstacle_links,
                       obstacle_tree, out):  # fmt: skip
    """Serial ORCA over B envs; callable from other Numba code (see :func:`orca_step_kernel`)."""
    _solve_range(0, position.shape[0], position, velocity, radius, pref_velocity, max_speed, neighbor_dist,
                 max_neighbors, compute, perceived, yields, group, params, obstacle_geometry, obstacle_links,
                 obstacle_tree, out)  # fmt: skip
    return out


@nb.njit(cache=True, parallel=True)
def orca_kernel_parallel(position, velocity, radius, pref_velocity, max_speed, neighbor_dist, max_neighbors,
                         compute, perceived, yields, group, params, obstacle_geometry, obstacle_links,
                         obstacle_tree, out):  # fmt: skip
    """ORCA with ``prange`` over chunks of the B envs (see :func:`orca_step_kernel`)."""
    n_env = position.shape[0]
    n_chunks = min(n_env, 32)
    for c in nb.prange(n_chunks):
        _solve_range(c * n_env // n_chunks, (c + 1) * n_env // n_chunks, position, velocity, radius,
                     pref_velocity, max_speed, neighbor_dist, max_neighbors, compute, perceived, yields,
                     group,
                     params, obstacle_geometry, obstacle_links, obstacle_tree, out)  # fmt: skip
    return out


def orca_params(
    time_horizon: float = 5.0,
    time_horizon_obst: float = 5.0,
    dt: float = 0.25,
    safety_space: float = 0.15,
    group_safety_space: float = 0.02,
    collaboration: float = 0.5,
) -> np.ndarray:
    """Validated scalar parameters packed as the (6,) float64 ``params`` array of the raw kernels.

    Raises:
        ValueError: naming the parameter, for τ, τ_o or Δt ≤ 0, negative safety spaces, non-finite values,
            or a collaboration coefficient outside (0, 1].
    """
    return _params(
        time_horizon, time_horizon_obst, dt, safety_space, group_safety_space, collaboration
    ).copy()


def _params(time_horizon, time_horizon_obst, dt, safety_space, group_safety_space, collaboration):
    """:func:`orca_params`, memoised (the returned array is shared: do not modify it)."""
    key = (time_horizon, time_horizon_obst, dt, safety_space, group_safety_space, collaboration)
    cached = _PARAMS_CACHE.get(key)
    if cached is not None:
        return cached
    for name, value, positive in (
        ("time_horizon", time_horizon, True),
        ("time_horizon_obst", time_horizon_obst, True),
        ("dt", dt, True),
        ("safety_space", safety_space, False),
        ("group_safety_space", group_safety_space, False),
    ):
        value = float(value)
        if not math.isfinite(value) or value < 0.0 or (positive and value <= 0.0):
            raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'} and finite, got {value}")
    if not (0.0 < float(collaboration) <= 1.0):
        raise ValueError(f"collaboration must be in (0, 1], got {collaboration}")
    params = np.array([float(v) for v in key], dtype=np.float64)
    if len(_PARAMS_CACHE) < 256:
        _PARAMS_CACHE[key] = params
    return params


_PARAMS_CACHE: dict[tuple, np.ndarray] = {}


def orca_step_kernel(
    position,
    velocity,
    radius,
    pref_velocity,
    max_speed,
    neighbor_dist,
    max_neighbors,
    compute,
    perceived,
    yields,
    group,
    params,
    obstacle_geometry,
    obstacle_links,
    obstacle_tree,
    out,
):
    """Raw ORCA kernel for hot loops that already hold validated, C-contiguous arrays (no input checks).

    Arguments: the eleven arrays of :func:`orca_step` with exact dtypes (float64 / int64 / bool), ``params``
    from :func:`orca_params`, the three arrays of :meth:`ObstacleSet.arrays`, and ``out`` (B, N, 2) float64,
    which is filled and returned. Runs :func:`orca_kernel_serial` below :data:`PARALLEL_MIN_BATCH` envs and
    :func:`orca_kernel_parallel` (``prange`` over envs) from there on. Numba code can call either directly.
    """
    kernel = orca_kernel_parallel if position.shape[0] >= PARALLEL_MIN_BATCH else orca_kernel_serial
    return kernel(
        position,
        velocity,
        radius,
        pref_velocity,
        max_speed,
        neighbor_dist,
        max_neighbors,
        compute,
        perceived,
        yields,
        group,
        params,
        obstacle_geometry,
        obstacle_links,
        obstacle_tree,
        out,
    )


def _as(x, dtype, shape, name):
    a = np.ascontiguousarray(x, dtype=dtype)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def orca_step(
    position,
    velocity,
    radius,
    pref_velocity,
    max_speed,
    neighbor_dist,
    max_neighbors,
    compute,
    perceived,
    yields,
    group,
    *,
    time_horizon: float = 5.0,
    time_horizon_obst: float = 5.0,
    dt: float = 0.25,
    safety_space: float = 0.15,
    group_safety_space: float = 0.02,
    collaboration: float = 0.5,
    obstacles=None,
) -> np.ndarray:
    """New ORCA velocities of all agents of B envs, computed synchronously from the state at t.

    Args:
        position: (B, N, 2) [m].
        velocity: (B, N, 2) [m/s], the current velocities.
        radius: (B, N) [m], physical radii r_i (the kernel inflates them by 0.01 + safety space).
        pref_velocity: (B, N, 2) [m/s], preferred velocities u_i.
        max_speed: (B, N) [m/s], v_max,i (the disc constraint of LP2).
        neighbor_dist: (B, N) [m], D_i.
        max_neighbors: (B, N) int64, M_i.
        compute: (B, N) bool, rows whose new velocity is computed (others are returned = ``velocity``).
        perceived: (B, N) bool, who is a neighbour candidate for others (False: inactive / invisible).
        yields: (B, N) bool; False builds no agent lines for that agent (rushing humans).
        group: (B, N) int64 group ids (-1 = none); a pair with the same id ≥ 0 uses ``group_safety_space``.
        time_horizon: τ [s] for agent lines.
        time_horizon_obst: τ_o [s] for obstacle lines.
        dt: Δt [s], the step used by the collision case.
        safety_space: s [m] added to every radius (with 0.01 m).
        group_safety_space: s [m] for pairs within a group.
        collaboration: c ∈ (0, 1], the share of the avoidance an agent takes on (0.5 = reciprocal).
        obstacles: None, a list of counter-clockwise (V, 2) polygons [m] shared by all envs, or an
            :class:`ObstacleSet` from :func:`prepare_obstacles` (polygon lists are preprocessed and cached).

    Returns:
        (B, N, 2) float64 new velocities [m/s], ‖v‖ ≤ max_speed (up to rounding) for computed rows.

    Raises:
        ValueError: naming the field, for wrong shapes, non-finite positions/velocities/preferred velocities,
            negative radii/speeds/distances/counts (checked on computed or perceived rows), or bad scalars.
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    if position.ndim != 3 or position.shape[2] != 2:
        raise ValueError(f"position must have shape (B, N, 2), got {position.shape}")
    n_env, n_agents = position.shape[0], position.shape[1]
    s2, s1 = (n_env, n_agents, 2), (n_env, n_agents)
    velocity = _as(velocity, np.float64, s2, "velocity")
    radius = _as(radius, np.float64, s1, "radius")
    pref_velocity = _as(pref_velocity, np.float64, s2, "pref_velocity")
    max_speed = _as(max_speed, np.float64, s1, "max_speed")
    neighbor_dist = _as(neighbor_dist, np.float64, s1, "neighbor_dist")
    max_neighbors = _as(max_neighbors, np.int64, s1, "max_neighbors")
    compute = _as(compute, np.bool_, s1, "compute")
    perceived = _as(perceived, np.bool_, s1, "perceived")
    yields = _as(yields, np.bool_, s1, "yields")
    group = _as(group, np.int64, s1, "group")
    params = _params(time_horizon, time_horizon_obst, dt, safety_space, group_safety_space, collaboration)
    obst = _obstacles_from_arg(obstacles)
    bad = _check_inputs(
        position,
        velocity,
        radius,
        pref_velocity,
        max_speed,
        neighbor_dist,
        max_neighbors,
        compute | perceived,
    )
    if bad >= 0:
        raise ValueError(f"{_FIELDS[bad]} has non-finite or negative entries on active agents")
    out = np.empty((n_env, n_agents, 2), dtype=np.float64)
    return orca_step_kernel(
        position,
        velocity,
        radius,
        pref_velocity,
        max_speed,
        neighbor_dist,
        max_neighbors,
        compute,
        perceived,
        yields,
        group,
        params,
        *obst.arrays(),
        out,
    )
