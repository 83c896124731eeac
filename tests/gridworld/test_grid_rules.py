"""One test per rule of the construction-site grid world, on hand-drawn ASCII sites (conftest.py) with
hand-computed outcomes."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from crowdgrid.gridworld.layouts import grid_graph
from crowdgrid.gridworld.state import HUMAN_CONNECTED, PHASE

SWAP_SITE = """
#######
#RH...#
#....B#
#G....#
#######
"""

ROBOT_OBSTACLE_SITE = """
#######
#R.O..#
#....B#
#G..H.#
#######
"""

HUMAN_OBSTACLE_SITE = """
#######
#R....#
#.H.O.#
#....B#
#G....#
#######
"""


def step(env, robot, **others):
    actions = {"robot_0": robot, **{f"{k}_0": v for k, v in others.items()}}
    obs, rew, term, trunc, info = env.step(actions)
    return obs["robot_0"], rew["robot_0"], term["robot_0"], trunc["robot_0"], info["robot_0"]


# --- masks ------------------------------------------------------------------------------------------------


def test_mask_blocks_object_human_obstacle_and_allows_connect(make_env, sites, ref_mask):
    env = make_env(sites["mask"], waypoints=((2, 3), (3, 2)))
    obs = env.reset(seed=0)[0]["robot_0"]
    np.testing.assert_array_equal(obs["action_mask"], [0, 1, 0, 0, 1])
    np.testing.assert_array_equal(obs["action_mask"], ref_mask(env))
    assert obs["action_mask"].dtype == np.int8


def test_mask_blocks_walls_and_far_connect(make_env, sites):
    env = make_env(sites["corner"])
    obs, infos = env.reset(seed=0)
    np.testing.assert_array_equal(obs["robot_0"]["action_mask"], [0, 1, 0, 1, 0])
    np.testing.assert_array_equal(infos["robot_0"]["action_mask"], [0, 1, 0, 1, 0])


def test_masked_move_is_illegal_and_robot_stays(make_env, sites, cells):
    env = make_env(sites["corner"])
    before = cells(env)["robot"]
    obs, reward, term, trunc, info = step(env, 0)  # left into the wall
    assert cells(env)["robot"] == before
    assert reward == pytest.approx(-0.06, abs=1e-12)
    assert info["masked_move"] and not info["collision"] and info["cost"] == 0.0


def test_strict_masks_raise_on_masked_action(make_env, sites):
    env = make_env(sites["corner"], strict_masks=True)
    with pytest.raises(ValueError, match="robot_0"):
        env.step({"robot_0": 2})


def test_connected_robot_may_only_hold(make_env, sites, cells):
    env = make_env(sites["transport"], task="transport")
    obs, reward, term, trunc, info = step(env, 4)
    assert not term
    np.testing.assert_array_equal(obs["action_mask"], [0, 0, 0, 0, 1])
    before = cells(env)
    obs, reward, term, trunc, info = step(env, 0)  # a move while connected: masked, the compound moves on
    assert info["masked_move"] and not info["collision"] and info["cost"] == 0.0
    assert reward == pytest.approx(-0.06, abs=1e-12)
    assert cells(env)["object"] == before["human"]  # the chain advanced one cell


BOXED_IN_SITE = """
#####
##R##
#.H.#
#...#
#B.G#
#####
"""


def test_all_masked_state_is_handled(make_env, cells):
    env = make_env(BOXED_IN_SITE, expose_human=True)  # the human blocks the robot's only exit
    obs, infos = env.reset(seed=0)
    np.testing.assert_array_equal(obs["robot_0"]["action_mask"], [0, 0, 0, 0, 0])
    for a in range(5):
        _, reward, term, trunc, info = step(env, a, human=4)
        assert reward == pytest.approx(-0.06, abs=1e-12) and info["masked_move"] and not term
        assert cells(env)["robot"] == (2, 1)


# --- conflicts --------------------------------------------------------------------------------------------


def test_same_target_is_a_collision_and_neither_moves(make_env, sites, cells):
    env = make_env(sites["row"], expose_human=True)
    obs, reward, term, trunc, info = step(env, 1, human=0)  # both into (2, 1)
    assert cells(env)["robot"] == (1, 1) and cells(env)["human"] == (3, 1)
    assert info["collision"] and not info["masked_move"] and info["cost"] == 1.0
    assert reward == pytest.approx(-0.06, abs=1e-12)


def test_scripted_human_same_target_collision(make_env, sites, cells):
    env = make_env(sites["scripted_conflict"], p_h=0.0)
    for _ in range(3):  # the deterministic human insists, so the collision repeats
        obs, reward, term, trunc, info = step(env, 1)
        assert cells(env)["robot"] == (4, 1) and cells(env)["human"] == (6, 1)
        assert info["cost"] == 1.0
    obs, reward, term, trunc, info = step(env, 3)  # robot steps down: the human walks on
    assert cells(env)["robot"] == (4, 2) and cells(env)["human"] == (5, 1) and info["cost"] == 0.0


def test_swap_is_a_collision(make_env, cells):
    env = make_env(SWAP_SITE, expose_human=True)
    obs, reward, term, trunc, info = step(env, 1, human=0)
    assert cells(env)["robot"] == (1, 1) and cells(env)["human"] == (2, 1)
    assert info["collision"] and not info["masked_move"] and info["cost"] == 1.0
    assert env._core.episode_metrics(0)["collisions"] == 1
    assert env._core.episode_metrics(0)["masked_moves"] == 0


def test_masked_move_into_human_moving_away_is_not_a_collision(make_env, cells):
    env = make_env(SWAP_SITE, expose_human=True)
    obs, reward, term, trunc, info = step(env, 1, human=3)  # robot into human's cell, human goes down
    assert cells(env)["robot"] == (1, 1) and cells(env)["human"] == (2, 2)
    assert info["masked_move"] and not info["collision"] and info["cost"] == 0.0


def test_human_does_not_enter_the_cell_the_robot_stays_in(make_env, cells):
    env = make_env(SWAP_SITE, expose_human=True)
    obs, reward, term, trunc, info = step(
        env, 2, human=0
    )  # robot bumps the wall (stays), human wants its cell
    assert cells(env)["robot"] == (1, 1) and cells(env)["human"] == (2, 1)
    assert not info["collision"] and info["cost"] == 0.0


def test_human_does_not_follow_into_a_cell_the_robot_leaves(make_env, cells):
    env = make_env(SWAP_SITE, expose_human=True)
    step(env, 3, human=0)  # robot goes down; the human's target was occupied at the start of the step
    assert cells(env)["robot"] == (1, 2) and cells(env)["human"] == (2, 1)


def test_robot_obstacle_same_target_is_a_collision(make_env, cells):
    env = make_env(ROBOT_OBSTACLE_SITE, expose_obstacle=True, waypoints=((3, 1), (4, 1)))
    assert env.possible_agents == ["robot_0", "obstacle_0"]
    obs, reward, term, trunc, info = step(env, 1, obstacle=0)
    assert cells(env)["robot"] == (1, 1) and cells(env)["obstacle"] == (3, 1)
    assert info["collision"] and info["cost"] == 1.0


def test_human_has_priority_over_obstacle(make_env, cells):
    env = make_env(HUMAN_OBSTACLE_SITE, expose_human=True, expose_obstacle=True, waypoints=((4, 2), (4, 1)))
    step(env, 3, human=1, obstacle=0)  # human and obstacle both into (3, 2)
    assert cells(env)["human"] == (3, 2) and cells(env)["obstacle"] == (4, 2)
    assert cells(env)["robot"] == (1, 2)


# --- scripted human and obstacle --------------------------------------------------------------------------


def test_blocked_human_waits_then_walks_on(make_env, sites, cells):
    env = make_env(sites["corridor"], p_h=0.0)
    step(env, 2)  # robot bumps the wall and stays in the corridor
    assert cells(env)["human"] == (2, 1)
    for _ in range(4):
        step(env, 2)
        assert cells(env)["human"] == (2, 1)  # its only way is blocked by the robot: it waits
    step(env, 3)  # robot steps aside into the goal pocket (the human still sees it at (3, 1))
    assert cells(env)["robot"] == (3, 2) and cells(env)["human"] == (2, 1)
    step(env, 3)  # the robot bumps the pocket's wall from now on
    assert cells(env)["human"] == (3, 1)
    step(env, 3)
    assert cells(env)["human"] == (4, 1) and env.grid_state.ints[0, HUMAN_CONNECTED] == 1


@pytest.mark.parametrize("seed", range(12))
def test_deterministic_human_reaches_object_in_shortest_path_length(make_env, sites, cells, seed):
    env = make_env(sites["pocket_robot"], seed=seed, p_h=0.0, max_steps=100)
    c = cells(env)
    if c["object"] == (4, 8):  # the human's target would be the robot's pocket
        pytest.skip("object next to the parked robot")
    graph = grid_graph(env.grid_state.site.walls)
    graph.remove_node(c["object"])
    bx, by = c["object"]
    targets = [n for n in ((bx - 1, by), (bx + 1, by), (bx, by - 1), (bx, by + 1)) if n in graph]
    expected = min(nx.shortest_path_length(graph, c["human"], t) for t in targets)
    steps = 0
    while not env.grid_state.ints[0, HUMAN_CONNECTED]:
        step(env, 0)  # the parked robot bumps its pocket wall
        steps += 1
        assert steps <= expected
    assert steps == expected


def test_obstacle_visits_waypoints_in_order_and_loops(make_env, sites, cells):
    waypoints = ((8, 2), (5, 2), (7, 4), (2, 5), (3, 8))
    env = make_env(sites["patrol"], obstacle=True, p_o=0.0, max_steps=200)
    graph = grid_graph(env.grid_state.site.walls)
    graph.remove_node(cells(env)["object"])
    route = [waypoints[(k + 1) % 5] for k in range(10)]  # two full loops after the start
    lengths = [nx.shortest_path_length(graph, a, b) for a, b in zip((waypoints[0], *route[:-1]), route)]
    arrivals = np.cumsum(lengths)
    positions = [cells(env)["obstacle"]]
    assert positions[0] == waypoints[0]
    for _ in range(int(arrivals[-1])):
        step(env, 0)
        positions.append(cells(env)["obstacle"])
        (x0, y0), (x1, y1) = positions[-2], positions[-1]
        assert abs(x1 - x0) + abs(y1 - y0) == 1  # p_o = 0 and nothing in its way: one cell every step
    assert [positions[t] for t in arrivals] == route


def test_p_h_one_never_follows_the_path(make_env, sites):
    env = make_env(sites["pocket_robot"], p_h=1.0, max_steps=60)
    for _ in range(30):
        step(env, 0)
    row = env.grid_state.ints[0]
    assert row[21] == row[20] > 0  # HUMAN_RANDOM == HUMAN_DECISIONS


# --- rewards, termination, truncation ----------------------------------------------------------------------


def test_rewards_are_exact_and_sum_to_the_return(make_env, sites):
    env = make_env(sites["mask"], waypoints=((2, 3), (3, 2)))
    rewards = []
    _, r, term, _, _ = step(env, 0)  # into the object: masked
    rewards.append(r)
    assert r == pytest.approx(-0.06, abs=1e-12) and not term
    _, r, term, _, _ = step(env, 1)  # legal move right (the obstacle patrols (2,3) <-> (3,2): may collide)
    rewards.append(r)
    assert r in (pytest.approx(-0.01, abs=1e-12), pytest.approx(-0.06, abs=1e-12))
    _, r, term, trunc, info = step(env, 0)  # back left: next to the object again (or still there)
    rewards.append(r)
    env2 = make_env(sites["mask"], waypoints=((2, 3), (3, 2)))
    _, r, term, trunc, info = step(env2, 4)
    assert r == pytest.approx(0.99, abs=1e-12) and term and not trunc
    assert info["episode"]["success"] and info["episode"]["return"] == pytest.approx(0.99, abs=1e-12)
    assert info["episode"]["steps"] == 1
    assert env._core.episode_metrics(0)["return"] == pytest.approx(sum(rewards), abs=1e-12)


def test_truncation_at_max_steps(make_env, sites):
    env = make_env(sites["corner"], max_steps=5)
    for _ in range(4):
        _, _, term, trunc, info = step(env, 0)
        assert not term and not trunc and "episode" not in info
    _, _, term, trunc, info = step(env, 0)
    assert trunc and not term and env.agents == []
    assert info["episode"] == {
        "success": False,
        "steps": 5,
        "collisions": 0,
        "masked_moves": 5,
        "illegal": 5,
        "return": pytest.approx(-0.3, abs=1e-12),
    }


def test_connect_on_the_last_step_is_a_termination(make_env, sites):
    env = make_env(sites["mask"], waypoints=((2, 3), (3, 2)), max_steps=1)
    _, r, term, trunc, info = step(env, 4)
    assert term and not trunc and info["episode"]["success"]


def test_transport_moves_compound_to_goal(make_env, sites, cells):
    env = make_env(sites["transport"], task="transport")
    assert env.grid_state.ints[0, HUMAN_CONNECTED] == 1  # placed next to the object
    _, r, term, _, _ = step(env, 4)
    assert r == pytest.approx(0.99, abs=1e-12) and not term and env.grid_state.ints[0, PHASE] == 1
    total, steps = r, 1
    while not term:
        _, r, term, trunc, info = step(env, 4)
        total += r
        steps += 1
        c = cells(env)
        for a, b in (("human", "object"), ("object", "robot")):
            assert abs(c[a][0] - c[b][0]) + abs(c[a][1] - c[b][1]) == 1  # the chain holds together
        assert not trunc
    assert cells(env)["object"] == cells(env)["goal"] == (6, 4)
    assert steps == 1 + 4 + 1  # connect, human walks 4 cells onto the goal, steps off it
    assert info["episode"]["success"] and info["episode"]["return"] == pytest.approx(total, abs=1e-12)
    assert total == pytest.approx(0.99 + 4 * -0.01 + 0.99, abs=1e-12)
