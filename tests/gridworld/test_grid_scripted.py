"""Scripted robots, the behaviour tree, the viewer and the example script."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crowdgrid.envs.stats import proportion_ci
from crowdgrid.gridworld.baselines import RandomMaskedRobot, ShortestPathRobot
from crowdgrid.gridworld.behaviour_tree import run_transport_episode
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv
from crowdgrid.gridworld.viewer import render_ansi, render_rgb, save_gif

REPO = Path(__file__).resolve().parents[2]


def play(env, robot, seed):
    obs, _ = env.reset(seed=seed)
    robot.reset(seed)
    while True:
        obs, _, term, trunc, info = env.step(robot.act(obs))
        if term or trunc:
            return info["episode"]


def test_shortest_path_robot_connects_in_the_shortest_time_without_others():
    env = ConstructionSiteEnv(
        layout="""
#########
#R......#
#.......#
#.......#
#.....B.#
#.......#
#G.....H#
#########
"""
    )
    episode = play(env, ShortestPathRobot(), 0)
    # (1,1) -> next to the object at (6,4): (5,4) is 4 + 3 = 7 moves away, then the connect
    assert episode["success"] and episode["steps"] == 8 and episode["illegal"] == 0


def test_shortest_path_beats_random_on_the_obstacle_site():
    env = ConstructionSiteEnv(obstacle=True, p_h=0.3, p_o=0.3)
    sp = [play(env, ShortestPathRobot(), s) for s in range(60)]
    rnd = [play(env, RandomMaskedRobot(0), s) for s in range(60)]
    sp_rate = proportion_ci(sum(e["success"] for e in sp), len(sp))
    rnd_rate = proportion_ci(sum(e["success"] for e in rnd), len(rnd))
    assert sp_rate.low > rnd_rate.high  # disjoint 95 % intervals
    assert sp_rate.mean >= 0.95
    assert all(e["masked_moves"] == 0 for e in sp + rnd)  # both only take unmasked actions


def test_random_masked_robot_only_picks_legal_actions():
    robot = RandomMaskedRobot(3)
    mask = np.array([0, 1, 0, 1, 0], dtype=np.int8)
    picks = {robot.act({"observation": None, "action_mask": mask}) for _ in range(200)}
    assert picks == {1, 3}
    assert robot.act({"observation": None, "action_mask": np.zeros(5, np.int8)}) == 4


def test_behaviour_tree_connects_then_moves_the_compound():
    pytest.importorskip("py_trees")
    env = ConstructionSiteEnv(task="transport", p_h=0.3)
    statuses = []
    for seed in range(20):
        status, context = run_transport_episode(env, ShortestPathRobot(), seed=seed)
        statuses.append(status)
        if status == "SUCCESS":
            row = env.grid_state
            assert (row.object[0] == row.goal[0]).all()
            first_move = context.log.index("MoveCompound")
            assert set(context.log[:first_move]) <= {"Connect", "WaitForHuman"}
            assert "Connect" not in context.log[first_move:]
    assert statuses.count("SUCCESS") >= 18


def test_viewer_draws_every_item_and_writes_a_gif(tmp_path):
    env = ConstructionSiteEnv(obstacle=True)
    env.reset(seed=1)
    text = render_ansi(env.grid_state)
    rows = text.splitlines()
    assert len(rows) == 10 and all(len(r) == 10 for r in rows)
    for ch in "RHOB":
        assert text.count(ch) == 1
    img = render_rgb(env.grid_state)
    assert img.dtype == np.uint8 and img.shape == (240, 240, 3)
    x, y = env.grid_state.robot[0]
    assert tuple(img[y * 24 + 12, x * 24 + 12]) == (40, 90, 220)  # robot colour at its cell centre
    path = save_gif([img, img], tmp_path / "ep.gif", fps=2)
    assert path.stat().st_size > 0
    with pytest.raises(ValueError, match="empty"):
        save_gif([], tmp_path / "none.gif")


def test_example_script_runs(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(REPO / "examples" / "gridworld_scripted.py"),
            "--episodes",
            "3",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "shortest-path" in out.stdout and (tmp_path / "shortest_path_obstacle.gif").exists()
