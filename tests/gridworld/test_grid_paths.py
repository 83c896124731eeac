"""The BFS distance tables the step loop reads agree with networkx shortest paths on the grid graph."""

from __future__ import annotations

import networkx as nx
import numpy as np

from crowdgrid.agents.astar_human import human_field
from crowdgrid.agents.waypoint_obstacle import obstacle_fields
from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.layouts import grid_graph, site_for

CLUTTERED = """
##########
#....#...#
#.##.#.#.#
#.#..#.#.#
#.#.##.#.#
#...#..#.#
###.#.##.#
#.....#..#
#.###....#
##########
"""


def test_human_and_obstacle_tables_match_networkx():
    waypoints = ((8, 1), (1, 7), (6, 5))
    site = site_for(GridConfig(layout=CLUTTERED, obstacle=True, waypoints=waypoints))
    graph = grid_graph(site.walls)
    free = (1 - site.walls).astype(np.uint8)
    scratch = np.empty_like(free)
    checked = 0
    for bx, by in site.object_cells[::3]:
        g = graph.copy()
        g.remove_node((bx, by))
        targets = [n for n in ((bx - 1, by), (bx + 1, by), (bx, by - 1), (bx, by + 1)) if n in g]
        human = nx.multi_source_dijkstra_path_length(g, targets)
        field = np.empty(free.shape, np.int16)
        human_field(free, int(bx), int(by), scratch, field)
        ofields = np.empty((len(waypoints), *free.shape), np.int16)
        obstacle_fields(free, int(bx), int(by), np.asarray(waypoints, np.int64), scratch, ofields)
        for k, w in enumerate(waypoints):
            obstacle = nx.single_source_shortest_path_length(g, w)
            ofield = ofields[k]
            for node in g.nodes:
                x, y = node
                assert ofield[y, x] == obstacle.get(node, 32767)
        for node in g.nodes:
            x, y = node
            assert field[y, x] == human.get(node, 32767)
            checked += 1
        assert (field[site.walls == 1] == 32767).all()
    assert checked > 300


def test_object_cells_keep_the_patrol_connected():
    waypoints = ((8, 1), (1, 7), (6, 5))
    site = site_for(GridConfig(layout=CLUTTERED, obstacle=True, waypoints=waypoints))
    graph = grid_graph(site.walls)
    for bx, by in site.object_cells:
        g = graph.copy()
        g.remove_node((int(bx), int(by)))
        assert all(nx.has_path(g, a, b) for a, b in zip(waypoints, waypoints[1:] + waypoints[:1]))
        assert (int(bx), int(by)) not in waypoints
    # and every other free cell is excluded for a reason: a waypoint, or its removal cuts the patrol
    allowed = {(int(x), int(y)) for x, y in site.object_cells}
    excluded = [n for n in graph.nodes if n not in allowed]
    assert excluded, "the cluttered site has cut cells"
    for node in excluded:
        g = graph.copy()
        g.remove_node(node)
        cut = not all(
            nx.has_path(g, a, b)
            for a, b in zip(waypoints, waypoints[1:] + waypoints[:1])
            if a in g and b in g
        )
        assert node in waypoints or cut, node


def test_free_cell_structure_matches_networkx():
    from crowdgrid.gridworld.layouts import free_cell_structure, parse_layout

    rng = np.random.default_rng(0)
    walls_list = [parse_layout(CLUTTERED).walls]
    for _ in range(6):
        w = (rng.random((9, 13)) < 0.35).astype(np.uint8)
        walls_list.append(w)
    for walls in walls_list:
        graph = grid_graph(walls)
        labels, cut = free_cell_structure((1 - walls).astype(np.uint8))
        assert {(x, y) for y, x in zip(*np.nonzero(cut))} == set(nx.articulation_points(graph))
        for comp in nx.connected_components(graph):
            assert len({int(labels[y, x]) for x, y in comp}) == 1
        assert len(set(labels[labels >= 0].tolist())) == nx.number_connected_components(graph)
        assert (labels[walls == 1] == -1).all()


def test_field_cache_eviction_and_state_copies_do_not_change_episodes():
    import dataclasses

    from crowdgrid.gridworld.fields import new_cache
    from crowdgrid.gridworld.sim import GridCore

    config = GridConfig(width=12, height=9, obstacle=True, waypoints=((2, 2), (9, 6), (5, 1)), p_h=0.2)
    runs = []
    for capacity in (None, 3):  # every object cell cached vs. B + 1 slots (constant eviction)
        core = GridCore(config, 2)
        if capacity is not None:
            site = core.site
            fields = new_cache(site.walls, site.waypoints, True, 2, len(site.object_cells), capacity=capacity)
            core.state = dataclasses.replace(core.state, fields=fields)
        gen = np.random.default_rng(4)
        for i in range(2):
            core.seed(i, gen)
        core.reset()
        trace = []
        rng = np.random.default_rng(1)
        for _ in range(400):
            core.actions[:, 0] = rng.integers(0, 5, 2)
            core.step(autoreset=True)
            trace.append(core.state.ints.copy())
        runs.append(np.stack(trace))
        if capacity is not None:
            assert core.state.fields.keys.shape == (3,)
    assert np.array_equal(runs[0], runs[1])
    one = core.state.env(1)  # a B = 1 copy holds env 1's fields
    slot = core.state.fields.slot[1]
    assert np.array_equal(one.fields.human[one.fields.slot[0]], core.state.fields.human[slot])
