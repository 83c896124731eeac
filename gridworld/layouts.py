"""ASCII layouts, the networkx grid graph, and the static site (walls, item cells, valid object cells).

Layout characters: ``#`` wall (or static clutter: pallets, holes), ``.`` free, ``R`` robot, ``H`` human,
``O`` obstacle start, ``B`` object (box), ``G`` goal. Items that are not drawn are placed at random in
``reset``. Rows may be indented; blank lines are ignored.

Connected components and articulation points of the free cells (one iterative Tarjan pass in Numba; the
``networkx`` graph of :func:`grid_graph` is the reference the tests check it against) decide reachability
of fixed items, waypoints and object cells once per site; the distance fields the step loop reads are
built on demand per object cell (:mod:`crowdgrid.gridworld.fields`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import networkx as nx
import numpy as np
from numba import njit

from crowdgrid.agents.astar_human import human_field
from crowdgrid.agents.waypoint_obstacle import obstacle_fields
from crowdgrid.gridworld.config import DEFAULT_WAYPOINTS, GridConfig
from crowdgrid.gridworld.state import ITEM_ORDER, GridSite

__all__ = ["Layout", "build_site", "empty_layout", "grid_graph", "parse_layout", "site_for"]

_ITEM_CHARS = {"R": "robot", "H": "human", "O": "obstacle", "B": "object", "G": "goal"}


@dataclass(frozen=True, slots=True)
class Layout:
    """A parsed site: static walls and the cells of the items drawn in it."""

    walls: np.ndarray  # (H, W) uint8, 1 = wall / static clutter
    fixed: dict[str, tuple[int, int]]  # item name -> (x, y) cell

    @property
    def height(self) -> int:
        return int(self.walls.shape[0])

    @property
    def width(self) -> int:
        return int(self.walls.shape[1])


def parse_layout(text: str) -> Layout:
    """Parse an ASCII map; ``ValueError`` naming ``layout`` on ragged rows, unknown or repeated items."""
    rows = [line.strip() for line in text.strip("\n").splitlines() if line.strip()]
    if not rows:
        raise ValueError("layout is empty")
    width = len(rows[0])
    walls = np.zeros((len(rows), width), dtype=np.uint8)
    fixed: dict[str, tuple[int, int]] = {}
    for y, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"layout row {y} has {len(row)} cells, row 0 has {width}")
        for x, ch in enumerate(row):
            if ch == "#":
                walls[y, x] = 1
            elif ch in _ITEM_CHARS:
                name = _ITEM_CHARS[ch]
                if name in fixed:
                    raise ValueError(f"layout draws {name} ({ch!r}) twice: {fixed[name]} and {(x, y)}")
                fixed[name] = (x, y)
            elif ch != ".":
                raise ValueError(f"layout has unknown character {ch!r} at (x={x}, y={y}); use # . R H O B G")
    return Layout(walls=walls, fixed=fixed)


def empty_layout(width: int, height: int) -> Layout:
    """A ``width x height`` site whose border cells are walls."""
    walls = np.zeros((height, width), dtype=np.uint8)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = 1
    return Layout(walls=walls, fixed={})


def grid_graph(walls: np.ndarray) -> nx.Graph:
    """4-connected graph of the free cells; nodes are ``(x, y)``."""
    height, width = walls.shape
    graph = nx.Graph()
    for y in range(height):
        for x in range(width):
            if walls[y, x]:
                continue
            graph.add_node((x, y))
            if x + 1 < width and not walls[y, x + 1]:
                graph.add_edge((x, y), (x + 1, y))
            if y + 1 < height and not walls[y + 1, x]:
                graph.add_edge((x, y), (x, y + 1))
    return graph


def _neighbours(cell: tuple[int, int]) -> list[tuple[int, int]]:
    x, y = cell
    return [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)]


def build_site(config: GridConfig) -> GridSite:
    """Validate the layout against the config and build the static site (``ValueError`` naming the field)."""
    if config.layout is not None:
        layout = parse_layout(config.layout)
        default = GridConfig.__dataclass_fields__
        if (config.width, config.height) != (default["width"].default, default["height"].default) and (
            config.width,
            config.height,
        ) != (layout.width, layout.height):
            raise ValueError(
                f"width/height {config.width}x{config.height} contradict the layout's "
                f"{layout.width}x{layout.height}"
            )
    else:
        layout = empty_layout(config.width, config.height)
    walls = layout.walls
    height, width = walls.shape
    if width < 3 or height < 3:
        raise ValueError(f"grid too small: layout is {width}x{height}, need at least 3x3")
    free = (1 - walls).astype(np.uint8)
    labels, cut = free_cell_structure(free)  # (H, W) component label (-1 wall), articulation cells
    fixed = dict(layout.fixed)
    obstacle_on = config.obstacle_on

    waypoints = np.asarray(config.waypoints, dtype=np.int64).reshape(-1, 2)
    # Waypoints given without the obstacle are checked too (bad input is an error even when unused); the
    # default route is not, as a smaller or custom site without the obstacle need not contain it.
    start = fixed.get("obstacle", tuple(config.waypoints[0]))
    if obstacle_on or config.waypoints != DEFAULT_WAYPOINTS:
        for x, y in config.waypoints:
            if not (0 <= x < width and 0 <= y < height):
                raise ValueError(f"waypoints: {(x, y)} is outside the {width}x{height} grid")
            if walls[y, x]:
                raise ValueError(f"waypoints: {(x, y)} is a wall cell")
        route = [start, *config.waypoints]
        for a, b in zip(route[:-1], route[1:]):
            if labels[a[1], a[0]] != labels[b[1], b[0]]:
                raise ValueError(f"waypoints: {b} is unreachable from {a}")
    if obstacle_on:
        fixed.setdefault("obstacle", start)
    else:
        fixed.pop("obstacle", None)
        waypoints = np.zeros((1, 2), dtype=np.int64)

    # Random items live in the component of the fixed items (or the largest one; ties: the first found in
    # row-major order).
    if labels.max() < 0:
        raise ValueError("layout has no free cell")
    sizes = np.bincount(labels[labels >= 0])
    anchor_label = int(np.argmax(sizes))
    for name in ("object", "robot", "human"):
        if name in fixed:
            anchor_label = int(labels[fixed[name][1], fixed[name][0]])
            break
    ys, xs = np.nonzero(labels == anchor_label)
    order = np.lexsort((ys, xs))  # (x, y) tuple order
    anchor_cells = np.stack([xs[order], ys[order]], axis=1).astype(np.int64)
    n_items = 4 + (1 if obstacle_on else 0)
    if len(anchor_cells) < n_items + 1:
        raise ValueError(
            f"grid too small: {len(anchor_cells)} connected free cells for {n_items} items plus a free cell "
            f"next to the object (width={width}, height={height})"
        )

    def without(cells: np.ndarray, excluded: set[tuple[int, int]]) -> np.ndarray:
        if not excluded:
            return cells
        ex = np.asarray(sorted(excluded), dtype=np.int64).reshape(-1, 2)
        keep = ~((cells[:, None, 0] == ex[None, :, 0]) & (cells[:, None, 1] == ex[None, :, 1])).any(axis=1)
        return cells[keep]

    taken = set(fixed.values())
    wp_cells = {tuple(map(int, w)) for w in waypoints} if obstacle_on else set()
    if "object" in fixed:
        object_candidates = np.asarray([fixed["object"]], dtype=np.int64)
    else:
        object_candidates = without(anchor_cells, taken | wp_cells)
    ok = _reachable_object_cells(walls, labels, cut, fixed, object_candidates, waypoints, obstacle_on)
    if len(ok) == 0:
        where = f" at {fixed['object']}" if "object" in fixed else ""
        who = (
            " and ".join(f"the {n} at {fixed[n]}" for n in ("robot", "human") if n in fixed)
            or "robot and human"
        )
        raise ValueError(
            f"object{where} is unreachable: no placement with a free neighbour reachable by {who}"
            + (" that keeps every waypoint reachable" if obstacle_on else "")
        )
    cells = without(anchor_cells, set(fixed.values()))
    fixed_arr = np.full((len(ITEM_ORDER), 2), -1, dtype=np.int64)
    for i, name in enumerate(ITEM_ORDER):
        if name in fixed:
            fixed_arr[i] = fixed[name]
    return GridSite(
        walls=walls.copy(),
        cells=np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 2),
        object_cells=np.ascontiguousarray(ok, dtype=np.int64).reshape(-1, 2),
        fixed=fixed_arr,
        waypoints=waypoints,
        obstacle_on=obstacle_on,
    )


def _reachable_object_cells(
    walls: np.ndarray,
    labels: np.ndarray,
    cut: np.ndarray,
    fixed: dict[str, tuple[int, int]],
    candidates: np.ndarray,
    waypoints: np.ndarray,
    obstacle_on: bool,
) -> np.ndarray:
    """The candidate object cells (in their order) with a free neighbour, off the fixed items, whose
    blocking keeps the fixed robot / human able to reach one of its free neighbours and every patrol leg
    connected.

    Removing a cell that is not an articulation point of the grid graph changes no reachability between
    the other cells, so only cut cells (and cells on the patrol route) need their own BFS fields; the rest
    are decided by the connected components, in O(H * W).
    """
    height, width = walls.shape
    if len(candidates) == 0:
        return candidates
    free = (1 - walls).astype(np.uint8)
    padded = np.zeros((height + 2, width + 2), dtype=bool)
    padded[1:-1, 1:-1] = free.astype(bool)
    free_nb = padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    x, y = candidates[:, 0], candidates[:, 1]
    keep = free_nb[y, x].copy()
    for name in ("robot", "human", "obstacle", "goal"):
        if name in fixed:
            keep &= ~((x == fixed[name][0]) & (y == fixed[name][1]))
    walkers = [fixed[n] for n in ("robot", "human") if n in fixed]
    route = [fixed["obstacle"], *[tuple(map(int, w)) for w in waypoints]] if obstacle_on else []
    if not walkers and not obstacle_on:
        return candidates[keep]
    exact = cut[y, x].copy()
    for rx, ry in route:
        exact |= (x == rx) & (y == ry)
    for wx, wy in walkers:  # not a cut cell: reachable iff in the walker's component
        keep &= exact | (labels[y, x] == labels[wy, wx])
    scratch = np.empty((height, width), dtype=np.uint8)
    hfield = np.empty((height, width), dtype=np.int16)
    ofield = np.empty((max(1, len(waypoints)), height, width), dtype=np.int16)
    for i in np.flatnonzero(keep & exact):
        cx, cy = int(x[i]), int(y[i])
        if walkers:
            human_field(free, cx, cy, scratch, hfield)
            if any(hfield[w[1], w[0]] >= 32767 for w in walkers):
                keep[i] = False
                continue
        if obstacle_on:
            obstacle_fields(free, cx, cy, waypoints, scratch, ofield)
            if any(ofield[k % len(waypoints), a[1], a[0]] >= 32767 for k, a in enumerate(route[:-1])):
                keep[i] = False
    return candidates[keep]


@njit(cache=True)
def free_cell_structure(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Connected components and articulation points of the 4-connected free cells (iterative Tarjan).

    Args:
        free: (H, W) uint8, 1 = free.

    Returns:
        ``labels`` (H, W) int64 component index (numbered in row-major order of their first cell, -1 on
        walls) and ``cut`` (H, W) bool, true on cells whose removal disconnects their component.
    """
    H, W = free.shape
    N = H * W
    labels = np.full(N, -1, dtype=np.int64)
    disc = np.full(N, -1, dtype=np.int64)
    low = np.zeros(N, dtype=np.int64)
    parent = np.full(N, -1, dtype=np.int64)
    it = np.zeros(N, dtype=np.int64)
    cut = np.zeros(N, dtype=np.bool_)
    stack = np.empty(N, dtype=np.int64)
    dx = (-1, 1, 0, 0)
    dy = (0, 0, -1, 1)
    timer = 0
    n_comp = 0
    for root in range(N):
        if not free[root // W, root % W] or disc[root] >= 0:
            continue
        top = 0
        stack[0] = root
        disc[root] = low[root] = timer
        timer += 1
        labels[root] = n_comp
        root_children = 0
        while top >= 0:
            v = stack[top]
            if it[v] < 4:
                a = it[v]
                it[v] += 1
                ux, uy = v % W + dx[a], v // W + dy[a]
                if not (0 <= ux < W and 0 <= uy < H) or not free[uy, ux]:
                    continue
                u = uy * W + ux
                if disc[u] < 0:
                    parent[u] = v
                    disc[u] = low[u] = timer
                    timer += 1
                    labels[u] = n_comp
                    top += 1
                    stack[top] = u
                    if v == root:
                        root_children += 1
                elif u != parent[v]:
                    low[v] = min(low[v], disc[u])
            else:
                top -= 1
                p = parent[v]
                if p >= 0:
                    low[p] = min(low[p], low[v])
                    if p != root and low[v] >= disc[p]:
                        cut[p] = True
        if root_children > 1:
            cut[root] = True
        n_comp += 1
    return labels.reshape(H, W), cut.reshape(H, W)


_CACHE: OrderedDict[tuple, GridSite] = OrderedDict()


def site_for(config: GridConfig) -> GridSite:
    """:func:`build_site`, memoised on the fields that shape the site.

    The arrays stay writable so that every env (also unpickled or deep-copied ones) hands the Numba kernels
    the same array types (one compiled signature); they are shared, so never modify them.
    """
    key = (config.width, config.height, config.layout, config.obstacle_on, config.waypoints)
    site = _CACHE.get(key)
    if site is None:
        site = build_site(config)  # shared by every env of this layout: treat its arrays as read-only
        _CACHE[key] = site
        while len(_CACHE) > 32:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return site
