"""Scripted robot baselines: protocol, finite bounded commands, visibility, reaching the goal."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.agents.planners import (
    ORCARobot,
    SocialForceRobot,
    make_planner,
    planner_names,
    register_planner,
)
from crowdgrid.agents.protocols import RobotPlanner, WorldView


def world(rng, n=8, *, overlap=False, visible=None, robot=(-4.0, 0.0), velocity=(0.0, 0.0)):
    human_position = rng.uniform(-3, 3, (n, 2))
    if overlap and n >= 2:
        human_position[0] = robot  # a human right on top of the robot
        human_position[1] = np.array(robot) + [0.2, 0.0]
    return WorldView(
        robot_position=np.array(robot, dtype=float),
        robot_velocity=np.array(velocity, dtype=float),
        robot_radius=0.3,
        robot_goal=np.array([4.0, 0.0]),
        robot_v_pref=1.0,
        human_position=human_position,
        human_velocity=rng.uniform(-1, 1, (n, 2)),
        human_radius=rng.uniform(0.3, 0.5, n),
        human_visible=np.ones(n, dtype=bool) if visible is None else visible,
        dt=0.25,
    )


@pytest.mark.parametrize("name", ["orca", "sf"])
def test_make_planner_builds_protocol_objects(name):
    planner = make_planner(name)
    assert isinstance(planner, RobotPlanner)
    planner.reset(seed=3)
    assert {"orca", "sf"} <= set(planner_names())


def test_unknown_planner_and_duplicate_registration_raise():
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("dwa-not-yet")
    with pytest.raises(ValueError, match="already registered"):
        register_planner("orca", ORCARobot)


@pytest.mark.parametrize("cls", [ORCARobot, SocialForceRobot])
def test_commands_are_finite_and_within_v_pref(cls):
    rng = np.random.default_rng(0)
    planner = cls()
    for k in range(200):
        w = world(rng, n=int(rng.integers(0, 12)), overlap=k % 3 == 0, velocity=rng.uniform(-1, 1, 2))
        command = planner.act({}, w)
        assert command.shape == (2,)
        assert np.all(np.isfinite(command))
        assert np.linalg.norm(command) <= w.robot_v_pref + 1e-12


@pytest.mark.parametrize("cls", [ORCARobot, SocialForceRobot])
def test_invisible_humans_are_ignored(cls):
    rng = np.random.default_rng(1)
    visible = np.array([True, False, True, False, False, True])
    w = world(rng, n=6, visible=visible)
    only_visible = w._replace(
        human_position=w.human_position[visible],
        human_velocity=w.human_velocity[visible],
        human_radius=w.human_radius[visible],
        human_visible=np.ones(visible.sum(), dtype=bool),
    )
    np.testing.assert_allclose(cls().act({}, w), cls().act({}, only_visible), atol=1e-12)
    assert not np.allclose(cls().act({}, w), cls().act({}, w._replace(human_visible=np.ones(6, dtype=bool))))


@pytest.mark.parametrize("cls", [ORCARobot, SocialForceRobot])
def test_reaches_the_goal_in_an_empty_scene(cls):
    planner = cls()
    rng = np.random.default_rng(2)
    w = world(rng, n=0)
    p, v = w.robot_position.copy(), np.zeros(2)
    steps = 0
    while steps < 60:
        steps += 1
        v = planner.act({}, w._replace(robot_position=p.copy(), robot_velocity=v.copy()))
        p = p + w.dt * v
        if np.linalg.norm(p - w.robot_goal) < w.robot_radius:
            break
    assert np.linalg.norm(p - w.robot_goal) < w.robot_radius
    assert steps <= 8 / (w.robot_v_pref * w.dt) + 8  # 8 m at ≈ v_pref, plus the SF speed-up


def test_orca_robot_avoids_a_static_human():
    planner = ORCARobot()
    rng = np.random.default_rng(3)
    w = world(rng, n=1)._replace(human_position=np.array([[0.0, 0.05]]), human_velocity=np.zeros((1, 2)),
                                 human_radius=np.array([0.3]))  # fmt: skip
    p, v = w.robot_position.copy(), np.zeros(2)
    closest = np.inf
    for _ in range(80):
        v = planner.act({}, w._replace(robot_position=p.copy(), robot_velocity=v.copy()))
        p = p + w.dt * v
        closest = min(closest, np.linalg.norm(p - w.human_position[0]) - 0.6)
    assert closest > 0.0
    assert np.linalg.norm(p - w.robot_goal) < 0.3


def test_bad_world_raises():
    rng = np.random.default_rng(4)
    w = world(rng, n=2)
    with pytest.raises(ValueError, match="robot_position"):
        ORCARobot().act({}, w._replace(robot_position=np.array([np.nan, 0.0])))
    with pytest.raises(ValueError, match="human_visible"):
        SocialForceRobot().act({}, w._replace(human_visible=np.ones(3, dtype=bool)))
