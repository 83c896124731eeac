"""The ORCA robot baseline sees the static obstacles of the env (``WorldView.obstacles``), avoids them."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from crowdgrid.agents.planners import make_planner  # noqa: E402
from crowdgrid.envs import crowd_nav_v0  # noqa: E402
from crowdgrid.envs.scenarios import OBSTACLE_LAYOUTS  # noqa: E402


def _events(planner_name: str, episodes: int) -> dict[str, int]:
    env = crowd_nav_v0.parallel_env(num_humans=0, obstacles=OBSTACLE_LAYOUTS["pillars"])
    planner = make_planner(planner_name)
    events: dict[str, int] = {}
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        planner.reset(ep)
        while True:
            action = planner.act(obs["robot_0"], env.world_view())
            assert np.all(np.isfinite(action))
            obs, _, term, trunc, infos = env.step({"robot_0": action})
            if term["robot_0"] or trunc["robot_0"]:
                event = infos["robot_0"]["event"]
                events[event] = events.get(event, 0) + 1
                break
    return events


def test_orca_robot_never_hits_a_static_obstacle():
    # Without obstacle lines the robot drives straight into the pillars (a collision in most of these
    # episodes, measured); with them it may stall behind one (ORCA's local minimum) but must
    # never touch it. 12 seeded episodes, no humans: the only possible collisions are with obstacles.
    events = _events("orca", 12)
    assert events.get("collision", 0) == 0, events
    assert events.get("success", 0) >= 9, events


def test_sf_robot_is_repelled_by_static_obstacles():
    # The SF robot feels each polygon (social_force.obstacle_acceleration). Without it the robot walked into
    # the pillars in 19 of 30 seeded episodes (measured); with it, 30 episodes gave 21 successes,
    # 9 time-outs (stuck in front of a pillar: SF has no planning) and no collision. 12 episodes here.
    events = _events("sf", 12)
    assert events.get("collision", 0) == 0, events
    assert events.get("success", 0) >= 6, events
