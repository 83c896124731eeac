"""ASCII layouts, the networkx grid graph, and the static site (walls, item cells, valid object cells).

Layout characters: ``#`` wall (or static clutter: pallets, holes), ``.`` free, ``R`` robot, ``H`` human,
``O`` obstacle start, ``B`` object (box), ``G`` goal. Items that are not drawn are placed at random in
``reset``. Rows may be indented; blank lines are ignored.

``networkx`` builds and checks the grid graph (connected components, reachability of fixed items and
waypoints) once per site; the distance fields the step loop reads are built on demand per object cell
(:mod:`crowdgrid.gridworld.fields`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import networkx as nx
import numpy as np

from crowdgrid.agents.astar_human import human_field
from crowdgrid.agents.waypoint_obstacle import obstacle_fields
from crowdgrid.gridworld.config import GridConfig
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
    graph = grid_graph(walls)
    fixed = dict(layout.fixed)
    obstacle_on = config.obstacle_on

    waypoints = np.asarray(config.waypoints, dtype=np.int64).reshape(-1, 2)
    if obstacle_on:
        for x, y in config.waypoints:
            if not (0 <= x < width and 0 <= y < height):
                raise ValueError(f"waypoints: {(x, y)} is outside the {width}x{height} grid")
            if walls[y, x]:
                raise ValueError(f"waypoints: {(x, y)} is a wall cell")
        start = fixed.get("obstacle", tuple(config.waypoints[0]))
        route = [start, *config.waypoints]
        for a, b in zip(route[:-1], route[1:]):
            if not nx.has_path(graph, a, b):
                raise ValueError(f"waypoints: {b} is unreachable from {a}")
        fixed.setdefault("obstacle", start)
    else:
        fixed.pop("obstacle", None)
        waypoints = np.zeros((1, 2), dtype=np.int64)

    # Random items live in the component of the fixed items (or the largest one).
    components = sorted(nx.connected_components(graph), key=len, reverse=True)
    if not components:
        raise ValueError("layout has no free cell")
    anchor = components[0]
    for name in ("object", "robot", "human"):
        if name in fixed:
            anchor = next(c for c in components if fixed[name] in c)
            break
    n_items = 4 + (1 if obstacle_on else 0)
    if len(anchor) < n_items + 1:
        raise ValueError(
            f"grid too small: {len(anchor)} connected free cells for {n_items} items plus a free cell "
            f"next to the object (width={width}, height={height})"
        )

    taken = set(fixed.values())
    wp_cells = {tuple(map(int, w)) for w in waypoints} if obstacle_on else set()
    if "object" in fixed:
        object_candidates = [fixed["object"]]
    else:
        object_candidates = sorted(c for c in anchor if c not in taken and c not in wp_cells)
    ok = _reachable_object_cells(walls, graph, fixed, object_candidates, waypoints, obstacle_on)
    if not ok:
        where = f" at {fixed['object']}" if "object" in fixed else ""
        who = (
            " and ".join(f"the {n} at {fixed[n]}" for n in ("robot", "human") if n in fixed)
            or "robot and human"
        )
        raise ValueError(
            f"object{where} is unreachable: no placement with a free neighbour reachable by {who}"
            + (" that keeps every waypoint reachable" if obstacle_on else "")
        )
    cells = sorted(c for c in anchor if c not in fixed.values())
    fixed_arr = np.full((len(ITEM_ORDER), 2), -1, dtype=np.int64)
    for i, name in enumerate(ITEM_ORDER):
        if name in fixed:
            fixed_arr[i] = fixed[name]
    return GridSite(
        walls=walls.copy(),
        cells=np.asarray(cells, dtype=np.int64).reshape(-1, 2),
        object_cells=np.asarray(ok, dtype=np.int64).reshape(-1, 2),
        fixed=fixed_arr,
        waypoints=waypoints,
        obstacle_on=obstacle_on,
    )


def _reachable_object_cells(
    walls: np.ndarray,
    graph: nx.Graph,
    fixed: dict[str, tuple[int, int]],
    candidates: list[tuple[int, int]],
    waypoints: np.ndarray,
    obstacle_on: bool,
) -> list[tuple[int, int]]:
    """The candidate object cells with a free neighbour, off the fixed items, whose blocking keeps the
    fixed robot / human able to reach one of its free neighbours and every patrol leg connected.

    Removing a cell that is not an articulation point of the grid graph changes no reachability between
    the other cells, so only cut cells (and cells on the patrol route) need their own BFS fields; the rest
    are decided by the connected components. This keeps the check O(H * W) on open sites.
    """
    height, width = walls.shape
    free = (1 - walls).astype(np.uint8)
    walkers = [fixed[n] for n in ("robot", "human") if n in fixed]
    route = [fixed["obstacle"], *[tuple(map(int, w)) for w in waypoints]] if obstacle_on else []
    exact_cells: set[tuple[int, int]] = set()
    component: dict[tuple[int, int], int] = {}
    if walkers or obstacle_on:
        exact_cells = set(nx.articulation_points(graph)) | set(route)
        for i, comp in enumerate(nx.connected_components(graph)):
            for node in comp:
                component[node] = i
    scratch = np.empty((height, width), dtype=np.uint8)
    hfield = np.empty((height, width), dtype=np.int16)
    ofield = np.empty((max(1, len(waypoints)), height, width), dtype=np.int16)
    ok = []
    for cell in candidates:
        x, y = cell
        if not any(
            0 <= nx_ < width and 0 <= ny < height and not walls[ny, nx_] for nx_, ny in _neighbours(cell)
        ):
            continue
        if any(n in fixed and fixed[n] == cell for n in ("robot", "human", "obstacle", "goal")):
            continue
        if cell not in exact_cells:
            if any(component.get(w) != component.get(cell) for w in walkers):
                continue
            ok.append(cell)  # patrol legs: connected in the graph (checked), and so without this cell
            continue
        if walkers:
            human_field(free, x, y, scratch, hfield)
            if any(hfield[w[1], w[0]] >= 32767 for w in walkers):
                continue
        if obstacle_on:
            obstacle_fields(free, x, y, waypoints, scratch, ofield)
            if any(ofield[k % len(waypoints), a[1], a[0]] >= 32767 for k, a in enumerate(route[:-1])):
                continue
        ok.append(cell)
    return ok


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
